"""The paper's FCNN: 14 inputs -> [Linear(50), BatchNorm1d, ReLU, Dropout(0.2)] x 3 -> Linear(1).

Inputs are standardized sensor values (see `Standardizer`); the output is the hip flexion moment in
Nm/kg. The standardization is kept beside the network, not inside it, so that training code sees plain
tensors; the deploy stage folds it into the first layer and into the ONNX graph.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import numpy as np
import torch
from torch import nn

from toolchain.interface import N_INPUTS

HIDDEN_WIDTH = 50
N_HIDDEN_LAYERS = 3
DROPOUT = 0.2


class FCNN(nn.Module):
    """Fully connected hip-moment estimator. `blocks[i]` is (Linear, BatchNorm1d, ReLU, Dropout)."""

    def __init__(
        self,
        n_inputs: int = N_INPUTS,
        width: int = HIDDEN_WIDTH,
        n_hidden: int = N_HIDDEN_LAYERS,
        dropout: float = DROPOUT,
    ) -> None:
        super().__init__()
        blocks = []
        fan_in = n_inputs
        for _ in range(n_hidden):
            blocks.append(
                nn.Sequential(nn.Linear(fan_in, width), nn.BatchNorm1d(width), nn.ReLU(), nn.Dropout(dropout))
            )
            fan_in = width
        self.blocks = nn.ModuleList(blocks)
        self.head = nn.Linear(fan_in, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for block in self.blocks:
            x = block(x)
        return cast(torch.Tensor, self.head(x))

    def block_layers(self) -> list[tuple[nn.Linear, nn.BatchNorm1d, nn.ReLU, nn.Dropout]]:
        """The (Linear, BatchNorm1d, ReLU, Dropout) of each hidden block, typed."""
        return [cast(tuple[nn.Linear, nn.BatchNorm1d, nn.ReLU, nn.Dropout], tuple(cast(nn.Sequential, block)))
                for block in self.blocks]


@dataclass
class Standardizer:
    """Per-input z-scoring fitted on a training split: x_std = (x - mean) / std."""

    mean: np.ndarray
    std: np.ndarray

    @classmethod
    def fit(cls, x: np.ndarray, min_std: float = 1e-6) -> Standardizer:
        x = np.asarray(x, dtype=np.float64)
        # x.mean and x.std(axis=0), from one mean and one temporary: the same numbers, 2.5x faster on a
        # pool of millions of rows.
        mean = x.mean(axis=0)
        deviation = x - mean
        deviation *= deviation
        std = np.sqrt(deviation.sum(axis=0) / len(x))
        # A constant input (e.g. a dead sensor axis in a small split) must not blow up to inf.
        return cls(mean=mean, std=np.where(std < min_std, 1.0, std))

    def transform(self, x: np.ndarray, dtype: np.dtype | type = np.float32) -> np.ndarray:
        """Computed in float64, then cast once to `dtype`."""
        return ((np.asarray(x, dtype=np.float64) - self.mean) / self.std).astype(dtype, copy=False)

    def to_dict(self) -> dict[str, list[float]]:
        return {"mean": [float(v) for v in self.mean], "std": [float(v) for v in self.std]}

    @classmethod
    def from_dict(cls, d: dict[str, list[float]]) -> Standardizer:
        return cls(mean=np.asarray(d["mean"], dtype=np.float64), std=np.asarray(d["std"], dtype=np.float64))
