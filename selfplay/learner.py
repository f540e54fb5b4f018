"""The learner: policy cross-entropy + value loss (+ L2 through the optimiser) on replay samples,
with versioned weights for the actors."""

from __future__ import annotations

import contextlib
import math
import time
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from engine import ILLEGAL_LOGIT
from networks.evaluator import cpu_has_fast_bf16


@dataclass(frozen=True)
class TrainingBatch:
    """Samples for one step (after augmentation)."""

    observations: np.ndarray  # [N, *observation_shape] float32
    legal_masks: np.ndarray  # [N, A] bool
    policies: np.ndarray  # [N, A] float32, search policy targets
    values: np.ndarray  # [N] float32, outcome z for the player to move
    weights: np.ndarray | None = None  # [N] float32 importance weights (prioritised replay)


def augment(batch: TrainingBatch, symmetries, rng: np.random.Generator) -> TrainingBatch:
    """Each sample through a random element of the game's symmetry group (identity included)."""
    if not symmetries:
        return batch
    choice = rng.integers(len(symmetries) + 1, size=len(batch.values))
    obs, legal, policy = (batch.observations.copy(), batch.legal_masks.copy(),
                          batch.policies.copy())
    for k, symmetry in enumerate(symmetries, start=1):
        idx = np.flatnonzero(choice == k)
        if len(idx):
            obs[idx] = symmetry.transform_observation(batch.observations[idx])
            legal[idx] = symmetry.transform_policy(batch.legal_masks[idx])
            policy[idx] = symmetry.transform_policy(batch.policies[idx])
    return TrainingBatch(obs, legal, policy, batch.values, batch.weights)


def learning_rate(config, step: int) -> float:
    """The schedule's learning rate at training step ``step``."""
    if config.lr_schedule == "cosine":
        progress = min(step / config.lr_decay_steps, 1.0)
        return config.lr * 0.5 * (1.0 + math.cos(math.pi * progress))
    if config.lr_schedule == "step":
        return config.lr * config.lr_decay_factor ** (step // config.lr_decay_steps)
    return config.lr


class Learner:
    """Trains ``net`` in place. ``version`` counts published weight updates."""

    def __init__(self, net: torch.nn.Module, config, *, symmetries=(), rng: np.random.Generator):
        self.net = net
        self.config = config
        self.symmetries = tuple(symmetries)
        self.rng = rng
        if config.optimizer == "sgd":
            self.optimizer = torch.optim.SGD(net.parameters(), lr=config.lr,
                                             momentum=config.momentum,
                                             weight_decay=config.weight_decay)
        else:
            self.optimizer = torch.optim.Adam(net.parameters(), lr=config.lr,
                                              weight_decay=config.weight_decay)
        conv = len(getattr(net, "observation_shape", ())) == 3
        mode = getattr(config, "mixed_precision", "off")
        self.bf16 = mode == "bf16" or (mode == "auto" and conv and cpu_has_fast_bf16())
        self.channels_last = self.bf16 and conv  # what makes bf16 convolutions fast on CPU
        if self.channels_last:
            net.to(memory_format=torch.channels_last)
        self.step = 0
        self.version = 0
        self.samples_seen = 0
        self.train_seconds = 0.0

    def train_step(self, batch: TrainingBatch, augment_symmetries: bool = True) -> dict:
        """One optimiser step; returns the losses and diagnostics as floats."""
        start = time.perf_counter()
        if augment_symmetries:
            batch = augment(batch, self.symmetries, self.rng)
        for group in self.optimizer.param_groups:
            group["lr"] = learning_rate(self.config, self.step)
        self.net.train()
        obs = torch.from_numpy(np.ascontiguousarray(batch.observations, np.float32))
        if self.channels_last:
            obs = obs.contiguous(memory_format=torch.channels_last)
        legal = torch.from_numpy(np.ascontiguousarray(batch.legal_masks, bool))
        target_policy = torch.from_numpy(np.ascontiguousarray(batch.policies, np.float32))
        target_value = torch.from_numpy(np.ascontiguousarray(batch.values, np.float32))
        with self._autocast():
            logits, value = self.net(obs)
        logits, value = logits.float(), value.float()
        log_policy = F.log_softmax(logits.masked_fill(~legal, ILLEGAL_LOGIT), dim=-1)
        weights = (torch.ones_like(target_value) if batch.weights is None
                   else torch.from_numpy(np.asarray(batch.weights, np.float32)))
        policy_loss = (-(target_policy * log_policy).sum(-1) * weights).mean()
        value_loss = ((value - target_value) ** 2 * weights).mean()
        loss = policy_loss + value_loss
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        self.step += 1
        self.version += 1
        self.samples_seen += len(target_value)
        with torch.no_grad():
            probs = log_policy.exp()
            entropy = -(probs * log_policy.clamp_min(-30)).sum(-1).mean()
            target_entropy = -(target_policy * torch.log(target_policy.clamp_min(1e-12))).sum(-1).mean()
        # |v - z| per sample: the new priorities under prioritised replay (MuZero)
        self.last_value_errors = (value.detach() - target_value).abs().numpy()
        self.train_seconds += time.perf_counter() - start
        return {
            "loss": float(loss.detach()),
            "policy_loss": float(policy_loss.detach()),
            "value_loss": float(value_loss.detach()),
            "policy_entropy": float(entropy),
            "policy_kl": float(policy_loss.detach() - target_entropy),
            "value_error": float((value.detach() - target_value).abs().mean()),
            "lr": self.optimizer.param_groups[0]["lr"],
        }

    def _autocast(self):
        if not self.bf16:
            return contextlib.nullcontext()
        return torch.autocast("cpu", dtype=torch.bfloat16)

    @property
    def samples_per_second(self) -> float:
        return self.samples_seen / self.train_seconds if self.train_seconds else 0.0

    def weights(self) -> dict:
        """A copy of the current weights for the actors."""
        return {k: v.detach().clone() for k, v in self.net.state_dict().items()}

    def optimizer_state(self) -> dict:
        return self.optimizer.state_dict()

    def load_optimizer_state(self, state: dict) -> None:
        self.optimizer.load_state_dict(state)
