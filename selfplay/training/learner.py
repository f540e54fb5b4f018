"""The learner: one optimiser step at a time on the algorithm's loss (selfplay.algorithms), with
the learning-rate schedule, bf16 autocast where it pays, and versioned weights for the actors
(the net's own, or their moving average under learner.ema_decay).

The loss itself belongs to the algorithm (AlphaZero's policy + value, MuZero's unrolled
policy + value + reward); the learner owns everything around it."""

from __future__ import annotations

import contextlib
import copy
import math
import time

import numpy as np
import torch

from networks.evaluator import cpu_has_fast_bf16


def learning_rate(config, step: int, budget_spent: float | None = None) -> float:
    """The schedule's learning rate at training step ``step``; ``budget_spent`` is the share of
    the run's budget gone (0 to 1, None when it has none), which "cosine_budget" follows."""
    if config.lr_schedule in ("cosine", "cosine_budget"):
        if config.lr_schedule == "cosine_budget" and budget_spent is not None:
            progress = min(max(budget_spent, 0.0), 1.0)
        else:
            progress = min(step / config.lr_decay_steps, 1.0)
        final = config.lr * config.lr_final_factor
        return final + (config.lr - final) * 0.5 * (1.0 + math.cos(math.pi * progress))
    if config.lr_schedule == "step":
        return config.lr * config.lr_decay_factor ** (step // config.lr_decay_steps)
    return config.lr


class Learner:
    """Trains ``net`` in place on ``algorithm``'s loss (a ``selfplay.algorithms`` module,
    AlphaZero by default). ``version`` counts published weight updates."""

    def __init__(self, net: torch.nn.Module, config, *, rng: np.random.Generator, algorithm=None,
                 algorithm_config=None):
        if algorithm is None:
            from selfplay.algorithms import alphazero as algorithm
        self.algorithm = algorithm
        self.algorithm_config = algorithm_config  # the algorithm's own section (MuZeroConfig)
        self.net = net
        self.config = config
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
        # What makes bf16 convolutions fast on CPU; in fp32 too it pays (1.13x on an AVX2-only
        # core, bench/learner.py), so "auto" takes it for conv nets either way.
        self.channels_last = conv and (self.bf16 or mode == "auto")
        if self.channels_last:
            net.to(memory_format=torch.channels_last)
        # The averaged weights, which play; None when learner.ema_decay is 0 (the net plays).
        self.average = (self._copy_state() if getattr(config, "ema_decay", 0.0) > 0 else None)
        # target_net's frozen copy and the step it was taken at (None until first asked for)
        self._target: torch.nn.Module | None = None
        self._target_step = 0
        self.step = 0
        self.version = 0
        self.samples_seen = 0
        self.train_seconds = 0.0

    def train_step(self, batch, budget_spent: float | None = None) -> dict:
        """One optimiser step on ``batch`` (the algorithm's batch type, built by its
        ``make_batch``); returns the loss, its parts and diagnostics as floats.
        ``budget_spent``: the share of the run's budget gone, for the "cosine_budget" schedule."""
        start = time.perf_counter()
        for group in self.optimizer.param_groups:
            group["lr"] = learning_rate(self.config, self.step, budget_spent)
        self.net.train()
        loss, metrics, value_errors = self.algorithm.loss(self.net, batch, self)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if self.config.max_grad_norm is not None:
            torch.nn.utils.clip_grad_norm_(self.net.parameters(), self.config.max_grad_norm)
        self.optimizer.step()
        if self.average is not None:
            self._update_average()
        self.step += 1
        self.version += 1
        self.samples_seen += len(value_errors)
        # |v - z| per sample: the new priorities under prioritised replay (MuZero)
        self.last_value_errors = value_errors
        self.train_seconds += time.perf_counter() - start
        return {"loss": float(loss.detach()), **metrics, "lr": self.optimizer.param_groups[0]["lr"]}

    @property
    def device(self) -> torch.device:
        """Where the network's weights, and so the training batches, live."""
        first = next(iter(self.net.parameters()), None)
        return first.device if first is not None else torch.device("cpu")

    def tensor(self, array: np.ndarray, dtype=None) -> torch.Tensor:
        """A batch array as a tensor on the learner's device (no copy on the CPU)."""
        return torch.from_numpy(np.ascontiguousarray(array, dtype)).to(self.device)

    def prepare_input(self, observations: torch.Tensor) -> torch.Tensor:
        """Observations in the memory format the training step runs in."""
        if self.channels_last and observations.dim() == 4:
            return observations.contiguous(memory_format=torch.channels_last)
        return observations

    def autocast(self):
        """The autocast context of the forward pass (bf16 where it pays, else nothing)."""
        if not self.bf16:
            return contextlib.nullcontext()
        return torch.autocast(self.device.type, dtype=torch.bfloat16)

    @property
    def samples_per_second(self) -> float:
        return self.samples_seen / self.train_seconds if self.train_seconds else 0.0

    def play_state(self) -> dict:
        """The weights that play, as a state_dict: the moving average where learner.ema_decay is
        on (not a copy: it changes with every step), else the net's own."""
        return self.average if self.average is not None else self.net.state_dict()

    def load_average(self, state: dict | None) -> None:
        """Restores the average from ``state`` (a checkpoint's weights that play); None starts it
        again from the net's weights. Nothing where the average is off."""
        if self.average is None:
            return
        source = self.net.state_dict() if state is None else state
        with torch.no_grad():  # in place: the average keeps its device and memory format
            for name, kept in self.average.items():
                kept.copy_(source[name])

    def _copy_state(self) -> dict:
        return {k: v.detach().clone() for k, v in self.net.state_dict().items()}

    def _update_average(self) -> None:
        """average <- d average + (1 - d) weights, with d = min(ema_decay, (1 + t) / (10 + t)):
        the warm-up keeps the first averages from clinging to the random initial weights.
        Batch-norm statistics are averaged too; integer buffers (batch counts) are copied."""
        t = self.step
        decay = min(self.config.ema_decay, (1.0 + t) / (10.0 + t))
        with torch.no_grad():
            for name, value in self.net.state_dict().items():
                kept = self.average[name]
                if kept.is_floating_point():
                    kept.lerp_(value, 1.0 - decay)
                else:
                    kept.copy_(value)

    def target_net(self, every: int) -> torch.nn.Module:
        """A target network: a frozen copy of the net taken at most ``every`` steps ago, taken
        again once it is that old (MuZero Reanalyze's value targets come from one); ``every`` 0
        is the net itself. Not checkpointed: a resumed run takes its first copy at once."""
        if every == 0:
            return self.net
        kept = self._target
        if kept is None or self.step - self._target_step >= every:
            kept = copy.deepcopy(self.net).eval()
            for parameter in kept.parameters():
                parameter.requires_grad_(False)
            self._target, self._target_step = kept, self.step
        return kept

    def optimizer_state(self) -> dict:
        return self.optimizer.state_dict()

    def trained_state(self) -> dict | None:
        """The net's own weights where they differ from those that play (under ema_decay), for
        a checkpoint to keep beside them; None otherwise."""
        return None if self.average is None else self.net.state_dict()

    def restore(self, checkpoint, trained_state: dict | None, *, seed: int) -> None:
        """Goes on from ``checkpoint`` (a selfplay.checkpoint.Checkpoint) and the net's own
        weights saved beside it (``trained_state``, None when the run had no average)."""
        # Under ema_decay the checkpoint's weights are the average, which plays; the net's own
        # are kept beside them. A run that had no average starts one from its net.
        self.net.load_state_dict(checkpoint.model_state if trained_state is None else trained_state)
        self.load_average(None if trained_state is None else checkpoint.model_state)
        if checkpoint.optimizer_state is not None:
            self.load_optimizer_state(checkpoint.optimizer_state)
        self.step = checkpoint.step
        self.version = checkpoint.network_version
        # A resumed run must not replay the first run's random numbers.
        self.rng = np.random.default_rng([seed, 1, self.step])

    def load_optimizer_state(self, state: dict) -> None:
        self.optimizer.load_state_dict(state)
