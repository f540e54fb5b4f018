"""AlphaZero: search with the game's real rules and a policy-value network; targets are the
search's policy and the game's outcome z (K = 0 unroll steps, n = to the end of the game)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from engine import ILLEGAL_LOGIT, KnownRulesModel, MixedEvaluator, RolloutEvaluator, SearchPlayer
from networks import AlphaZeroNet, CachedEvaluator, NetworkEvaluator
from networks.evaluator import cpu_has_fast_bf16
from selfplay.config import SearchConfig
from selfplay.errors import missing_package

NETWORK_KIND = "alphazero"
NETWORK_CLASS = AlphaZeroNet


@dataclass(frozen=True)
class TrainingBatch:
    """Samples for one step (after augmentation)."""

    observations: np.ndarray  # [N, *observation_shape] float32
    legal_masks: np.ndarray  # [N, A] bool
    policies: np.ndarray  # [N, A] float32, search policy targets
    values: np.ndarray  # [N] float32, value targets for the player to move: the outcome z, mixed with the root value by learner.value_target_mix
    weights: np.ndarray | None = None  # [N] float32 importance weights (prioritised replay)
    full_search: np.ndarray | None = None  # [N] bool, the policy is a target (playout cap randomization); None = all
    replies: np.ndarray | None = None  # [N] int64, the next move played (the reply head's target), -1 where none; None without the head


def check_game(game) -> None:
    """Known-rules search needs states that clone exactly (environments say so themselves)."""
    if game.num_players > 2:
        raise ValueError(f"alphazero here serves 1 or 2 players; {game.name} has {game.num_players}")
    game.check_cloneable()  # a one-line ValueError that says to use --algo muzero


def build_network(game, config, *, seed: int) -> AlphaZeroNet:
    """A fresh policy-value net for ``game`` sized by ``config.network``; the initial weights
    depend only on ``seed`` (torch's global generator is restored afterwards)."""
    network = config.network
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return AlphaZeroNet(
            game.observation_shape, game.num_actions, blocks=network.blocks,
            channels=network.channels, hidden=network.hidden,
            value_head="tanh" if game.num_players == 2 else "scalar",
            reply_head=config.learner.reply_loss_weight > 0)


class KnownRulesRoots:
    """Known-rules search over B games: the game's state pool and the network's evaluations."""

    def __init__(self, game, net, batch_size: int, node_capacity: int, search_config,
                 rng: np.random.Generator):
        evaluator = evaluator_for(net, search_config.eval_cache_entries,
                                  search_config.inference_backend)
        if search_config.rollout_mix > 0:
            evaluator = MixedEvaluator(evaluator, RolloutEvaluator(game.num_actions),
                                       search_config.rollout_mix)
        self.model = KnownRulesModel(game, batch_size, node_capacity, evaluator, rng)

    def set_roots(self, states) -> None:
        for row, state in enumerate(states):
            self.model.set_root(row, state)


def search_roots(game, net, batch_size: int, node_capacity: int, search_config,
                 rng: np.random.Generator) -> KnownRulesRoots:
    return KnownRulesRoots(game, net, batch_size, node_capacity, search_config, rng)


def augment(batch: TrainingBatch, symmetries, rng: np.random.Generator) -> TrainingBatch:
    """Each sample through a random element of the game's symmetry group (identity included)."""
    if not symmetries:
        return batch
    choice = rng.integers(len(symmetries) + 1, size=len(batch.values))
    obs, legal, policy = (batch.observations.copy(), batch.legal_masks.copy(),
                          batch.policies.copy())
    replies = None if batch.replies is None else batch.replies.copy()
    for k, symmetry in enumerate(symmetries, start=1):
        idx = np.flatnonzero(choice == k)
        if len(idx):
            obs[idx] = symmetry.transform_observation(batch.observations[idx])
            legal[idx] = symmetry.transform_policy(batch.legal_masks[idx])
            policy[idx] = symmetry.transform_policy(batch.policies[idx])
            if replies is not None:
                moved = idx[batch.replies[idx] >= 0]
                replies[moved] = symmetry.transform_actions(batch.replies[moved])
    return TrainingBatch(obs, legal, policy, batch.values, batch.weights, batch.full_search,
                         replies)


def value_targets(outcomes: np.ndarray, root_values: np.ndarray, mix: float) -> np.ndarray:
    """[N] float32: ``(1 - mix) z + mix v_root``, the outcome (the buffer's value to the end)
    mixed with the search's value of the same position, both for the player to move. The
    outcome is unbiased but noisy (one game's result, whatever later mistakes); the root value
    is the search's view of this position, biased by the network it used."""
    if mix == 0:
        return outcomes
    return ((1.0 - mix) * outcomes + mix * root_values).astype(np.float32)


def importance_weights(sample, buffer_size: int, prioritized: bool) -> np.ndarray | None:
    """Prioritised replay's importance weights 1 / (N P(i)), normalised by the largest (beta =
    1: full correction); None when sampling is uniform."""
    if not prioritized:
        return None
    weights = 1.0 / (buffer_size * sample.probabilities)
    return (weights / weights.max()).astype(np.float32)


def make_batch(buffer, sample, rng: np.random.Generator, *, game, config, net=None
               ) -> TrainingBatch:
    """The sampled positions with their search policies and value targets, through a random
    symmetry when ``selfplay.augment_symmetries`` is on."""
    batch = TrainingBatch(
        observations=sample.observations, legal_masks=sample.legal_masks,
        policies=sample.policies,
        values=value_targets(sample.values, sample.root_values, config.learner.value_target_mix),
        weights=importance_weights(sample, len(buffer), config.buffer.prioritized),
        full_search=None if sample.full_search.all() else sample.full_search,
        replies=sample.next_actions if config.learner.reply_loss_weight > 0 else None)
    if config.selfplay.augment_symmetries:
        batch = augment(batch, game.symmetries, rng)
    return batch


def loss(net, batch: TrainingBatch, learner) -> tuple[torch.Tensor, dict, np.ndarray]:
    """Policy cross-entropy (over the rows whose policies are targets) + squared value error
    (L2 through the optimiser's weight decay).

    Returns the loss, its parts and diagnostics as floats, and |v - z| per sample."""
    obs = learner.tensor(batch.observations, np.float32)
    obs = learner.prepare_input(obs)
    legal = learner.tensor(batch.legal_masks, bool)
    target_policy = learner.tensor(batch.policies, np.float32)
    target_value = learner.tensor(batch.values, np.float32)
    reply_weight = learner.config.reply_loss_weight if batch.replies is not None else 0.0
    if reply_weight > 0 and getattr(net, "reply", None) is None:
        raise ValueError("learner.reply_loss_weight > 0 needs a network with a reply head, and "
                         "this run's was built without one: start a new run (not --resume)")
    with learner.autocast():
        if reply_weight > 0:
            logits, value, reply_logits = net.heads(obs)
        else:
            (logits, value), reply_logits = net(obs), None
    logits, value = logits.float(), value.float()
    log_policy = F.log_softmax(logits.masked_fill(~legal, ILLEGAL_LOGIT), dim=-1)
    weights = (torch.ones_like(target_value) if batch.weights is None
               else learner.tensor(batch.weights, np.float32))
    policy_errors = -(target_policy * log_policy).sum(-1) * weights
    if batch.full_search is None:
        policy_loss = policy_errors.mean()
    else:  # fast searches' policies are not targets: the mean over the full searches' rows
        full = learner.tensor(batch.full_search, bool).float()
        policy_loss = (policy_errors * full).sum() / full.sum().clamp_min(1.0)
    value_loss = ((value - target_value) ** 2 * weights).mean()
    total = policy_loss + value_loss
    reply_loss = None
    if reply_logits is not None:  # the opponent's reply, where the game went on
        replies = learner.tensor(batch.replies, np.int64)
        played = (replies >= 0).float()
        reply_errors = F.cross_entropy(reply_logits.float(), replies.clamp_min(0),
                                       reduction="none")
        reply_loss = (reply_errors * played * weights).sum() / played.sum().clamp_min(1.0)
        total = total + reply_weight * reply_loss
    with torch.no_grad():
        probs = log_policy.exp()
        entropy = -(probs * log_policy.clamp_min(-30)).sum(-1).mean()
        target_entropy = -(target_policy * torch.log(target_policy.clamp_min(1e-12))).sum(-1).mean()
        value_errors = (value - target_value).abs().cpu().numpy()
    metrics = {
        "policy_loss": float(policy_loss.detach()),
        "value_loss": float(value_loss.detach()),
        "policy_entropy": float(entropy),
        "policy_kl": float(policy_loss.detach() - target_entropy),
        "value_error": float(value_errors.mean()),
    }
    if reply_loss is not None:
        metrics["reply_loss"] = float(reply_loss.detach())
    return total, metrics, value_errors


def player(game, net, num_simulations: int, name: str, backend: str = "auto",
           **search_kwargs) -> SearchPlayer:
    """Known-rules search with the network's priors and values (no noise, most visited), the
    network run by ``backend`` (see ``evaluator_for``)."""
    return SearchPlayer(game, evaluator(net, backend), num_simulations, name=name,
                        **search_kwargs)


def evaluator(net, backend: str = "auto"):
    """The network as a known-rules leaf evaluator for play and analysis (fixed weights; analyze's
    --mix mixes rollouts into it): the default evaluation cache, and by default the fastest
    backend here ("auto": OpenVINO where installed, on the CPU; torch otherwise)."""
    return evaluator_for(net, SearchConfig().eval_cache_entries, backend)


def evaluator_for(net, cache_entries: int, backend: str = "torch"):
    """The network's evaluator (``backend``: "torch" on the net's device, "openvino" on the CPU,
    or "auto", OpenVINO where it is installed) behind a cache of ``cache_entries`` positions
    (none for 0). Off the CPU (a GPU) it is torch whatever ``backend`` says."""
    device = _device_of(net)
    inner = None
    if backend in ("openvino", "auto") and device.type == "cpu":
        try:
            from networks.openvino_evaluator import OpenVINOEvaluator
        except ImportError as error:
            if not missing_package(error, "openvino"):
                raise
            if backend == "openvino":
                raise ValueError("search.inference_backend = openvino needs OpenVINO, which is "
                                 "not installed: pip install 'zeroplay[openvino]'") from None
        else:
            inner = OpenVINOEvaluator(net, precision="bf16" if cpu_has_fast_bf16() else "f32",
                                      threads=torch.get_num_threads())
    if inner is None:
        inner = NetworkEvaluator(net, device=device)
    return CachedEvaluator(inner, cache_entries) if cache_entries else inner


def _device_of(net) -> torch.device:
    first = next(iter(net.parameters()), None)
    return first.device if first is not None else torch.device("cpu")
