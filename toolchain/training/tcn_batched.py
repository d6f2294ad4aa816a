"""Many TCNs trained together: grouped convolutions, one group per model.

In: the pooled samples (`pool_x` [N, 14] physical units, `pool_y` [N]), every pool row's window
(`tcn.history_index`), the `ModelJob`s and the training config. Out: one `TrainedTCN` per job.

The protocol is the FCNN's (`trainer.py`): a standardizer fitted on each model's training rows, Adam
with the configured rate and betas, MSE, batches of `batch_size` with every training row once per epoch
(`batch_sizes`, the batch order from the model's own seed stream), validation MSE after every epoch,
early stopping with `patience`, the best epoch's weights kept. The TCN has no dropout.

How the models stay independent: the parameters of layer l of all M models are one tensor [M, ...]; a
step runs one Conv1d with groups = M over [batch, M * channels, time], so no model sees another's
numbers. The loss is the sum of the models' own batch means. Adam is written out on the [M, ...]
tensors with each model's own step count, and only models that still have batches left in the epoch
and have not stopped are updated (masked), so a model's trajectory is the one it would have alone.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch
import torch.nn.functional as F

from toolchain.errors import ToolchainError
from toolchain.interface import N_INPUTS
from toolchain.training.batched import ModelJob
from toolchain.training.model import Standardizer
from toolchain.training.tcn import TCN, TCNConfig, causal_conv
from toolchain.training.trainer import TORCH_DTYPES, TrainConfig, batch_sizes, epoch_batches, model_seeds

EVAL_ROWS = 4096  # windows per model per validation or prediction pass


@dataclass
class TrainedTCN:
    """A TCN in eval mode with its standardizer and training record (the fields of `TrainedModel`)."""

    model: TCN
    standardizer: Standardizer
    history: dict[str, list[float]]
    best_epoch: int
    best_val_loss: float
    stopped_early: bool
    seed: int
    config: TrainConfig = field(default_factory=TrainConfig)

    @property
    def window(self) -> int:
        return self.model.config.window

    def predict(self, windows: np.ndarray) -> np.ndarray:
        """Hip moment [Nm/kg] for physical-unit windows [N, W, 14] (the last row the current sample)."""
        windows = np.asarray(windows, dtype=np.float64)
        if windows.ndim != 3 or windows.shape[1:] != (self.window, N_INPUTS):
            raise ToolchainError(f"TCN predict: windows must have shape [N, {self.window}, {N_INPUTS}], got "
                                 f"{list(windows.shape)}")
        dtype = self.model.head.weight.dtype
        out = np.empty(len(windows), dtype=np.float32)
        with torch.no_grad():
            for start in range(0, len(windows), EVAL_ROWS):
                chunk = self.standardizer.transform(windows[start:start + EVAL_ROWS].reshape(-1, N_INPUTS))
                x = torch.from_numpy(chunk.reshape(-1, self.window, N_INPUTS)).to(dtype)
                out[start:start + EVAL_ROWS] = self.model(x)[:, 0].numpy()
        return out


def init_tcn(init_seed: int, config: TCNConfig, dtype: torch.dtype = torch.float32) -> TCN:
    """A freshly initialised TCN whose weights depend only on `init_seed` (global RNG left untouched)."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(int(init_seed))
        return TCN(config).to(dtype)


