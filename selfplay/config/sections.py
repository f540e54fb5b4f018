"""The sections of a training run's configuration, one frozen dataclass each, and TrainConfig,
which holds one of each and checks the rules that span sections.

Each field's comment says what it does and names the published value where a paper gives one;
at that scale the defaults are a reference, not something to run here (the CPU-sized values are
in ``selfplay/configs/``)."""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import ClassVar, Literal

from selfplay.config.fields import _f, _Section
from selfplay.errors import ConfigError


@dataclass(frozen=True)
class NetworkConfig(_Section):
    """Size of the AlphaZero network: a residual conv trunk with policy and value heads."""

    section: ClassVar[str] = "network"

    blocks: int = _f(19, ge=0)  # residual blocks in the trunk; AlphaZero: 19 (AlphaGo Zero: 19 or 39)
    channels: int = _f(256, ge=1)  # convolution filters per trunk layer; AlphaZero: 256
    hidden: int = _f(256, ge=1)  # width of the fully connected layers (value head, MLP nets); AlphaZero: 256


@dataclass(frozen=True)
class SearchConfig(_Section):
    """Tree search used by self-play actors (PUCT by default, Gumbel root selection optionally)."""

    section: ClassVar[str] = "search"

    num_simulations: int = _f(800, ge=1)  # simulations per move; AlphaZero: 800
    gumbel: bool = False  # Gumbel root sampling + sequential halving (Danihelka et al. 2022) instead of PUCT with Dirichlet noise; AlphaZero: False
    max_considered_actions: int = _f(16, ge=1)  # Gumbel only: actions sampled at the root for sequential halving (all legal ones if fewer); Gumbel MuZero: 16
    gumbel_scale: float = _f(1.0, ge=0)  # Gumbel only: scale s of self-play's root Gumbel draws; the move played is about a draw from the improved policy at temperature s (1: Gumbel MuZero; s > 1 plays more varied games, the policy target stays the improved policy; 0: no draws, the top moves by prior)
    gumbel_c_scale: float = _f(1.0, gt=0)  # Gumbel only: c_scale of sigma(q) = (50 + max visits) * c_scale * q, how far the completed Q moves the improved policy (self-play's policy target and move, reanalysis) from the prior; players searching with Gumbel (eval, arena, play --search gumbel) take the checkpoint's; the Gumbel paper: 1, mctx's default: 0.1
    pb_c_init: float = _f(1.25, gt=0)  # PUCT exploration constant c_init; AlphaZero pseudocode: 1.25
    pb_c_base: float = _f(19652.0, gt=0)  # PUCT visit scale c_base (exploration grows as log((1+N+c_base)/c_base)); AlphaZero pseudocode: 19652
    dirichlet_alpha: float = _f(0.3, gt=0)  # root Dirichlet noise concentration; AlphaZero: 0.3 chess, 0.15 shogi, 0.03 Go (about 10 / typical number of legal moves)
    dirichlet_fraction: float = _f(0.25, ge=0, le=1)  # share of noise in the root prior, (1-eps) p + eps noise; AlphaZero: 0.25
    rollout_mix: float = _f(0.0, ge=0, le=1)  # lambda: leaf value = (1-lambda) v + lambda rollout outcome; AlphaGo: 0.5, AlphaZero: 0 (network value only)
    inference_backend: Literal["torch", "openvino", "auto"] = "torch"  # known rules on the CPU: who runs self-play's forward passes; "openvino" (pip install 'zeroplay[openvino]') compiles the net with bf16 where the CPU has it, faster than torch's bf16 (docs/benchmarks.md), and compiles again when the actor takes new weights, so pair it with a selfplay.weights_refresh_steps well above 1 (docs/tuning.md#openvino-self-play); "auto": openvino where installed, else torch. The inference verbs (analyze, arena, play, eval) use "auto"
    solver: bool | None = None  # MCTS-Solver: proven wins, losses and draws back up as exact values, a proven-winning move is always played and proven-lost moves get no policy mass; None = on where the tree's terminals are exact (known rules of two-player games), off in a learned model; Winands et al. 2008
    gumbel_q_bounds: Literal["per_node", "fixed", "tree"] = "per_node"  # Gumbel only: rescale the completed Q by the min and max of each node's children ("per_node", as mctx), by the fixed value bounds [-1, 1] of a two-player game ("fixed": a 1e-5 gap between noisy leaf values no longer becomes a full unit), or by the node's children widened to the min and max Q of the whole tree ("tree": MuZero's MinMaxStats, for unbounded returns, where a node's small gap stays small against the larger ones the search has seen)
    gumbel_target_q_bounds: Literal["same", "per_node", "fixed", "tree"] = "same"  # Gumbel only: how the improved policy that trains the policy head (the policy target) rescales the completed Q, in gumbel_q_bounds' terms; "same": as gumbel_q_bounds, which also picks the moves (Gumbel MuZero's one rescaling). "per_node" under gumbel_q_bounds "tree" plays over the tree's range and teaches over each node's own
    gumbel_batch_rounds: bool = False  # Gumbel only: one model call per round of sequential halving (the simulations that share a root visit target, one per considered action, each into its own subtree) instead of one per simulation, B x m leaves a call where there were B; the same leaves but for which actions a new phase keeps, the best at the round's start (the paper's rule) where one by one each pick sees the backups before it (mctx); self-play and reanalysis; False: one by one
    forced_playouts: float = _f(0.0, ge=0)  # PUCT only: k of forced playouts with policy target pruning (KataGo, Wu 2019): a root move with noised prior P gets at least sqrt(k P N) of the N visits, and the policy target prunes those visits again where they were not earned; full searches only; 0 = off; KataGo: 2
    eval_cache_entries: int = _f(1 << 16, ge=0)  # known rules: network evaluations kept per actor, keyed by the observation (LRU; emptied when the weights change); 0 = no cache

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.forced_playouts > 0 and self.gumbel:
            raise ConfigError(f"search.forced_playouts = {self.forced_playouts:g} needs PUCT "
                              f"(search.gumbel = false); Gumbel's sequential halving sets the "
                              f"root's visits itself")


