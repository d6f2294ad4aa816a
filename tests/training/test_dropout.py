"""The dropout masks: one definition (dropout.py), evaluated bit for bit alike by numpy and the C kernels."""

from __future__ import annotations

import numpy as np

from toolchain.training.dropout import keep_mask, keep_threshold, step_keys, unit_bits
from toolchain.training.native import load


def test_c_kernels_hash_the_same_bits_as_numpy() -> None:
    kernels = load().kernels
    assert kernels is not None, load().reason
    keys = step_keys(np.array([0, 1, 2 ** 63 + 5], dtype=np.uint64), np.array([0, 7, 10 ** 7]))
    units = np.array([0, 1, 2, 9599, 2 ** 20 + 3, 2 ** 32 - 1], dtype=np.uint32)
    for key in keys:
        np.testing.assert_array_equal(unit_bits(key, units), [kernels.dropout_bits(int(key), int(u)) for u in units])


def test_masks_drop_at_rate_p_and_differ_by_step_and_seed() -> None:
    keys = step_keys(np.full(20, 11, dtype=np.uint64), np.arange(20))
    masks = np.stack([keep_mask(k, 3, 50, 64, keep_threshold(0.2)) for k in keys])
    assert masks.shape == (20, 3, 50, 64) and masks.dtype == bool
    assert abs(1 - masks.mean() - 0.2) < 0.005  # 192,000 units: sd of the rate ~0.0009
    assert len({m.tobytes() for m in masks}) == 20  # every step its own mask
    other = keep_mask(step_keys(np.array([12], dtype=np.uint64), np.array([0]))[0], 3, 50, 64, keep_threshold(0.2))
    assert not np.array_equal(masks[0], other)
    # no unit is tied to its neighbours: the rate of "kept after kept" is the rate of "kept"
    flat = masks.reshape(-1)
    assert abs(flat[1:][flat[:-1]].mean() - flat.mean()) < 0.01
    assert len(np.unique(step_keys(np.zeros(10_000, dtype=np.uint64), np.arange(10_000)))) == 10_000
