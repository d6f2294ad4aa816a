"""Many FCNNs trained together as one batched network (`step.train_step`, forward and backward by hand).

In: one pooled sample array (`pool_x` [N, 14] physical units, `pool_y` [N] Nm/kg) and a list of
`ModelJob`s, each with its own training and validation rows of the pool and its own seed.
Out: one `TrainedModel` per job, equal (up to float rounding) to `train_model` on the same rows and seed.

How the models stay independent while sharing every tensor operation:
- parameters of all models live in one flat [models, params] tensor; the step works on [M, ...] views;
- BatchNorm statistics are reduced over each model's own batch; running statistics are per model;
- batch order and dropout masks come from each model's own seed streams (`trainer.model_seeds`,
  `dropout.py`); every training row is in one batch per epoch, a last partial batch padded;
- Adam is torch's fused kernel (the one `train_model` uses) on runs of flat rows, each model with its
  own step count, or its arithmetic inside the fused native step; the Linear biases before BatchNorm
  get their exact gradient, zero;
- models are packed at each epoch start in decreasing order of steps per epoch, so at any step the
  models that still have batches left are a prefix and only that prefix is computed and updated;
- early stopping is decided per model after each epoch; a stopped model leaves the packed set, so its
  parameters, BatchNorm buffers and optimizer state are never touched again, and its best-epoch
  snapshot is what it returns.
The rows are gathered from the one shared pool (no per-model copy), standardized per model as they
are gathered.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from toolchain.errors import ToolchainError
from toolchain.interface import N_INPUTS
from toolchain.training.dropout import step_keys
from toolchain.training.model import FCNN, Standardizer
from toolchain.training.native import load as load_native
from toolchain.training.step import (
    Blocks,
    FusedEpoch,
    NativeBlocks,
    ParamLayout,
    Params,
    StepRows,
    TorchBlocks,
    train_step,
)
from toolchain.training.trainer import (
    TORCH_DTYPES,
    TrainConfig,
    TrainedModel,
    batch_sizes,
    epoch_batches,
    init_fcnn,
    model_seeds,
)

EVAL_ROWS = 1 << 13  # models x rows per validation forward pass: activations stay in cache (3x faster than 2^18)
GATHER_STEPS = 64  # steps whose batches are gathered and standardized at once
INTRA_OP_THREADS = 1  # each op is small (models x 50 x 64): extra threads cost more than they give
DEVICES = ("cpu", "cuda", "mps")
PACKED_WIDTH = 16  # pool row: the 14 inputs, the target, one pad


@dataclass
class ModelJob:
    """One model of a batched run: its training and validation rows of the pool, and its seed."""

    train_idx: np.ndarray
    val_idx: np.ndarray
    seed: int
    name: str = ""


def _eval_forward(layout: ParamLayout, params: Params, x: torch.Tensor, run_mean: torch.Tensor,
                  run_var: torch.Tensor) -> torch.Tensor:
    """Eval-mode outputs [k, N] of k models for standardized inputs x [k, N, 14] (BatchNorm with the
    running statistics, no dropout)."""
    h = x.transpose(1, 2)
    for i in range(layout.n_layers):
        scale = params.gammas[i] / torch.sqrt(run_var[i].unsqueeze(2) + layout.bn_eps)
        shift = params.betas[i] + (params.biases[i] - run_mean[i].unsqueeze(2)) * scale
        h = torch.baddbmm(shift, params.weights[i] * scale, h).relu_()
    return torch.baddbmm(params.head_b, params.head_w, h)[:, 0, :]


class _Adam:
    """torch's fused Adam kernel (the optimizer of `train_model`) over the packed models' flat rows.

    Each model needs its own step count, but the kernel takes one per tensor and costs a few µs per
    tensor, so rows are handed over in runs of models with equal step counts. Alive models have all
    trained the same number of epochs, so models with equal steps per epoch (neighbours in the
    packing order) stay in one run, and a run leaves the active prefix as a whole."""

    def __init__(self, w: torch.Tensor, grad: torch.Tensor, exp_avg: torch.Tensor, exp_avg_sq: torch.Tensor,
                 steps: np.ndarray, steps_per_epoch: np.ndarray, config: TrainConfig) -> None:
        key = np.stack([steps_per_epoch, steps])
        cuts = np.flatnonzero((key[:, 1:] != key[:, :-1]).any(axis=0)) + 1
        self.starts = np.concatenate([[0], cuts]).astype(int)
        bounds = list(zip(self.starts, np.append(cuts, len(steps)).astype(int)))
        self.runs = [[t[a:b] for a, b in bounds] for t in (w, grad, exp_avg, exp_avg_sq)]
        self.run_steps = [torch.tensor(float(steps[a]), dtype=torch.float32, device=w.device) for a, _ in bounds]
        self.sizes = [b - a for a, b in bounds]
        self.config = config

    def step(self, k: int) -> None:
        """Update the first k models (a whole number of runs) with their gradient rows."""
        n = int(np.searchsorted(self.starts, k))
        steps = self.run_steps[:n]
        torch._foreach_add_(steps, 1)
        w, grad, exp_avg, exp_avg_sq = (r[:n] for r in self.runs)
        torch._fused_adam_(w, grad, exp_avg, exp_avg_sq, [], steps, lr=self.config.lr,
                           beta1=self.config.betas[0], beta2=self.config.betas[1], weight_decay=0.0,
                           eps=self.config.adam_eps, amsgrad=False, maximize=False)

    def steps(self) -> np.ndarray:
        """Each packed model's step count."""
        return np.repeat([float(t) for t in self.run_steps], self.sizes)


