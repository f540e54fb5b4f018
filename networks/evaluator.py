"""A network as the engine's leaf evaluator (engine.types.Evaluator).

Every call is one batched forward pass of all the requested states under
``torch.inference_mode()`` in eval mode (batch norm uses its running statistics, so row i's
output never depends on row j).
"""

from __future__ import annotations

import collections
import contextlib
import hashlib

import numpy as np
import torch
from torch import nn

# Defaults: channels-last for conv nets, and bf16 for conv nets from BF16_MIN_BATCH rows up;
# autocast re-casts the weights on every call, so it loses at batch 1 and on small linear
# layers. torch.compile recompiles per batch size and autocast state, so it stays opt-in.
# The measurements behind each choice: docs/benchmarks.md#network-inference (bench/inference.py).

BF16_MIN_BATCH = 16
"""Smallest batch that ``autocast_bf16="auto"`` runs in bf16 (see ``NetworkEvaluator``)."""


def cpu_has_fast_bf16() -> bool:
    """Whether oneDNN has native bf16 kernels here (AVX-512 bf16 / AMX); elsewhere bf16 is emulated
    and slow."""
    try:
        return bool(torch.backends.mkldnn.is_available()
                    and torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):
        return False


def checked_observations(observations, shape: tuple[int, ...]) -> np.ndarray:
    """``observations`` as a C-contiguous float32 [K, *shape] array; a ValueError naming both
    shapes otherwise."""
    obs = np.ascontiguousarray(observations, dtype=np.float32)
    if obs.ndim != len(shape) + 1 or obs.shape[1:] != shape:
        raise ValueError(f"expected observations of shape [K, *{list(shape)}], got "
                         f"{list(obs.shape)}")
    return obs


class Precision:
    """The inference precision policy shared by ``NetworkEvaluator`` and ``LearnedModel``:
    channels-last conv weights and bf16 autocast by batch size (the defaults above).

    Args:
        conv: whether the net's inputs are planes (conv nets); MLPs stay fp32 and row-major.
        device: where the forward passes run.
        autocast_bf16: True, False, or ``"auto"``: bf16 for conv nets on a CPU with native bf16
            from ``BF16_MIN_BATCH`` rows; fp32 otherwise (measured on CPU only).
        channels_last: store conv weights and inputs channels-last (conv nets only).
    """

    def __init__(self, conv: bool, device: torch.device, autocast_bf16: bool | str = "auto",
                 channels_last: bool = True):
        if autocast_bf16 not in (True, False, "auto"):
            raise ValueError(f"autocast_bf16 must be True, False or 'auto', got {autocast_bf16!r}")
        self.device = device
        if autocast_bf16 == "auto":
            self.bf16_min_batch = (BF16_MIN_BATCH if conv and device.type == "cpu"
                                   and cpu_has_fast_bf16() else None)
        else:
            self.bf16_min_batch = 1 if autocast_bf16 else None
        self.channels_last = bool(channels_last and conv)

    def prepare(self, net: nn.Module) -> nn.Module:
        """The net in the memory format this policy runs (in place, as ``nn.Module.to``)."""
        return net.to(memory_format=torch.channels_last) if self.channels_last else net

    def autocast(self, batch: int):
        """The autocast context for a forward pass of ``batch`` rows."""
        if self.bf16_min_batch is None or batch < self.bf16_min_batch:
            return contextlib.nullcontext()
        return torch.autocast(self.device.type, dtype=torch.bfloat16)


