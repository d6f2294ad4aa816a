"""Dropout masks of the FCNN trainers: a counter-based hash of (step key, unit), nothing stored.

Model m's dropout seed S gives step s (0-based, counted over all epochs) the 64-bit key
K_s = splitmix64 output number s + 1 of the stream seeded with S. Within a step, unit
u = (layer * width + f) * batch_size + row (`batch_size` is the configured batch, also for a last,
partial batch) is kept when

    bits(K_s, u) = mix32(mix32(u ^ lo32(K_s)) ^ hi32(K_s)) >= round(p * 2^32)

with `mix32` the 32-bit finalizer (xorshift-multiply, constants 0x7feb352d and 0x846ca68b). A kept
unit is multiplied by 1 / (1 - p). The single-model trainer evaluates this here with numpy; the
batched trainer's native kernels (kernels/fcnn_blocks.c) evaluate the same function inside the
forward pass (through the function the library exports as `fcnn_dropout_bits`), so its masks never
touch memory. Both give the same bits (tests/training/test_dropout.py) and the same models
(tests/training/test_batched.py).
"""

from __future__ import annotations

import numpy as np
import torch

GOLDEN64 = np.uint64(0x9E3779B97F4A7C15)
_MASK32 = np.uint64(0xFFFFFFFF)


def step_keys(seeds: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """uint64 keys of step `steps[i]` of the model with dropout seed `seeds[i]` (splitmix64)."""
    state = np.asarray(seeds, dtype=np.uint64) + (np.asarray(steps, dtype=np.uint64) + np.uint64(1)) * GOLDEN64
    z = (state ^ (state >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return np.asarray(z ^ (z >> np.uint64(31)), dtype=np.uint64)


def _mix32(x: np.ndarray) -> np.ndarray:
    x = x ^ (x >> np.uint32(16))
    x = x * np.uint32(0x7FEB352D)
    x = x ^ (x >> np.uint32(15))
    x = x * np.uint32(0x846CA68B)
    return x ^ (x >> np.uint32(16))


def unit_bits(key: int | np.uint64, units: np.ndarray) -> np.ndarray:
    """The uint32 hash of each unit index of a step with `key`."""
    key = np.uint64(key)
    lo, hi = np.uint32(key & _MASK32), np.uint32(key >> np.uint64(32))
    return _mix32(_mix32(np.asarray(units, dtype=np.uint32) ^ lo) ^ hi)


def keep_threshold(p: float) -> int:
    """A unit is kept when its bits are >= this (the drop rate is p to within 2^-32)."""
    return int(min(round(p * 2.0 ** 32), 2 ** 32 - 1))


def keep_scale(p: float) -> float:
    """The inverted-dropout multiplier of a kept unit (1.25 is exact for p = 0.2)."""
    return 1.0 / (1.0 - p) if p < 1 else 0.0


def keep_mask(key: int | np.uint64, n_layers: int, width: int, batch_size: int, threshold: int) -> np.ndarray:
    """Keep-mask (bool) [layer, width, batch_size] of one step, in unit order."""
    units = np.arange(n_layers * width * batch_size, dtype=np.uint32)
    return (unit_bits(key, units) >= np.uint32(threshold)).reshape(n_layers, width, batch_size)


def multipliers(keys: np.ndarray, n_layers: int, width: int, batch_size: int, p: float,
                dtype: torch.dtype) -> torch.Tensor:
    """Inverted-dropout multipliers [step, layer, width, batch_size] (0, or `keep_scale(p)` where kept) of
    the steps with `keys`, in unit order."""
    threshold = keep_threshold(p)
    keep = np.stack([keep_mask(key, n_layers, width, batch_size, threshold) for key in np.atleast_1d(keys)])
    return torch.from_numpy(keep.view(np.uint8)).to(dtype).mul_(keep_scale(p))