def train_batched(
    pool_x: np.ndarray,
    pool_y: np.ndarray,
    jobs: list[ModelJob],
    config: TrainConfig | None = None,
    progress: Callable[[str], None] | None = None,
    device: str = "cpu",
) -> list[TrainedModel]:
    """Train one FCNN per job, all in one batched network; returns them in job order (eval mode, on
    the CPU).

    On the CPU it runs with `INTRA_OP_THREADS` torch threads (restored afterwards) and the native
    kernels where they build (`native.py`); on `device` "cuda" or "mps" the same step in torch ops."""
    config = config or TrainConfig()
    dev = training_device(device, config)
    threads = torch.get_num_threads()
    torch.set_num_threads(INTRA_OP_THREADS)
    try:
        with torch.no_grad():
            return _train_batched(pool_x, pool_y, jobs, config, progress, dev)
    finally:
        torch.set_num_threads(threads)


def training_device(name: str, config: TrainConfig) -> torch.device:
    """The torch device `name` names, or a ToolchainError saying why it cannot train there."""
    if name not in DEVICES:
        raise ToolchainError(f"training device must be one of {', '.join(DEVICES)}, got {name!r}")
    seen = {"cpu": True, "cuda": torch.cuda.is_available(), "mps": torch.backends.mps.is_available()}
    if not seen[name]:
        raise ToolchainError(f"training device {name}: torch sees no {name.upper()} device on this machine")
    if name == "mps" and config.dtype == "float64":
        raise ToolchainError("training device mps has no float64; use dtype float32")
    return torch.device(name)


def _sum_dtype(device: torch.device) -> torch.dtype:
    """Loss sums in float64, except on MPS, which has no float64."""
    return torch.float32 if device.type == "mps" else torch.float64


def _step(layout: ParamLayout, config: TrainConfig, dtype: torch.dtype, device: torch.device
          ) -> tuple[Blocks | FusedEpoch, str]:
    """The fused native step where the CPU runs it, else the block kernels or torch ops with matmuls and
    Adam in torch; and what it is, for the progress line."""
    if device.type != "cpu":
        return TorchBlocks(layout), f"torch ops on {device}"
    native = load_native()
    if native.kernels is None:
        return TorchBlocks(layout), f"torch ops on the CPU ({native.reason})"
    if native.kernels.train_epoch:
        return FusedEpoch(native.kernels, layout, dtype, config.batch_size, config.lr, config.betas,
                         config.adam_eps), native.reason
    return NativeBlocks(native.kernels, layout, dtype), native.reason