@dataclass(frozen=True)
class SelfPlayConfig(_Section):
    """How actors play their games."""

    section: ClassVar[str] = "selfplay"

    num_parallel_games: int = _f(128, ge=1)  # B: games one actor advances in lockstep, one network call for all per simulation step; no paper value
    temperature_moves: int = _f(30, ge=0)  # PUCT only: plies at the start of a game played with temperature 1 (move sampled by visit count), later plies take the most visited move (under Gumbel every move is the Gumbel draw's winner, see search.gumbel_scale); AlphaGo Zero / AlphaZero: 30
    resign_threshold: float | None = _f(None, ge=-1, le=1)  # resign when the root value (player to move's view, in [-1, 1]) falls below this; None = never resign; AlphaGo Zero: chosen to keep false positives under 5%
    resign_check_fraction: float = _f(0.1, ge=0, le=1)  # share of games with resignation disabled, played to the end to measure the false-positive rate; AlphaGo Zero: 0.1
    augment_symmetries: bool = False  # train on a random symmetry of each sampled position (the game's symmetries); AlphaGo Zero: True, AlphaZero: False
    full_search_fraction: float = _f(1.0, ge=0, le=1)  # playout cap randomization (KataGo, Wu 2019): the share of moves searched with search.num_simulations and recorded as policy targets; the others get selfplay.fast_simulations and train only the value; 1 = every move a full search (off); KataGo: 0.25
    fast_simulations: int = _f(8, ge=1)  # simulations of a fast move under playout cap randomization (full_search_fraction < 1); KataGo: 100 against 600 full
    segment_moves: int = _f(0, ge=0)  # single-player games: an episode goes to the buffer in segments of this many moves while it goes on, each bootstrapped from the root value of the position after it (a truncated end), so that a long episode feeds the learner before it ends; 0 = whole episodes only (one that never ends, as MinAtar Seaquest's sub at the surface, starves the learner until the step cap); EfficientZero: 400-step game histories
    weights_refresh_steps: int = _f(1, ge=1)  # an actor takes published weights when they are at least this many training steps newer than its own (1 = every version); larger keeps its evaluation cache (and a compiled inference backend) longer; AlphaZero: continuous


