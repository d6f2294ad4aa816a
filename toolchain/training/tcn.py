"""A causal temporal convolutional network (TCN) over the last W samples of the 14 inputs.

In: windows [N, W, 14] of standardized inputs, the last row the current sample. Out: the hip moment at
that sample [N]. The layers are dilated causal 1-D convolutions with ReLU (no BatchNorm, so nothing to
fold), then a linear head on the last time step. A window is exactly the receptive field,
W = 1 + (kernel - 1) * sum(dilations), so each layer's "valid" convolution shortens the sequence and the
last layer leaves one position: the output at t depends on the samples t - W + 1 .. t only. With
dilations 1, k, k^2, ... the layers form a tree and run as stride-k convolutions (`causal_conv`).

`history_index` gives every sample of a table its window as row indices of the same table: the rows of
the same subject, trial and side, in time order, W - 1 back; a sample closer than that to its trial's
start repeats the trial's first row, as the firmware's ring buffer would be filled at start-up.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import numpy as np
import pandas as pd
import torch
import torch.nn.functional as F
from torch import nn

from toolchain.errors import ToolchainError
from toolchain.interface import N_INPUTS

TRIAL_KEYS = ("subject", "trial", "side")


@dataclass
class TCNConfig:
    """Shape of the TCN: `channels` per layer, one causal convolution of `kernel` taps per dilation."""

    channels: int = 16
    kernel: int = 2
    dilations: tuple[int, ...] = (1, 2, 4, 8, 16, 32)

    def __post_init__(self) -> None:
        self.dilations = tuple(int(d) for d in self.dilations)
        if int(self.channels) < 1 or int(self.kernel) < 2:
            raise ToolchainError(f"tcn config: channels must be >= 1 and kernel >= 2, got {self.channels} and "
                                 f"{self.kernel}")
        if not self.dilations or min(self.dilations) < 1:
            raise ToolchainError(f"tcn config: dilations must be one or more integers >= 1, got {list(self.dilations)}")

    @property
    def window(self) -> int:
        """Samples each output sees (the receptive field): 1 + (kernel - 1) * sum(dilations)."""
        return 1 + (self.kernel - 1) * sum(self.dilations)

    @property
    def is_tree(self) -> bool:
        """Dilations 1, k, k^2, ... (kernel k): the output at t needs every k-th position of each layer only,
        so a convolution with stride k (no dilation) computes exactly those (W - 1 positions in all,
        where the dilated form computes about L * W)."""
        return self.dilations == tuple(self.kernel ** i for i in range(len(self.dilations)))

    def layer_shapes(self) -> list[tuple[int, int]]:
        """(in channels, out channels) of each convolution."""
        ins = [N_INPUTS] + [self.channels] * (len(self.dilations) - 1)
        return [(c, self.channels) for c in ins]


class TCN(nn.Module):
    """One TCN. `convs[i]` is a Conv1d with dilation `config.dilations[i]` and no padding."""

    def __init__(self, config: TCNConfig | None = None) -> None:
        super().__init__()
        self.config = config or TCNConfig()
        self.convs = nn.ModuleList(nn.Conv1d(c_in, c_out, self.config.kernel, dilation=d)
                                   for (c_in, c_out), d in zip(self.config.layer_shapes(), self.config.dilations))
        self.head = nn.Linear(self.config.channels, 1)

    def forward(self, windows: torch.Tensor) -> torch.Tensor:
        """[N, W, 14] -> [N, 1]."""
        if windows.shape[1] != self.config.window:
            raise ToolchainError(f"TCN: windows of {windows.shape[1]} samples, the receptive field is "
                                 f"{self.config.window}")
        h = windows.transpose(1, 2)
        for conv, dilation in zip(self.conv_layers(), self.config.dilations):
            h = F.relu(causal_conv(h, conv.weight, conv.bias, self.config, dilation))
        return cast(torch.Tensor, self.head(h[:, :, -1]))

    def conv_layers(self) -> list[nn.Conv1d]:
        return [cast(nn.Conv1d, conv) for conv in self.convs]


def causal_conv(h: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None, config: TCNConfig, dilation: int,
                groups: int = 1) -> torch.Tensor:
    """One layer on [batch, channels, time]: the dilated valid convolution, or for a tree-shaped TCN the
    stride-k one, which computes the positions the last output needs and no others."""
    if config.is_tree:
        return F.conv1d(h, weight, bias, stride=config.kernel, groups=groups)
    return F.conv1d(h, weight, bias, dilation=dilation, groups=groups)


def history_index(table: pd.DataFrame, window: int) -> np.ndarray:
    """[len(table), window] row positions of each row's window in `table` (oldest first, the row itself
    last), within its subject, trial and side; rows near a trial's start repeat its first row."""
    missing = [c for c in (*TRIAL_KEYS, "time") if c not in table.columns]
    if missing:
        raise ToolchainError(f"TCN windows need the columns {', '.join(missing)} of the samples table")
    if window < 1:
        raise ToolchainError(f"TCN window must be >= 1, got {window}")
    keys = [table[k].astype(str).to_numpy() for k in TRIAL_KEYS]
    time = table["time"].to_numpy(np.float64)
    order = np.lexsort((time, *reversed(keys)))  # by subject, trial, side, then time
    sorted_keys = [k[order] for k in keys]
    new_trial = np.ones(len(order), dtype=bool)
    new_trial[1:] = np.logical_or.reduce([k[1:] != k[:-1] for k in sorted_keys]) if len(order) else []
    trial_start = np.maximum.accumulate(np.where(new_trial, np.arange(len(order)), 0))
    back = np.arange(window - 1, -1, -1)
    at = np.maximum(np.arange(len(order))[:, None] - back[None, :], trial_start[:, None])
    out = np.empty((len(order), window), dtype=np.int64)
    out[order] = order[at]
    return out