def _train_batched(pool_x: np.ndarray, pool_y: np.ndarray, jobs: list[ModelJob], config: TrainConfig,
                   progress: Callable[[str], None] | None, device: torch.device) -> list[TrainedModel]:
    if not jobs:
        raise ToolchainError("batched training: no models to train")
    n_models, batch = len(jobs), config.batch_size
    layout = ParamLayout(init_fcnn(0))  # shapes and hyper-parameters only; keeps the caller's global RNG untouched
    L, width = layout.n_layers, layout.width

    n_train = np.array([len(j.train_idx) for j in jobs])
    n_val = np.array([len(j.val_idx) for j in jobs])
    for j, job in enumerate(jobs):
        if n_train[j] < 2 or n_val[j] == 0:
            raise ToolchainError(f"batched training: model {job.name or j} has {n_train[j]} training and "
                                 f"{n_val[j]} validation samples; it needs >= 2 and >= 1")
    n_steps = np.array([len(batch_sizes(int(n), batch)) for n in n_train])

    dtype = TORCH_DTYPES[config.dtype]
    step, step_name = _step(layout, config, dtype, device)
    source = _RowSource(pool_x, pool_y, jobs, dtype, device)
    seeds = [model_seeds(j.seed) for j in jobs]
    order_rngs = [np.random.default_rng(s[1]) for s in seeds]
    dropout_seeds = np.array([s[2] for s in seeds], dtype=np.uint64)
    val_pad = np.zeros((n_models, int(n_val.max())), dtype=np.int64)
    for j in range(n_models):
        val_pad[j, : n_val[j]] = source.val_rows[j]

    # Master state of every model; only the packed (still training) models are copied out per epoch.
    flat = torch.stack([layout.flatten(init_fcnn(s[0], dtype)) for s in seeds]).to(device)
    exp_avg, exp_avg_sq = torch.zeros_like(flat), torch.zeros_like(flat)
    adam_steps = np.zeros(n_models)
    run_mean = torch.zeros(L, n_models, width, dtype=dtype, device=device)  # [layer, model, unit]
    run_var = torch.ones(L, n_models, width, dtype=dtype, device=device)
    n_batches = torch.zeros(n_models, dtype=torch.int64)
    best = {"flat": flat.clone(), "rm": run_mean.clone(), "rv": run_var.clone(), "nb": n_batches.clone()}
    best_val = np.full(n_models, np.inf)
    best_epoch = np.zeros(n_models, dtype=int)
    bad_epochs = np.zeros(n_models, dtype=int)
    alive = np.ones(n_models, dtype=bool)
    stopped_early = np.zeros(n_models, dtype=bool)
    history: list[dict[str, list[float]]] = [{"train_loss": [], "val_loss": []} for _ in jobs]

    if progress is not None:
        progress(f"{n_models} models, {int(n_train.sum()):,} training rows per epoch; step: {step_name}")
    for epoch in range(1, config.epochs + 1):
        if not alive.any():
            break
        t0 = time.perf_counter()
        ids = np.flatnonzero(alive)
        order = ids[np.argsort(-n_steps[ids], kind="stable")]
        steps = n_steps[order]
        k_all = len(order)
        rows = np.zeros((k_all, int(steps[0]), batch), dtype=np.int64)  # pool rows, a partial batch padded
        sizes = np.zeros((k_all, int(steps[0])), dtype=np.int32)
        for j, m in enumerate(order):
            local, sizes[j, : steps[j]] = epoch_batches(order_rngs[m], int(n_train[m]), batch)
            rows[j, : steps[j]] = source.train_rows[m][local]
        active = (steps[None, :] > np.arange(int(steps[0]))[:, None]).sum(axis=1)
        sel = torch.from_numpy(order)
        sel_dev = sel.to(device)

        w = flat[sel_dev]  # working copies of the packed models, updated in place
        grad = torch.zeros_like(w)
        ea, eas = exp_avg[sel_dev], exp_avg_sq[sel_dev]
        rm, rv = run_mean[:, sel_dev], run_var[:, sel_dev]
        step0 = adam_steps[order].astype(np.uint64)  # each model's dropout step counter at this epoch's start
        if isinstance(step, FusedEpoch):
            counted, losses = adam_steps[order], np.zeros(k_all)
            all_steps = step0[None, :] + np.arange(int(steps[0]), dtype=np.uint64)[:, None]
            keys = step_keys(np.broadcast_to(dropout_seeds[order], all_steps.shape), all_steps)
            x_mean, x_std = source.mean[sel].contiguous(), source.std[sel].contiguous()
            step(active.astype(np.int32), w, grad, ea, eas, source.xy, rows, x_mean, x_std,
                 np.ascontiguousarray(sizes.T), keys, rm, rv, counted, losses)
            val = step.validate(w, rm, rv, source.xy, val_pad[order], n_val[order], x_mean, x_std)
        else:
            counted, losses = _torch_epoch(layout, step, config, w, grad, ea, eas, rm, rv, torch.from_numpy(rows),
                                           sizes, active, steps, source, sel, dropout_seeds[order], step0,
                                           adam_steps[order])
            val = _validate(layout, w, rm, rv, source, sel, val_pad[order], n_val[order])
        n_batches[sel] += torch.from_numpy(steps)
        flat[sel_dev], exp_avg[sel_dev], exp_avg_sq[sel_dev], adam_steps[order] = w, ea, eas, counted
        run_mean[:, sel_dev], run_var[:, sel_dev] = rm, rv
        improved = []
        for j, m in enumerate(order):
            history[m]["train_loss"].append(float(losses[j]) / int(steps[j]))
            history[m]["val_loss"].append(float(val[j]))
            if val[j] < best_val[m] - config.min_delta:
                best_val[m], best_epoch[m], bad_epochs[m] = val[j], epoch, 0
                improved.append(m)
            else:
                bad_epochs[m] += 1
                if bad_epochs[m] >= config.patience:
                    alive[m] = False
                    stopped_early[m] = epoch < config.epochs
        if improved:
            imp = torch.tensor(improved)
            imp_dev = imp.to(device)
            best["flat"][imp_dev], best["rm"][:, imp_dev] = flat[imp_dev], run_mean[:, imp_dev]
            best["rv"][:, imp_dev], best["nb"][imp] = run_var[:, imp_dev], n_batches[imp]
        if progress is not None:
            progress(f"epoch {epoch}/{config.epochs}: {k_all}/{n_models} models trained, "
                     f"{int(alive.sum())} still running, median val MSE {float(np.median(val)):.4f}, "
                     f"{time.perf_counter() - t0:.1f} s")

    best = {name: t.cpu() for name, t in best.items()}
    return [_export(layout, best, m, source.standardizers[m], history[m], int(best_epoch[m]), float(best_val[m]),
                    bool(stopped_early[m]), int(jobs[m].seed), config) for m in range(n_models)]