@dataclass(frozen=True)
class LearnerConfig(_Section):
    """Optimisation of the network on samples from the replay buffer."""

    section: ClassVar[str] = "learner"

    batch_size: int = _f(4096, ge=1)  # positions per training step; AlphaZero: 4096
    optimizer: Literal["adam", "sgd"] = "sgd"  # "sgd" (with momentum) or "adam"; AlphaZero: sgd
    lr: float = _f(0.2, gt=0)  # initial learning rate; AlphaZero pseudocode: 0.2, then 0.02, 0.002, 0.0002
    lr_schedule: Literal["constant", "cosine", "cosine_budget", "step"] = "step"  # "constant"; "cosine": half cosine from lr to lr * lr_final_factor over lr_decay_steps, that after; "cosine_budget": the same half cosine over the run's budget (train --minutes, or --steps; a resumed run's earlier time counts), over lr_decay_steps when it has none; "step": times lr_decay_factor every lr_decay_steps; AlphaZero: step
    lr_decay_steps: int = _f(100_000, ge=1)  # training steps: cosine horizon, or the period of "step" decays; AlphaZero: x0.1 at 100k, 300k and 500k steps
    lr_decay_factor: float = _f(0.1, gt=0, le=1)  # "step" only: multiplier applied every lr_decay_steps; AlphaZero: 0.1
    lr_final_factor: float = _f(0.0, ge=0, le=1)  # "cosine" and "cosine_budget": the learning rate at the end of the cosine, as a share of lr; no paper value
    momentum: float = _f(0.9, ge=0, lt=1)  # SGD momentum (ignored by adam); AlphaZero: 0.9
    weight_decay: float = _f(1e-4, ge=0)  # L2 regularisation coefficient c; AlphaZero: 1e-4
    samples_per_position: float = _f(1.0, gt=0)  # training samples drawn per new position generated (throttles the learner against the actors); AlphaZero chess: of order 1 (700k steps x 4096 over 44M games), not stated as such
    min_buffer_positions: int = _f(10_000, ge=0)  # positions in the buffer before the first training step; no paper value
    max_grad_norm: float | None = _f(None, gt=0)  # clip the gradient's global L2 norm to this before each step; None = no clipping; EfficientZero: 5
    reply_loss_weight: float = _f(0.0, ge=0)  # AlphaZero: weight of an auxiliary head's cross-entropy on the opponent's reply (the next move played); > 0 adds the head to a new network; 0 = no head; KataGo: 0.15
    value_target_mix: float = _f(0.0, ge=0, le=1)  # the value target (1 - m) z + m root value, the game's outcome (MuZero: each unrolled step's n-step return) mixed with the search's value of the position (for the player to move); 0 = z alone; AlphaZero: 0, Oracle's connect4 AlphaZero (Prasad et al. 2019): 0.5
    ema_decay: float = _f(0.0, ge=0, lt=1)  # > 0: self-play, checkpoints and so every match and evaluation use an exponential moving average of the weights, this much of the old average kept per step (at most (1 + t) / (10 + t) at step t, so early averages follow the net); the learner trains its own weights; 0 = off; KataGo and Leela Chess Zero play with averaged weights
    mixed_precision: Literal["auto", "bf16", "off"] = "auto"  # bf16 autocast (+ channels-last) for the training step; "auto": on for conv nets on a CPU with native bf16, off for MLP nets, channels-last fp32 for conv nets on other CPUs, whichever measured fastest there (docs/benchmarks.md); "off": plain fp32; weights stay fp32