class _Stacked:
    """The parameters of M TCNs as tensors [M, ...], in `TCN.parameters()` order."""

    def __init__(self, models: list[TCN]) -> None:
        self.config = models[0].config
        self.params = [torch.stack(ps).detach().clone() for ps in zip(*(list(m.parameters()) for m in models))]
        for p in self.params:
            p.requires_grad_(True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x [M, B, W, 14] standardized -> outputs [M, B]."""
        last = self._tree(x) if self.config.is_tree else self._grouped(x)  # [M, B, C]
        head_w, head_b = self.params[-2], self.params[-1]  # [M, 1, C], [M, 1]
        return torch.baddbmm(head_b.unsqueeze(2), head_w, last.transpose(1, 2))[:, 0, :]

    def _tree(self, x: torch.Tensor) -> torch.Tensor:
        """A stride-k layer is a matmul per model: each output position takes k consecutive positions,
        [M, B * L / k, k * C_in] x [M, k * C_in, C_out] (the Conv1d weight [C_out, C_in, k] laid out as
        (tap, channel) rows), one torch.bmm per layer instead of a grouped convolution."""
        m, b, length, c = x.shape
        h = x
        for i in range(len(self.config.dilations)):
            weight, bias = self.params[2 * i], self.params[2 * i + 1]
            k = weight.shape[-1]
            length //= k
            w = weight.permute(0, 3, 2, 1).reshape(m, k * c, -1)
            h = torch.baddbmm(bias.unsqueeze(1), h.reshape(m, b * length, k * c), w).relu()
            c = w.shape[-1]
            h = h.reshape(m, b, length, c)
        return h[:, :, -1, :]

    def _grouped(self, x: torch.Tensor) -> torch.Tensor:
        """The dilated convolutions of all models as grouped Conv1d over [B, M * channels, time]."""
        m, b, w, _ = x.shape
        h = x.permute(1, 0, 3, 2).reshape(b, m * N_INPUTS, w)
        cfg = self.config
        for i, d in enumerate(cfg.dilations):
            weight, bias = self.params[2 * i], self.params[2 * i + 1]
            h = F.relu(causal_conv(h, weight.reshape(-1, *weight.shape[2:]), bias.reshape(-1), cfg, d, groups=m))
        return h[:, :, -1].reshape(b, m, cfg.channels).transpose(0, 1)

    def model(self, k: int) -> TCN:
        out = TCN(self.config).to(self.params[0].dtype)
        with torch.no_grad():
            for p, stacked in zip(out.parameters(), self.params):
                p.copy_(stacked[k])
        return out.eval()


class _Adam:
    """Adam (torch.optim.Adam's update, no weight decay) on [M, ...] tensors, models masked per step."""

    def __init__(self, params: list[torch.Tensor], config: TrainConfig) -> None:
        self.params, self.config = params, config
        self.m = [torch.zeros_like(p) for p in params]
        self.v = [torch.zeros_like(p) for p in params]
        self.steps = torch.zeros(params[0].shape[0], dtype=torch.float64)

    def step(self, active: torch.Tensor) -> None:
        b1, b2 = self.config.betas
        self.steps += active.to(torch.float64)
        t = self.steps.clamp(min=1)
        c1, c2 = 1 - b1 ** t, (1 - b2 ** t).sqrt()
        with torch.no_grad():
            for p, m, v in zip(self.params, self.m, self.v):
                shape = (-1,) + (1,) * (p.dim() - 1)
                on = active.reshape(shape)
                g = p.grad if p.grad is not None else torch.zeros_like(p)
                m.copy_(torch.where(on, m * b1 + g * (1 - b1), m))
                v.copy_(torch.where(on, v * b2 + g * g * (1 - b2), v))
                step_size = (self.config.lr / c1).to(p.dtype).reshape(shape)
                denom = v.sqrt() / c2.to(p.dtype).reshape(shape) + self.config.adam_eps
                p.copy_(torch.where(on, p - step_size * m / denom, p))


def train_tcn_models(pool_x: np.ndarray, pool_y: np.ndarray, history: np.ndarray, jobs: list[ModelJob],
                     config: TrainConfig, tcn: TCNConfig,
                     progress: Callable[[str], None] | None = None) -> list[TrainedTCN]:
    """One TCN per job, all trained together; returned in job order (eval mode)."""
    if not jobs:
        raise ToolchainError("TCN training: no models to train")
    if history.shape != (len(pool_x), tcn.window):
        raise ToolchainError(f"TCN training: the window index has shape {list(history.shape)}, expected "
                             f"[{len(pool_x)}, {tcn.window}]")
    dtype = TORCH_DTYPES[config.dtype]
    for i, job in enumerate(jobs):
        if len(job.val_idx) == 0:
            raise ToolchainError(f"TCN training: model {job.name or i} has no validation samples")
        batch_sizes(len(job.train_idx), config.batch_size)
    seeds = [model_seeds(j.seed) for j in jobs]
    standardizers = [Standardizer.fit(pool_x[j.train_idx]) for j in jobs]
    source = _Windows(pool_x, pool_y, history, standardizers, dtype)
    stacked = _Stacked([init_tcn(s[0], tcn, dtype) for s in seeds])
    adam = _Adam(stacked.params, config)
    order_rngs = [np.random.default_rng(s[1]) for s in seeds]
    n = len(jobs)
    alive = np.ones(n, dtype=bool)
    best_val, best_epoch, bad = np.full(n, np.inf), np.zeros(n, dtype=int), np.zeros(n, dtype=int)
    stopped_early = np.zeros(n, dtype=bool)
    best_params = [p.detach().clone() for p in stacked.params]
    histories: list[dict[str, list[float]]] = [{"train_loss": [], "val_loss": []} for _ in jobs]
    for epoch in range(1, config.epochs + 1):
        epochs = [epoch_batches(rng, len(j.train_idx), config.batch_size) for rng, j in zip(order_rngs, jobs)]
        n_steps = np.array([len(sizes) for _, sizes in epochs])
        loss_sums = np.zeros(n)
        for step in range(int(n_steps[alive].max())):
            active_np = alive & (step < n_steps)
            batch = np.empty((n, config.batch_size), dtype=np.int64)
            weights = np.zeros((n, config.batch_size))
            for k, (job, (rows, sizes)) in enumerate(zip(jobs, epochs)):
                batch[k] = job.train_idx[rows[min(step, n_steps[k] - 1)]]  # an idle model repeats a batch
                if active_np[k]:
                    weights[k, : int(sizes[step])] = 1.0 / int(sizes[step])
            rows_t = torch.from_numpy(batch)
            pred = stacked.forward(source.batch(rows_t))
            per_row = (pred - source.y[rows_t]) ** 2 * torch.from_numpy(weights).to(dtype)
            loss = per_row.sum()
            for p in stacked.params:
                p.grad = None
            loss.backward()
            adam.step(torch.from_numpy(active_np))
            loss_sums += per_row.detach().sum(dim=1).numpy()
        val = _validation_mse(stacked, source, jobs, alive)
        for j in map(int, np.flatnonzero(alive)):
            histories[j]["train_loss"].append(float(loss_sums[j] / n_steps[j]))
            histories[j]["val_loss"].append(float(val[j]))
            if val[j] < best_val[j] - config.min_delta:
                best_val[j], best_epoch[j], bad[j] = val[j], epoch, 0
                for b, p in zip(best_params, stacked.params):
                    b[j] = p.detach()[j]
            else:
                bad[j] += 1
                if bad[j] >= config.patience:
                    alive[j], stopped_early[j] = False, epoch < config.epochs
        if progress:
            progress(f"TCN epoch {epoch}: {int(alive.sum())} of {n} models still training")
        if not alive.any():
            break
    with torch.no_grad():
        for p, b in zip(stacked.params, best_params):
            p.copy_(b)
    return [TrainedTCN(model=stacked.model(k), standardizer=standardizers[k], history=histories[k],
                       best_epoch=int(best_epoch[k]), best_val_loss=float(best_val[k]),
                       stopped_early=bool(stopped_early[k]), seed=int(job.seed), config=copy.copy(config))
            for k, job in enumerate(jobs)]


class _Windows:
    """Standardized windows of the pool for each model, gathered per batch (one float64 copy of the pool,
    no per-model copy; standardized in float64 and cast once, as `Standardizer.transform` does)."""

    def __init__(self, pool_x: np.ndarray, pool_y: np.ndarray, history: np.ndarray,
                 standardizers: list[Standardizer], dtype: torch.dtype) -> None:
        self.x = torch.from_numpy(np.require(pool_x, np.float64, ["W"]))  # torch wants a writable array
        self.y = torch.from_numpy(np.require(pool_y, np.float64, ["W"])).to(dtype)
        self.history = torch.from_numpy(history)
        self.mean = torch.from_numpy(np.stack([s.mean for s in standardizers]))  # [M, 14]
        self.std = torch.from_numpy(np.stack([s.std for s in standardizers]))
        self.dtype = dtype

    def windows(self, k: int, rows: torch.Tensor) -> torch.Tensor:
        """[len(rows), W, 14] for model k."""
        return ((self.x[self.history[rows]] - self.mean[k]) / self.std[k]).to(self.dtype)

    def batch(self, rows: torch.Tensor) -> torch.Tensor:
        """[M, B, W, 14] for rows [M, B], model k's rows standardized by model k."""
        scale = (slice(None), None, None, slice(None))
        return ((self.x[self.history[rows]] - self.mean[scale]) / self.std[scale]).to(self.dtype)


def _validation_mse(stacked: _Stacked, source: _Windows, jobs: list[ModelJob], alive: np.ndarray) -> np.ndarray:
    """Each alive model's MSE on its validation rows (the TCN has no dropout or BatchNorm to switch)."""
    out = np.full(len(jobs), np.nan)
    with torch.no_grad():
        for k in np.flatnonzero(alive):
            model = stacked.model(int(k))
            rows = torch.from_numpy(jobs[k].val_idx)
            sq = 0.0
            for start in range(0, len(rows), EVAL_ROWS):
                r = rows[start:start + EVAL_ROWS]
                sq += float(((model(source.windows(int(k), r))[:, 0] - source.y[r]).double() ** 2).sum())
            out[k] = sq / len(rows)
    return out