def _torch_epoch(layout: ParamLayout, blocks: Blocks, config: TrainConfig, w: torch.Tensor, grad: torch.Tensor,
                 ea: torch.Tensor, eas: torch.Tensor, rm: torch.Tensor, rv: torch.Tensor, rows: torch.Tensor,
                 sizes: np.ndarray, active: np.ndarray, steps: np.ndarray, source: _RowSource, models: torch.Tensor,
                 dropout_seeds: np.ndarray, step0: np.ndarray, adam_steps: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """One epoch of `train_step` calls with torch matmuls and Adam; returns each packed model's Adam step
    count and its summed batch losses."""
    k_all, batch = len(steps), config.batch_size
    dtype, device = w.dtype, w.device
    adam = _Adam(w, grad, ea, eas, adam_steps, steps, config)
    params, grads = layout.unpack(w), layout.unpack(grad)
    loss_sum = torch.zeros(k_all, dtype=_sum_dtype(device), device=device)
    views: dict[int, tuple[Params, Params, StepRows]] = {}  # per active count: prefix views, full-batch rows
    for s in range(int(steps[0])):
        k, c = int(active[s]), s % GATHER_STEPS
        if c == 0:
            xc, yc = source.gather(rows[:k, s:s + GATHER_STEPS], models[:k])
        keys = step_keys(dropout_seeds[:k], step0[:k] + np.uint64(s))
        if k not in views:
            views[k] = (params.prefix(k), grads.prefix(k), StepRows.of(np.full(k, batch), batch, dtype, device))
        p_k, g_k, full_rows = views[k]
        step_rows = full_rows if (sizes[:k, s] == batch).all() else StepRows.of(sizes[:k, s], batch, dtype, device)
        loss = train_step(layout, blocks, p_k, g_k, xc[:k, c], yc[:k, c], step_rows, keys, rm[:, :k], rv[:, :k])
        adam.step(k)
        loss_sum[:k] += loss.to(loss_sum.dtype)
    return adam.steps(), loss_sum.cpu().double().numpy()


class _RowSource:
    """The one shared pool batches and validation sets are gathered from, and each model's
    `Standardizer` (fitted on its training rows). Rows are standardized per model as they are
    gathered; no model gets a copy of its rows. `train_rows[m]`, `val_rows[m]`: model m's rows."""

    def __init__(self, pool_x: np.ndarray, pool_y: np.ndarray, jobs: list[ModelJob], dtype: torch.dtype,
                 device: torch.device) -> None:
        pool_x = np.asarray(pool_x)
        self.standardizers = [Standardizer.fit(pool_x[j.train_idx]) for j in jobs]
        # x and y side by side, padded to 16 values: a row of float32 is one 64-byte cache line, and a
        # random row of a pool of millions costs one cache miss instead of two.
        self.xy = torch.zeros(len(pool_x), PACKED_WIDTH, dtype=dtype)
        self.xy[:, :N_INPUTS] = torch.from_numpy(np.ascontiguousarray(pool_x, dtype=np.float64)).to(dtype)
        self.xy[:, N_INPUTS] = torch.from_numpy(np.ascontiguousarray(pool_y, dtype=np.float64)).to(dtype)
        self.train_rows = [np.asarray(j.train_idx, dtype=np.int64) for j in jobs]
        self.val_rows = [np.asarray(j.val_idx, dtype=np.int64) for j in jobs]
        self.mean = torch.tensor(np.stack([s.mean for s in self.standardizers]), dtype=dtype)
        self.std = torch.tensor(np.stack([s.std for s in self.standardizers]), dtype=dtype)
        self.device = device

    def gather(self, rows: torch.Tensor, models: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Standardized inputs [k, ..., 14] and targets [k, ...] of `rows` [k, ...] of the k `models`."""
        xy = self.xy.index_select(0, rows.reshape(-1)).view(*rows.shape, PACKED_WIDTH)
        shape = (len(models),) + (1,) * (rows.dim() - 1) + (-1,)
        x = (xy[..., :N_INPUTS] - self.mean[models].view(shape)) / self.std[models].view(shape)
        return x.to(self.device), xy[..., N_INPUTS].to(self.device)


def _validate(layout: ParamLayout, w: torch.Tensor, rm: torch.Tensor, rv: torch.Tensor, source: _RowSource,
              models: torch.Tensor, val_idx: np.ndarray, n_val: np.ndarray) -> np.ndarray:
    """Eval-mode validation MSE of each packed model on its own (padded) validation rows.

    The models are taken in decreasing order of validation rows, so each pass over a block of rows
    computes only the prefix of models that still have rows there."""
    k = len(val_idx)
    order = np.argsort(-n_val, kind="stable")
    n_sorted = n_val[order]
    perm = torch.from_numpy(order).to(w.device)
    params = layout.unpack(w[perm])
    rm, rv = rm[:, perm], rv[:, perm]
    rows = max(256, EVAL_ROWS // k)
    sums = torch.zeros(k, dtype=_sum_dtype(source.device), device=source.device)
    idx_all = torch.from_numpy(val_idx[order])
    limit = torch.from_numpy(n_sorted).unsqueeze(1).to(source.device)
    sorted_models = models[torch.from_numpy(order)]
    for start in range(0, int(n_sorted[0]), rows):
        kc = int((n_sorted > start).sum())
        idx = idx_all[:kc, start:start + rows]
        x, y = source.gather(idx, sorted_models[:kc])
        out = _eval_forward(layout, params.prefix(kc), x, rm[:, :kc], rv[:, :kc])
        valid = torch.arange(start, start + idx.shape[1], device=source.device).unsqueeze(0) < limit[:kc]
        sums[:kc] += torch.where(valid, (out - y) ** 2, 0.0).to(sums.dtype).sum(dim=1)
    mse = np.empty(k)
    mse[order] = sums.cpu().double().numpy() / n_sorted
    return mse


def _export(layout: ParamLayout, best: dict[str, torch.Tensor], m: int, standardizer: Standardizer,
            history: dict[str, list[float]], best_epoch: int, best_val: float, stopped_early: bool,
            seed: int, config: TrainConfig) -> TrainedModel:
    model = FCNN().to(best["flat"].dtype)
    state = {name: layout.view(best["flat"][m:m + 1], name)[0].clone() for name in layout.slots}
    for i in range(layout.n_layers):
        state[f"blocks.{i}.1.running_mean"] = best["rm"][i, m].clone()
        state[f"blocks.{i}.1.running_var"] = best["rv"][i, m].clone()
        state[f"blocks.{i}.1.num_batches_tracked"] = best["nb"][m].clone()
    model.load_state_dict(state)
    model.eval()
    return TrainedModel(model=model, standardizer=standardizer, history=history, best_epoch=best_epoch,
                        best_val_loss=best_val, stopped_early=stopped_early, seed=seed, config=config)