@dataclass(frozen=True)
class MuZeroConfig(_Section):
    """Learned-model training (run.algorithm = "muzero"); ignored by AlphaZero."""

    section: ClassVar[str] = "muzero"

    unroll_steps: int = _f(5, ge=0)  # K: steps unrolled through the dynamics per sample; MuZero: 5
    td_steps: int = _f(10, ge=0)  # n of the n-step value targets (bootstrapped from the stored root value); 0 = to the end of the game (board games); MuZero: 10 for Atari, to the end for board games
    td_steps_age_positions: int = _f(0, ge=0)  # EfficientZero's off-policy correction: a sample's n falls by one for every this many positions added to the buffer since it was played (older data bootstraps sooner from the fresher root value), down to 1; 0 = off; needs td_steps > 0; EfficientZero: 0.3 of the run's positions (30,000 of Atari 100k)
    support_size: int = _f(300, ge=1)  # S of the categorical value support over h(x) (2 S + 1 bins); MuZero: 300
    reward_support_size: int = _f(300, ge=1)  # S of the reward support; MuZero: 300
    mask_root_policy: bool = False  # train the root's policy on logits masked to the legal moves (zeroplay before this option); False: unmasked, as every unrolled step and MuZero's pseudocode, so the prediction head learns to give illegal moves no prior (the tree below the root has no mask); docs/muzero.md#illegal-moves-below-the-root
    action_encoding: Literal["auto", "spatial", "columns", "onehot"] = "auto"  # how the dynamics sees a move on a board: "spatial" a plane with the move's cell, "columns" a plane with its column (A == board width: connect4), "onehot" A constant planes (MuZero's Atari); "auto" the first that fits in that order; docs/muzero.md#how-the-dynamics-sees-a-move
    value_transform: Literal["h", "none"] = "h"  # the supports over h(x) ("h", MuZero's Atari) or over x itself ("none": board games' -1/0/1 as classes, whose mean is the expected outcome); docs/muzero.md#value-support
    dynamics_blocks: int | None = _f(None, ge=0)  # residual blocks of the dynamics g; None = network.blocks (h and g alike, MuZero's board games). g runs at every simulation and every unrolled step, so it sets most of the learned model's cost; EfficientZero (Atari): 1
    stem: Literal["auto", "plain", "halve", "downsample"] = "auto"  # the representation's first layers on [C, H, W] observations: "plain" a full-resolution conv (board games), "halve" a stride-2 conv (hidden states on a grid of ceil(H / 2) x ceil(W / 2): a quarter of the cells for every convolution of h, g and f; MinAtar's 10x10 -> 5x5), "downsample" MuZero's Atari stem (/16); "auto": downsample for frames of 32x32 and more, else plain. A hidden grid smaller than the board takes onehot action planes; ignored for flat observations
    head_channels: int = _f(1, ge=1)  # channels of the 1x1 convolution that opens the value and reward heads of a conv net (the features they see are this many planes of the board); AlphaGo Zero's value head: 1; EfficientZero: 16
    value_loss_weight: float = _f(0.25, ge=0)  # weight of the value cross-entropy; MuZero Reanalyze: 0.25
    reward_loss_weight: float = _f(1.0, ge=0)  # weight of the reward (or value prefix) cross-entropies; MuZero, EfficientZero: 1. Where few steps pay (MinAtar Asterix: 0.6% of self-play's), their share of the loss is small beside the value's and the policy's in the trunks they share
    consistency_weight: float = _f(0.0, ge=0)  # weight of EfficientZero's self-supervised consistency loss (predicted vs encoded next latent); 0 = off; EfficientZero: 2
    projection: int = _f(64, ge=1)  # width of the consistency loss's projector and predictor heads; EfficientZero: 256 (Atari)
    reanalyze_fraction: float = _f(0.0, ge=0, le=1)  # share of each batch's start positions re-searched with the newest network, fresh policy and root value written back; MuZero Reanalyze: 0.8 of the samples (with fresh data 0.2)
    value_prefix: int = _f(0, ge=0)  # EfficientZero's value prefix: units of an LSTM in the dynamics whose head predicts the sum of the rewards since its last reset instead of each step's reward (a step's reward is the difference of two prefixes); 0 = off (MuZero's per-step reward); single-agent games only; EfficientZero: 512 (Atari)
    value_prefix_horizon: int = _f(5, ge=1)  # unrolled steps between the value prefix's resets, in training and in search (below every node at a multiple of it); EfficientZero: 5
    fresh_bootstrap: bool = False  # n-step value targets bootstrap from the value the prediction function gives the bootstrap position now (the target network under reanalyze_target_steps, else the net being trained; no search) instead of the root value stored when it was played, which lags the net by the buffer's age; needs td_steps > 0; on in muzero/classic.json (CartPole's checkpoints stopped swinging) and muzero/minatar_freeway.json; muzero-general: use_last_model_value, EfficientZero: the target model's values
    mask_past_open_end: bool = False  # past an open end (a truncated or resigned game, an episode's segment that goes on) only the first unrolled step trains value and reward (towards the end's bootstrap); the steps beyond train nothing instead of an absorbing state's zeros, which tell the model that a game that went on ended there; False: absorbing zeros (the measured figures so far)
    end_loss_weight: float = _f(0.0, ge=0)  # weight of the end head's binary cross-entropy: a head on the dynamics' next state predicts whether the episode has ended there (trained on the unrolls that cross a terminated end), and search discounts each edge by the chance it goes on (a world model's continue predictor, Dreamer's); 0 = no head (MuZero: the value and reward learn the absorbing states instead); docs/muzero.md#asterix-the-model-blind-to-death
    end_window_fraction: float = _f(0.0, ge=0, le=1)  # share of each batch drawn from the last unroll_steps positions of the episodes that terminated, whose unrolls cross the end (uniform draws for the rest; uniform replay only): where deaths are rare (MinAtar Asterix: 1% of positions) the learned model otherwise never learns that the episode ended there; 0 = uniform; docs/muzero.md#asterix-the-model-blind-to-death
    end_window_correction: Literal["off", "value", "all"] = "off"  # importance weights for the end windows' samples, 1 / (N P(i)) under their mixture with uniform draws: "value" weights the value and end heads' losses (what the heads predict at a state is then its uniform mean, while the dynamics, rewards and policy still see every end the windows bring), "all" every loss (the windows then only lower the variance); "off" none: a quarter of each batch from the last moves of dead episodes pulls the value of every state that looks like them toward 0, n-step bootstraps compound the shortfall, and the end head's chance follows the windows' share of ends, not the game's (MinAtar Asterix: values 8x below the returns, the end chance 10x the real one; with "value", seeds 0 and 1, 60 minutes: values and end chance nearer the truth but the finals 0.3 and 1.65 against the default's 3.6 and 7.2, not kept; docs/muzero.md#asterix-the-windows-bias); needs end_window_fraction > 0
    reanalyze_target_steps: int = _f(0, ge=0)  # reanalyze with a target network, a copy of the weights taken again every this many training steps (steadier targets than the net being trained); 0 = the newest net; EfficientZero: 200

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.td_steps_age_positions > 0 and self.td_steps == 0:
            raise ConfigError(f"muzero.td_steps_age_positions = {self.td_steps_age_positions} "
                              f"shortens n-step value targets, but muzero.td_steps = 0 takes "
                              f"them to the end of the game: set td_steps > 0 or leave it 0")
        if self.fresh_bootstrap and self.td_steps == 0:
            raise ConfigError("muzero.fresh_bootstrap = true refreshes the n-step bootstrap, but "
                              "muzero.td_steps = 0 takes value targets to the end of the game "
                              "(no bootstrap): set td_steps > 0 or leave it false")