class ObservationEvaluator:
    """What evaluators that compute from observations share: ``evaluate`` is ``predict`` of the
    pool's observations. Subclasses set ``num_actions`` and implement ``predict``."""

    num_actions: int

    def evaluate(self, pool, slots: np.ndarray, rng: np.random.Generator
                 ) -> tuple[np.ndarray, np.ndarray]:
        """``(prior_logits [K, A] float32, value [K] float64)`` for ``pool``'s ``slots``, each
        from the point of view of its player to move. ``rng`` is unused (the net is
        deterministic)."""
        if len(slots) == 0:
            return self._empty()
        return self.predict(pool.observations(slots))

    def predict(self, observations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    def _empty(self) -> tuple[np.ndarray, np.ndarray]:
        return np.zeros((0, self.num_actions), np.float32), np.zeros(0, np.float64)


class NetworkEvaluator(ObservationEvaluator):
    """Priors and values from a network ``obs [B, *shape] -> (logits [B, A], value [B])``.

    Implements ``engine.types.Evaluator``. The net needs ``num_actions`` and
    ``observation_shape`` attributes (``AlphaZeroNet`` has them). It is moved to ``device``,
    and to channels-last when asked, in place (as ``nn.Module.to`` does); a net left in
    training mode by a learner is put in eval mode for each call and back afterwards. Thread
    counts are the caller's business (one intra-op thread per actor process:
    ``torch.set_num_threads(1)``).

    Args:
        net: the network.
        device: where the forward pass runs.
        autocast_bf16: run under ``torch.autocast(device.type, dtype=torch.bfloat16)``: True,
            False, or ``"auto"``: for board (conv) nets on a CPU with native bf16, batches of
            ``BF16_MIN_BATCH`` or more; fp32 otherwise (docs/benchmarks.md#network-inference).
        channels_last: store conv weights and inputs channels-last (board nets only).
        compile: wrap the net in ``torch.compile`` (the first calls per batch size and autocast
            state compile, for tens of seconds).
    """

    def __init__(self, net: nn.Module, *, device: str | torch.device = "cpu",
                 autocast_bf16: bool | str = "auto", channels_last: bool = True,
                 compile: bool = False):
        self.device = torch.device(device)
        self.net = net.to(self.device)
        self.num_actions = int(net.num_actions)
        self.observation_shape = tuple(int(d) for d in net.observation_shape)
        self.autocast_bf16 = autocast_bf16
        self.precision = Precision(len(self.observation_shape) == 3, self.device, autocast_bf16,
                                   channels_last)
        self.channels_last = self.precision.channels_last
        self.precision.prepare(self.net)
        self._forward = torch.compile(self.net) if compile else self.net

    def predict(self, observations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """observations [K, *observation_shape] -> (logits [K, A] float32, value [K] float64)."""
        obs = checked_observations(observations, self.observation_shape)
        if len(obs) == 0:
            return self._empty()
        if not obs.flags.writeable:
            obs = obs.copy()  # torch.from_numpy wants an owned, writable buffer
        x = torch.from_numpy(obs).to(self.device)
        if self.channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        was_training = self.net.training
        if was_training:
            self.net.eval()
        try:
            with torch.inference_mode(), self.precision.autocast(len(obs)):
                logits, value = self._forward(x)
        finally:
            if was_training:
                self.net.train()
        return (logits.to(torch.float32).cpu().numpy(),
                value.to(torch.float64).cpu().numpy())


def weights_version(net: nn.Module) -> tuple[int, ...]:
    """Torch's in-place version counters of every parameter and buffer, with their storage: a
    ``load_state_dict``, an optimiser step or a new tensor moves it, so comparing two of these
    says whether the weights may have changed (without reading them)."""
    return tuple(x for t in (*net.parameters(), *net.buffers())
                 for x in (t.data_ptr(), t._version))


class CachedEvaluator(ObservationEvaluator):
    """An evaluator with ``predict(obs)`` (``NetworkEvaluator``, ``OpenVINOEvaluator``) behind an
    LRU cache of its results, keyed by the observation.

    The key is a 128-bit BLAKE2b digest of the observation's float32 bytes. A network's output
    is a function of its input alone, so a hit returns what the net would compute for that
    position (the observation is from the mover's point of view, as the value is); a collision
    would take about 2^64 distinct positions. The cache is shared by every game the evaluator
    serves (an actor's B games: transpositions within a tree, and the openings games share) and
    is emptied when the net's weights change (``weights_version``), so a new weight version is
    never answered from the old one.

    Results equal the inner evaluator's for each row; whether a row's float output depends on
    the batch it was computed in is the inner evaluator's property (bf16 autocast is decided by
    batch size, and oneDNN may pick other kernels by batch size).

    Args:
        inner: the evaluator; needs ``predict``, ``num_actions`` and ``net``.
        entries: the most positions kept (least recently used go first).

    Attributes:
        hits, misses: lookups since the start (``hit_rate`` is their ratio).
        last_hits: [K] bool, which rows of the last call were hits.
    """

    def __init__(self, inner, entries: int = 1 << 16):
        if isinstance(entries, bool) or not isinstance(entries, int) or entries < 1:
            raise ValueError(f"entries must be a positive int, got {entries!r}")
        self.inner = inner
        self.net = inner.net
        self.num_actions = int(inner.num_actions)
        self.entries = entries
        self._logits = np.zeros((entries, self.num_actions), np.float32)
        self._values = np.zeros(entries, np.float64)
        self._slots: collections.OrderedDict[bytes, int] = collections.OrderedDict()
        self._version = weights_version(self.net)
        self.hits = 0
        self.misses = 0
        self.last_hits = np.zeros(0, bool)

    @property
    def hit_rate(self) -> float:
        lookups = self.hits + self.misses
        return self.hits / lookups if lookups else 0.0

    def predict(self, observations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        obs = np.ascontiguousarray(observations, dtype=np.float32)
        version = weights_version(self.net)
        if version != self._version:
            self.clear()
            self._version = version
        k = len(obs)
        logits = np.empty((k, self.num_actions), np.float32)
        values = np.empty(k, np.float64)
        keys = [hashlib.blake2b(row.tobytes(), digest_size=16).digest() for row in obs]
        hit = np.zeros(k, bool)
        for i, key in enumerate(keys):
            slot = self._slots.get(key)
            if slot is not None:
                self._slots.move_to_end(key)
                logits[i], values[i] = self._logits[slot], self._values[slot]
                hit[i] = True
        misses = np.flatnonzero(~hit)
        if len(misses):
            first: dict[bytes, int] = {}  # a position twice in one call is computed once
            rows: list[int] = []
            for i in misses:
                if keys[i] not in first:
                    first[keys[i]] = len(rows)
                    rows.append(int(i))
            unique = list(first)
            new_logits, new_values = self.inner.predict(obs[rows])
            for i in misses:
                j = first[keys[i]]
                logits[i], values[i] = new_logits[j], new_values[j]
            for j, key in enumerate(unique):
                slot = self._store(key)
                self._logits[slot], self._values[slot] = new_logits[j], new_values[j]
        self.hits += k - len(misses)
        self.misses += len(misses)
        self.last_hits = hit
        return logits, values

    def clear(self) -> None:
        self._slots.clear()

    def _store(self, key: bytes) -> int:
        if len(self._slots) < self.entries:
            slot = len(self._slots)
        else:
            _, slot = self._slots.popitem(last=False)  # the least recently used
        self._slots[key] = slot
        return slot
