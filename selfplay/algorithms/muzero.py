"""MuZero: search inside a learned model (representation h, dynamics g, prediction f); targets
are K-step unrolls of the stored games with n-step value targets, rewards and search policies.

Only the root sees the game's rules (its legal moves); every step inside the tree is the
model's. Values are for the player to move at each unrolled step and rewards for the player who
acted (the sign convention of ``networks.LearnedModel``), so the same code serves single-player
Gymnasium games (discount gamma) and alternating board games (discount -1 across a turn).
Reanalyze (``muzero.reanalyze_fraction``) re-searches a share of each batch's start positions
with the newest network and writes the fresh policy and root value back into the buffer.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from engine import ILLEGAL_LOGIT
from engine.players import entry_point, play_knobs
from networks import LearnedModel, MuZeroNet, consistency_loss
from networks.support import scalar_to_support
from selfplay.algorithms import gumbel_knobs, run_search
from selfplay.algorithms.alphazero import importance_weights
from selfplay.errors import ConfigError

NETWORK_KIND = "muzero"
NETWORK_CLASS = MuZeroNet
DOWNSAMPLE_FROM = 32  # frames this large or larger go through the downsampling stem


@dataclass(frozen=True)
class UnrollBatch:
    """N sampled positions with their K-step unrolls (the learner's input)."""

    observations: np.ndarray  # [N, *observation_shape] float32, the start positions
    legal_masks: np.ndarray  # [N, A] bool, legal moves at the start (policy target masked there)
    actions: np.ndarray  # [N, K] int64, actions unrolled through the dynamics
    values: np.ndarray  # [N, K+1] float32, n-step value targets
    rewards: np.ndarray  # [N, K+1] float32, reward targets of the step into k (k = 0 unused)
    policies: np.ndarray  # [N, K+1, A] float32, policy targets
    inside: np.ndarray  # [N, K+1] bool, step k lies inside its game
    known: np.ndarray | None = None  # [N, K+1] bool, step k's value and reward are targets (Windows.known: not beyond the first step past an open end); None = every step
    full_search: np.ndarray | None = None  # [N, K+1] bool, step k's policy is a target (inside, and a full search); None = wherever inside
    weights: np.ndarray | None = None  # [N] float32 importance weights (prioritised replay)
    next_observations: np.ndarray | None = None  # [N, K+1, *observation_shape] for the consistency loss
    ended: np.ndarray | None = None  # [N, K+1] bool, step k lies past a terminated end (the end head's target); None = no end head
    ended_known: np.ndarray | None = None  # [N, K+1] bool, step k's end target is a fact (Windows.known: past an open end only its first step, which went on)
    window_weights: np.ndarray | None = None  # [N] float32, 1 / (N P(i)) under the end windows' mixture (muzero.end_window_correction); None = no correction


def check_game(game) -> None:
    if game.num_players > 2:
        raise ValueError(f"muzero here serves 1 or 2 players; {game.name} has {game.num_players}")


def build_network(game, config, *, seed: int) -> MuZeroNet:
    """h, g and f for ``game``, sized by ``config.network`` with ``config.muzero``'s supports;
    the initial weights depend only on ``seed``."""
    network, muzero = config.network, config.muzero
    if muzero.value_prefix and game.num_players != 1:
        raise ConfigError(f"muzero.value_prefix = {muzero.value_prefix} sums one agent's rewards; "
                          f"{game.name} has {game.num_players} players, whose rewards change "
                          "point of view at every move: leave it 0")
    shape = tuple(game.observation_shape)
    stem = muzero.stem
    if len(shape) != 3:
        stem = "plain"
    elif stem == "auto":
        stem = "downsample" if min(shape[1:]) >= DOWNSAMPLE_FROM else "plain"
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return MuZeroNet(shape, game.num_actions, blocks=network.blocks,
                         channels=network.channels, hidden=network.hidden,
                         support_size=muzero.support_size,
                         reward_support_size=muzero.reward_support_size,
                         stem=stem,
                         projection=muzero.projection if muzero.consistency_weight > 0 else 0,
                         value_transform=muzero.value_transform,
                         action_encoding=muzero.action_encoding,
                         dynamics_blocks=muzero.dynamics_blocks,
                         value_prefix=muzero.value_prefix,
                         value_prefix_horizon=muzero.value_prefix_horizon,
                         value_channels=muzero.head_channels,
                         end_head=muzero.end_loss_weight > 0)


def _learned_model(game, net, batch_size: int, node_capacity: int) -> LearnedModel:
    return LearnedModel(net, batch_size, node_capacity, num_players=game.num_players,
                        discount=game.discount)


def _observations(states) -> tuple[np.ndarray, np.ndarray]:
    observations = np.stack([s.observation(max(s.current_player(), 0)) for s in states])
    legal = np.stack([s.legal_actions_mask() for s in states])
    return observations.astype(np.float32), legal


class LearnedRoots:
    """The learned model over B games: the roots are the games' real observations."""

    def __init__(self, game, net, batch_size: int, node_capacity: int):
        self.model = _learned_model(game, net, batch_size, node_capacity)

    def set_roots(self, states) -> None:
        self.model.set_roots(*_observations(states))


def search_roots(game, net, batch_size: int, node_capacity: int, search_config,
                 rng: np.random.Generator) -> LearnedRoots:
    return LearnedRoots(game, net, batch_size, node_capacity)


class LearnedSearchPlayer:
    """An ``engine.Player`` that searches inside a MuZero network's model (no root noise, the
    most visited move)."""

    def __init__(self, game, net, num_simulations: int, name: str, **search_kwargs):
        self.game = game
        self.net = net
        self.num_simulations = num_simulations
        self.name = name
        self.search_kwargs = {"dirichlet_fraction": 0.0, "temperature": 0.0, **search_kwargs}

    def search(self, states, rng: np.random.Generator):
        roots = LearnedRoots(self.game, self.net, len(states), self.num_simulations + 1)
        roots.set_roots(states)
        search, knobs = entry_point(play_knobs(self.search_kwargs))
        return search(roots.model, num_simulations=self.num_simulations, rng=rng, **knobs)

    def choose(self, states, rng: np.random.Generator) -> np.ndarray:
        return self.search(states, rng).action


def player(game, net, num_simulations: int, name: str, backend: str = "auto",
           **search_kwargs) -> LearnedSearchPlayer:
    """Search inside the learned model (torch: ``backend`` is for known-rules evaluators)."""
    return LearnedSearchPlayer(game, net, num_simulations, name, **search_kwargs)


# --- targets ---------------------------------------------------------------------------------

def _td_steps(muzero_config) -> int | None:
    """n of the value targets: the config's, or to the end of the game (None) when it says 0
    (board games)."""
    n = muzero_config.td_steps
    return None if n == 0 else n


def td_steps_by_age(muzero_config, ages: np.ndarray) -> int | np.ndarray | None:
    """The n of each sample's value target: ``_td_steps``, or under EfficientZero's off-policy
    correction (``muzero.td_steps_age_positions`` > 0) one less for every that many positions
    added since the sample was played, down to 1: the older the data, the less of its stored
    (older policy's) rewards and the sooner the bootstrap. ages: [N] ``buffer.ages``."""
    n, every = _td_steps(muzero_config), muzero_config.td_steps_age_positions
    if n is None or every == 0:
        return n
    return np.clip(n - np.asarray(ages, np.int64) // every, 1, n)


def reanalyze(buffer, sample, net, game, config, rng: np.random.Generator) -> int:
    """Fresh policy and root-value targets from the newest network for a share
    (``muzero.reanalyze_fraction``) of the sampled start positions, written back into the buffer.
    Returns how many positions were rewritten."""
    fraction = config.muzero.reanalyze_fraction
    count = int(round(fraction * len(sample.indices)))
    if count == 0:
        return 0
    rows = rng.choice(len(sample.indices), size=count, replace=False)
    sims = config.search.num_simulations
    model = _learned_model(game, net, count, sims + 1)
    model.set_roots(sample.observations[rows], sample.legal_masks[rows])
    out = run_search(model, gumbel=config.search.gumbel, num_simulations=sims, rng=rng,
                     gumbel_knobs=gumbel_knobs(game, config.search, self_play=False),
                     puct_knobs=dict(dirichlet_fraction=0.0, temperature=1.0))
    return buffer.update_targets(sample.indices[rows], sample.game_ids[rows],
                                 policies=out.policy, root_values=out.root_value)


def prediction_values(net: MuZeroNet, observations: np.ndarray) -> np.ndarray:
    """[M] float64: the values h and f give ``observations`` [M, *observation_shape] (for the
    player to move), in evaluation mode (batch norm's running statistics, as search uses), no
    gradient; the net's training mode is left as it was."""
    device = next(net.parameters()).device
    was_training = net.training
    net.eval()
    try:
        with torch.no_grad():
            out = net.initial_inference(torch.as_tensor(observations, dtype=torch.float32,
                                                        device=device))
        return out.value_scalar.double().cpu().numpy().reshape(-1)
    finally:
        net.train(was_training)


def make_batch(buffer, sample, rng: np.random.Generator, *, game, config, net=None
               ) -> UnrollBatch:
    """K-step unroll windows from the sampled positions (reanalysed first when configured;
    under ``muzero.fresh_bootstrap`` the n-step targets bootstrap from ``net``'s values)."""
    muzero = config.muzero
    if net is not None and muzero.reanalyze_fraction > 0:
        reanalyze(buffer, sample, net, game, config, rng)
    fresh = (None if net is None or not muzero.fresh_bootstrap
             else lambda observations: prediction_values(net, observations))
    windows = buffer.windows(sample.indices, unroll_steps=muzero.unroll_steps,
                             td_steps=td_steps_by_age(muzero, buffer.ages(sample.indices)),
                             discount=game.discount, rng=rng,
                             with_observations=muzero.consistency_weight > 0,
                             num_players=game.num_players,
                             root_value_mix=config.learner.value_target_mix,
                             bootstrap_values=fresh)
    full_search = (None if np.array_equal(windows.full_search, windows.inside)
                   else windows.full_search)
    end_head = muzero.end_loss_weight > 0
    batch = UnrollBatch(
        observations=sample.observations, legal_masks=sample.legal_masks,
        actions=windows.actions, values=windows.values, rewards=windows.rewards,
        policies=windows.policies, inside=windows.inside,
        known=(windows.known if muzero.mask_past_open_end and not windows.known.all()
               else None), full_search=full_search,
        weights=importance_weights(sample, len(buffer), config.buffer.prioritized),
        next_observations=windows.observations,
        ended=~windows.inside & windows.terminated[:, None] if end_head else None,
        ended_known=windows.known if end_head else None,
        window_weights=window_weights(sample, len(buffer), muzero))
    if config.selfplay.augment_symmetries and game.symmetries:
        batch = augment(batch, game.symmetries, rng)
    return batch


def window_weights(sample, buffer_size: int, muzero) -> np.ndarray | None:
    """[N] the importance weights 1 / (N P(i)) of positions drawn from the end windows' mixture
    with uniform draws (mean 1 over the mixture: a uniform draw's expectation), where
    ``muzero.end_window_correction`` asks for them; None otherwise. Unnormalised, unlike
    prioritised replay's: a window's sample weighs its share of the buffer, the others
    1 / (1 - fraction)."""
    if muzero.end_window_correction == "off" or muzero.end_window_fraction == 0:
        return None
    return (1.0 / (buffer_size * sample.probabilities)).astype(np.float32)


def augment(batch: UnrollBatch, symmetries, rng: np.random.Generator) -> UnrollBatch:
    """Each unroll through a random element of the game's symmetry group (identity included):
    its start position and legal mask, every step's policy target and next observation, and
    the actions unrolled (an action id goes to its image, the inverse of the permutation that
    moves policies)."""
    choice = rng.integers(len(symmetries) + 1, size=len(batch.observations))
    obs, legal = batch.observations.copy(), batch.legal_masks.copy()
    actions, policies = batch.actions.copy(), batch.policies.copy()
    following = None if batch.next_observations is None else batch.next_observations.copy()
    for k, symmetry in enumerate(symmetries, start=1):
        idx = np.flatnonzero(choice == k)
        if not len(idx):
            continue
        obs[idx] = symmetry.transform_observation(batch.observations[idx])
        legal[idx] = symmetry.transform_policy(batch.legal_masks[idx])
        policies[idx] = symmetry.transform_policy(batch.policies[idx])
        actions[idx] = symmetry.transform_actions(batch.actions[idx])
        if following is not None:
            following[idx] = symmetry.transform_observation(batch.next_observations[idx])
    return dataclasses.replace(batch, observations=obs, legal_masks=legal, actions=actions,
                               policies=policies, next_observations=following)


# --- loss ------------------------------------------------------------------------------------

def _scale_gradient(x: torch.Tensor, scale: float) -> torch.Tensor:
    """x in the forward pass; its gradient times ``scale`` in the backward pass."""
    return x * scale + x.detach() * (1.0 - scale)


def _cross_entropy(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    return -(target * F.log_softmax(logits.float(), dim=-1)).sum(-1)


@dataclass(frozen=True)
class StepTerms:
    """The unroll's terms step by step, as the loss computes them: index k of each list is step
    k's [N] float tensor (k = 0 the root; the rewards' entry at k = 0 is a zero placeholder)."""

    policy: list  # K+1 x [N], policy cross-entropy, 0 where the step's policy is no target
    value: list  # K+1 x [N], value cross-entropy against the two-hot n-step target
    reward: list  # K+1 x [N], reward cross-entropy of the step into k
    value_scalar: list  # K+1 x [N], the predicted value back in scalar space (h^-1 of the mean)
    reward_scalar: list  # K+1 x [N], the predicted reward back in scalar space

    def append(self, *terms: torch.Tensor) -> None:
        """Adds one step's terms, in the fields' order."""
        for field, term in zip(dataclasses.fields(self), terms, strict=True):
            getattr(self, field.name).append(term)


def _masked_mean(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """[K] the mean of x [N, K] over the rows where mask [N, K] holds, per column; 0 where none."""
    mask = mask.float()
    return (x * mask).sum(0) / mask.sum(0).clamp_min(1.0)


def _pooled_mean(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """[1] the mean of x over every entry where mask holds; 0 where none."""
    return _masked_mean(x.reshape(-1, 1), mask.reshape(-1, 1))


def unroll_metrics(terms: StepTerms, values: torch.Tensor, rewards: torch.Tensor,
                   inside: torch.Tensor, targets: torch.Tensor,
                   known: torch.Tensor) -> dict[str, float]:
    """Per unroll step k = 0..K, from the tensors the loss already has (no extra inference):

    - ``policy_k<k>``, ``value_k<k>``, ``reward_k<k>`` (k >= 1): the step's unscaled
      cross-entropy, averaged over the rows the loss trains there (the policy's: where it is a
      target; value and reward: where ``known``, absorbing steps' zero targets included);
    - ``value_error_k<k>``: mean |predicted - target| in scalar space over the rows whose step k
      lies inside the game; ``reward_error_k<k>`` (k >= 1) the same for the reward of the step
      into k over the rows whose step k - 1 was inside (real moves, the last one included);
    - ``value_error_past_end``: the same for the values of the known steps past the end (the
      first's target the bootstrap of an open end, the rest 0), all k >= 1 together;
      ``reward_error_nonzero`` for the rewards of the real moves whose reward is not 0 (a
      board game's winning and losing moves), all k together.

    values, rewards [N, K+1] float targets; inside, targets, known [N, K+1] bool."""
    with torch.no_grad():
        policy, value, reward = (torch.stack([t.float() for t in ts], 1)
                                 for ts in (terms.policy, terms.value, terms.reward))
        value_errors = (torch.stack([v.float() for v in terms.value_scalar], 1) - values).abs()
        reward_errors = (torch.stack([r.float() for r in terms.reward_scalar], 1)
                         - rewards).abs()[:, 1:]
        # name -> (the first step it has, its [K+1] or [K] per-step means)
        per_step = {"policy": (0, _masked_mean(policy, targets)),
                    "value": (0, _masked_mean(value, known)),
                    "reward": (1, _masked_mean(reward[:, 1:], known[:, 1:])),
                    "value_error": (0, _masked_mean(value_errors, inside)),
                    "reward_error": (1, _masked_mean(reward_errors, inside[:, :-1]))}
        # name -> a mean over every step k >= 1 at once
        pooled = {"value_error_past_end": _pooled_mean(value_errors[:, 1:],
                                                       known[:, 1:] & ~inside[:, 1:]),
                  "reward_error_nonzero": _pooled_mean(
                      reward_errors, inside[:, :-1] & (rewards[:, 1:] != 0))}
        names = [f"{name}_k{first + k}" for name, (first, means) in per_step.items()
                 for k in range(len(means))] + list(pooled)
        flat = torch.cat([means for _, means in per_step.values()]
                         + list(pooled.values())).cpu().tolist()
    return dict(zip(names, flat))


def value_prefix_targets(rewards: torch.Tensor, horizon: int) -> torch.Tensor:
    """EfficientZero's value-prefix targets: rewards [N, K+1] (the step into k; k = 0 unused) ->
    [N, K+1] where entry k is the sum of the rewards of steps s..k, s the first step after the
    last reset (steps 1, 1 + horizon, 1 + 2 horizon, ...); entry 0 stays 0. Past a game's end
    the rewards are 0, so the prefix holds."""
    out = torch.zeros_like(rewards)
    for start in range(1, rewards.shape[1], horizon):
        out[:, start:start + horizon] = rewards[:, start:start + horizon].cumsum(1)
    return out


def loss(net: MuZeroNet, batch: UnrollBatch, learner) -> tuple[torch.Tensor, dict, np.ndarray]:
    """MuZero's loss over the unroll: policy and value cross-entropies at every step, reward
    cross-entropies at steps 1..K, the unrolled steps weighted 1/K and the dynamics' gradient
    halved at each step, the value terms weighted ``muzero.value_loss_weight`` and the reward
    terms ``muzero.reward_loss_weight``; plus the consistency loss when
    ``muzero.consistency_weight`` > 0, and the end head's binary cross-entropies (has the episode
    ended at step k) weighted ``muzero.end_loss_weight`` when the batch has end targets.
    With a value prefix (the net's ``value_prefix`` > 0) the reward cross-entropies are the
    prefixes' against ``value_prefix_targets``, the LSTM state reset every
    ``value_prefix_horizon`` steps, and the per-step reward metrics are of the prefixes'
    differences (the rewards search sees)."""
    config = learner.algorithm_config
    steps = batch.actions.shape[1]
    obs = learner.prepare_input(learner.tensor(batch.observations))
    legal = learner.tensor(batch.legal_masks, bool)
    actions = learner.tensor(batch.actions)
    values = learner.tensor(batch.values)
    rewards = learner.tensor(batch.rewards)
    policies = learner.tensor(batch.policies)
    inside = learner.tensor(batch.inside).float()
    # Value and reward losses only where the targets are facts (not past an open end's first step).
    known = (torch.ones_like(inside) if batch.known is None
             else learner.tensor(batch.known).float())
    # The policy loss only where the step's policy is a target (inside, and a full search).
    targets = inside if batch.full_search is None else learner.tensor(batch.full_search).float()
    weights = (torch.ones(len(values), device=values.device) if batch.weights is None
               else learner.tensor(batch.weights, np.float32))
    value_targets = scalar_to_support(values, net.support_size, net.transformed)
    horizon = net.value_prefix_horizon if getattr(net, "value_prefix", 0) else None
    reward_targets = scalar_to_support(
        rewards if horizon is None else value_prefix_targets(rewards, horizon),
        net.reward_support_size, net.transformed)

    with learner.autocast():
        first = net.initial_inference(obs)
    root_logits = first.policy_logits.float().masked_fill(~legal, ILLEGAL_LOGIT)
    # The root's policy loss on the unmasked logits, as at every other step (MuZero's
    # pseudocode): the target puts nothing on illegal moves, so f learns to give them no prior
    # from every real position, the prior the tree below the root relies on, where no rules
    # mask them (docs/muzero.md#illegal-moves-below-the-root).
    trained_logits = root_logits if config.mask_root_policy else first.policy_logits
    policy_loss = _cross_entropy(trained_logits, policies[:, 0])
    if batch.full_search is not None:
        policy_loss = policy_loss * targets[:, 0]
    value_loss = _cross_entropy(first.value_logits, value_targets[:, 0])
    reward_loss = torch.zeros_like(value_loss)
    consistency = torch.zeros_like(value_loss)
    # The end head's binary cross-entropy (ended past a terminated end, not inside or at the
    # first step past an open end), and its predicted chances for the metrics.
    end_loss = torch.zeros_like(value_loss)
    ended = None if batch.ended is None else learner.tensor(batch.ended).float()
    ended_known = None if batch.ended is None else learner.tensor(batch.ended_known).float()
    end_chances = []
    # Each step's unscaled terms and scalar predictions, for the per-step metrics.
    per_step = StepTerms(policy=[policy_loss], value=[value_loss],
                         reward=[torch.zeros_like(value_loss)], value_scalar=[first.value_scalar],
                         reward_scalar=[torch.zeros_like(value_loss)])
    hidden = first.hidden
    lstm_state, prefix = None, None  # the value prefix's state and prediction before step k
    for k in range(1, steps + 1):
        hidden = _scale_gradient(hidden, 0.5)
        if horizon is not None and (k - 1) % horizon == 0:
            lstm_state, prefix = None, None  # reset, as search resets below such a depth
        with learner.autocast():
            step = (net.recurrent_inference(hidden, actions[:, k - 1]) if horizon is None
                    else net.recurrent_inference(hidden, actions[:, k - 1], lstm_state))
        hidden = step.hidden
        step_reward_scalar = step.reward_scalar
        if horizon is not None:  # the step's reward: the prefix less the one before it
            step_reward_scalar = step.reward_scalar - (0.0 if prefix is None else prefix)
            lstm_state, prefix = step.lstm_state, step.reward_scalar
        scale = 1.0 / steps
        step_policy = targets[:, k] * _cross_entropy(step.policy_logits, policies[:, k])
        step_value = known[:, k] * _cross_entropy(step.value_logits, value_targets[:, k])
        step_reward = known[:, k] * _cross_entropy(step.reward_logits, reward_targets[:, k])
        policy_loss = policy_loss + scale * step_policy
        value_loss = value_loss + scale * step_value
        reward_loss = reward_loss + scale * step_reward
        per_step.append(step_policy, step_value, step_reward, step.value_scalar,
                        step_reward_scalar)
        end_logit = getattr(step, "end_logit", None)
        if ended is not None and end_logit is not None:
            end_loss = end_loss + scale * ended_known[:, k] * F.binary_cross_entropy_with_logits(
                end_logit.float(), ended[:, k], reduction="none")
            end_chances.append(torch.sigmoid(end_logit.detach().float()))
        if config.consistency_weight > 0 and batch.next_observations is not None:
            next_obs = learner.tensor(batch.next_observations[:, k])
            with torch.no_grad(), learner.autocast():  # h alone: f's outputs are no target
                target = net.project(net.representation(learner.prepare_input(next_obs)),
                                     predictor=False)
            with learner.autocast():
                predicted = net.project(hidden, predictor=True)
            consistency = consistency + scale * inside[:, k] * consistency_loss(
                predicted.float(), target.float())
    # Under muzero.end_window_correction the value and end heads (or every loss) learn what a
    # uniform draw would teach them; the metrics stay each term's unweighted mean.
    heads = 1.0
    if batch.window_weights is not None:
        window = learner.tensor(batch.window_weights, np.float32)
        if config.end_window_correction == "all":
            weights = weights * window
        else:
            heads = window
    per_sample = (policy_loss + config.value_loss_weight * heads * value_loss
                  + config.reward_loss_weight * reward_loss
                  + config.consistency_weight * consistency
                  + config.end_loss_weight * heads * end_loss)
    total = (per_sample * weights).mean()
    with torch.no_grad():
        value_errors = (first.value_scalar.float() - values[:, 0]).abs().cpu().numpy()
        probs = F.softmax(root_logits, dim=-1)
        entropy = -(probs * F.log_softmax(root_logits, dim=-1).clamp_min(-30)).sum(-1).mean()
    metrics = {
        "policy_loss": float(policy_loss.detach().mean()),
        "value_loss": float(value_loss.detach().mean()),
        "reward_loss": float(reward_loss.detach().mean()),
        "consistency_loss": float(consistency.detach().mean()),
        "policy_entropy": float(entropy),
        "value_error": float(value_errors.mean()),
        **unroll_metrics(per_step, values, rewards, inside.bool(), targets.bool(), known.bool()),
    }
    if end_chances:  # the end head's chance where the episode has ended, and inside it (k >= 1)
        with torch.no_grad():
            chances = torch.stack(end_chances, 1)
            metrics.update({
                "end_loss": float(end_loss.detach().mean()),
                "end_chance_past_end": float(_pooled_mean(chances, ended[:, 1:].bool())),
                "end_chance_inside": float(_pooled_mean(chances, inside[:, 1:].bool()))})
    return total, metrics, value_errors