@dataclass(frozen=True)
class BufferConfig(_Section):
    """Replay buffer of recent self-play positions."""

    section: ClassVar[str] = "buffer"

    capacity_positions: int = _f(1_000_000, ge=1)  # positions kept (FIFO: oldest overwritten first); AlphaGo Zero: the last 500,000 games (~10^8 positions), capped here to fit in memory
    prioritized: bool = False  # sample proportionally to priority**priority_exponent instead of uniformly; AlphaZero: False (uniform), MuZero: True
    priority_exponent: float = _f(1.0, ge=0)  # alpha in P(i) ~ p_i**alpha (0 = uniform); MuZero: 1, prioritised experience replay paper: 0.6
    repeated_positions: Literal["apart", "averaged", "unique"] = "apart"  # copies of one position (same observation, mask and player) in several games: "apart" each trains on its own targets; "averaged" each on the mean targets of all held copies (Prasad's connect4 AlphaZero: position averaging); "unique" the mean, and every distinct position drawn equally often (not with prioritized); AlphaZero only


@dataclass(frozen=True)
class RunConfig(_Section):
    """Checkpoints, evaluation, seeding and logging of the run."""

    section: ClassVar[str] = "run"

    checkpoint_every_steps: int = _f(1000, ge=1)  # training steps between checkpoints; AlphaGo Zero: 1000
    arena_every_steps: int = _f(0, ge=0)  # training steps between arenas (0: at every checkpoint), a multiple of checkpoint_every_steps; the run's last checkpoint always plays one. Self-play may not run far ahead of the learner, so an arena stalls both (docs/tuning.md#arena-frequency)
    arena_games: int = _f(400, ge=0)  # games of each new checkpoint against the previous one (0 = no arena); AlphaGo Zero: 400
    arena_simulations: int = _f(800, ge=1)  # simulations per move in arena games, without noise; AlphaGo Zero evaluated with 1600 (its self-play count), this default matches search.num_simulations
    gating: bool = False  # actors switch to a new checkpoint only if it wins the arena; AlphaGo Zero: True, AlphaZero: False (always the latest)
    gating_threshold: float = _f(0.55, ge=0, le=1)  # gating only: score (draws count half) a new checkpoint needs in the arena; AlphaGo Zero: 0.55
    seed: int = _f(0, ge=0)  # seed of the run's numpy Generator and torch (seeded once, by the CLI)
    log_every: int = _f(100, ge=1)  # training steps between log lines
    device: str = "cpu"  # where the networks, the latents kept during search and the learner's batches live: "cpu", "cuda" or "cuda:N"
    algorithm: Literal["alphazero", "muzero"] = "alphazero"  # "alphazero": search with the game's rules; "muzero": search inside a learned model (representation, dynamics, prediction); the checkpoint's network says which
    backend: Literal["local", "process", "ray"] = "local"  # where self-play runs: "local" interleaves it with learning in one process (bit-reproducible for a seed); "process" runs it in a second process beside the learner (both cores; not bit-reproducible, as it depends on timing); "ray": ray.actors actors on a Ray cluster (the ray section). The old key run.processes=1|2 is read as local|process
    selfplay_processes: int = _f(1, ge=1)  # backend "process" only: self-play processes beside the learner, each with selfplay.num_parallel_games games and its own evaluation cache, sharing one allowance of positions (samples_per_position holds over their sum); more than one keeps both cores busy while the learner waits for games
    keep_checkpoints: int = _f(5, ge=0)  # the newest checkpoints kept in the run directory (0 = keep all); the run's first checkpoint (the arena's anchor) is always kept
    keep_every: int = _f(10_000, ge=0)  # also keep every checkpoint whose step is a multiple of this, for the history (0 = none); the default keeps a run's disk use small (docs/tuning.md#checkpoint-retention)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.arena_every_steps % self.checkpoint_every_steps:
            raise ConfigError(f"run.arena_every_steps must be 0 or a multiple of "
                              f"run.checkpoint_every_steps ({self.checkpoint_every_steps}), "
                              f"got {self.arena_every_steps}")
        if not re.fullmatch(r"cpu|cuda(:\d+)?", self.device):
            raise ConfigError(f"run.device must be 'cpu', 'cuda' or 'cuda:N', got {self.device!r}")


