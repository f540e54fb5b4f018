"""A small counter-based PRNG for numba kernels (splitmix64), shared by the native games.

Kernels never take a ``numpy.random.Generator``: numba's call overhead with one dwarfs a move's work.
Python draws one seed per call from the caller's Generator (:func:`draw_seed`) and the kernel
runs splitmix64 from it, so the same Generator state gives the same result.

The state is a plain uint64 threaded through calls (``state, x = next_u64(state)``); numba keeps
it in a register.
"""

from __future__ import annotations

import numpy as np
from numba import njit

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)


def draw_seed(rng: np.random.Generator) -> int:
    """One seed in [0, 2**63) for a kernel call, drawn from the caller's Generator.

    ``random_raw`` is several times cheaper than ``rng.integers(2**63)``; the shift keeps the
    seed an int64, so that kernels compile for one seed type.
    """
    return rng.bit_generator.random_raw() >> 1


@njit(cache=True, inline="always")
def next_u64(state):
    """splitmix64: returns (new state, 64 random bits)."""
    state = state + _GOLDEN
    z = state
    z = (z ^ (z >> np.uint64(30))) * _MIX1
    z = (z ^ (z >> np.uint64(27))) * _MIX2
    return state, z ^ (z >> np.uint64(31))


@njit(cache=True, inline="always")
def seed_state(seed, stream):
    """A generator state for ``stream`` (e.g. the row index) of a kernel call seeded ``seed``."""
    _, z = next_u64(np.uint64(seed) ^ (np.uint64(stream) * _MIX2))
    return z


@njit(cache=True, inline="always")
def below(state, n):
    """Returns (new state, an integer uniform in [0, n)), for 0 < n < 2**32.

    Multiply-shift on the high 32 bits; the bias, below n / 2**32, is negligible here.
    """
    state, z = next_u64(state)
    return state, np.int64(((z >> np.uint64(32)) * np.uint64(n)) >> np.uint64(32))