@dataclass(frozen=True)
class RayConfig(_Section):
    """Self-play on a Ray cluster (``run.backend = "ray"``, or ``zeroplay train --ray``)."""

    section: ClassVar[str] = "ray"

    address: str | None = None  # None: start a local cluster sized to the machine; "auto" or "HOST:PORT": join a running one
    actors: int = _f(1, ge=1)  # self-play actors (Ray actors named SelfPlayActor), each playing selfplay.num_parallel_games games
    actor_cpus: float = _f(1.0, gt=0)  # CPUs each actor reserves, and its torch intra-op threads (rounded, at least 1)
    learner_gpus: float = _f(0.0, ge=0)  # GPUs of the learner (the driver process, on the head): more than 0 runs it on cuda
    max_weight_lag: int = _f(20, ge=0)  # the learner pauses while an actor plays with weights more than this many versions old
    moves_per_call: int = _f(8, ge=1)  # moves of all an actor's games per remote call: finished games ship in chunks this size
    max_restarts: int = _f(-1, ge=-1)  # restarts of a dead actor (-1 = unlimited), each from the newest weights


_SECTION_TYPES: dict[str, type] = {
    cls.section: cls
    for cls in (NetworkConfig, SearchConfig, SelfPlayConfig, LearnerConfig, MuZeroConfig,
                BufferConfig, RunConfig, RayConfig)
}


@dataclass(frozen=True)
class TrainConfig:
    """Everything a training run is configured by, one field per section."""

    network: NetworkConfig = field(default_factory=NetworkConfig)  # network size
    search: SearchConfig = field(default_factory=SearchConfig)  # tree search in self-play
    selfplay: SelfPlayConfig = field(default_factory=SelfPlayConfig)  # how actors play
    learner: LearnerConfig = field(default_factory=LearnerConfig)  # optimisation
    muzero: MuZeroConfig = field(default_factory=MuZeroConfig)  # learned-model targets and losses
    buffer: BufferConfig = field(default_factory=BufferConfig)  # replay buffer
    run: RunConfig = field(default_factory=RunConfig)  # checkpoints, arena, seed, logging
    ray: RayConfig = field(default_factory=RayConfig)  # the Ray backend's cluster and actors

    def __post_init__(self) -> None:
        for name, cls in _SECTION_TYPES.items():
            if not isinstance(getattr(self, name), cls):
                raise ConfigError(f"config section {name!r} must be a {cls.__name__}, "
                                  f"got {type(getattr(self, name)).__name__}")
        if self.learner.min_buffer_positions > self.buffer.capacity_positions:
            raise ConfigError(
                f"learner.min_buffer_positions ({self.learner.min_buffer_positions}) exceeds "
                f"buffer.capacity_positions ({self.buffer.capacity_positions}): training would never start")
        repeats = self.buffer.repeated_positions
        if repeats != "apart" and self.run.algorithm != "alphazero":
            raise ConfigError(f"buffer.repeated_positions = {repeats!r} averages AlphaZero's "
                              f"targets; with run.algorithm = {self.run.algorithm!r} use 'apart'")
        if self.learner.reply_loss_weight > 0 and self.run.algorithm != "alphazero":
            raise ConfigError(f"learner.reply_loss_weight = {self.learner.reply_loss_weight} adds "
                              f"AlphaZero's reply head; run.algorithm = {self.run.algorithm!r} "
                              f"has none: leave it 0")
        if self.muzero.end_window_fraction > 0 and (self.buffer.prioritized
                                                    or self.run.algorithm != "muzero"):
            raise ConfigError(f"muzero.end_window_fraction = {self.muzero.end_window_fraction} "
                              f"mixes MuZero's uniform draws with windows near the ends; it needs "
                              f"run.algorithm = 'muzero' and buffer.prioritized = false")
        if self.muzero.end_window_correction != "off" and self.muzero.end_window_fraction == 0:
            raise ConfigError(f"muzero.end_window_correction = "
                              f"{self.muzero.end_window_correction!r} weights the end windows' "
                              f"samples; muzero.end_window_fraction = 0 draws none: set it > 0 "
                              f"or leave the correction 'off'")
        if repeats == "unique" and self.buffer.prioritized:
            raise ConfigError("buffer.repeated_positions = 'unique' sets the sampling weights "
                              "itself: it cannot be combined with buffer.prioritized = true")
