"""One training step of k FCNNs at once, forward and backward by hand (no autograd graph).

Activations are feature-major, [k, units, batch]: each Linear layer is one `torch.bmm` over the model
dimension (W [k, out, in] @ h [k, in, batch]), and each (model, unit) row of a batch is contiguous, so
the elementwise half of a hidden block (BatchNorm with batch statistics, ReLU, dropout) runs row by row.
That half has two implementations with one contract:
- `NativeBlocks`: the C kernels of `native.py`, one pass over a row per reduction and one to write,
  dropout bits hashed in place (`dropout.py`): the fast path on a CPU;
- `TorchBlocks`: the same arithmetic in torch operations, masks from `dropout.keep_mask`: the path on
  CUDA/MPS and without a C compiler.
On x86-64 with AVX2 and FMA, `FusedEpoch` runs whole steps instead, Adam and the row gather included,
a whole epoch in one native call (`kernels/fcnn_step.inc`): per model the matmuls in the library's own
register-tiled kernel and the same BatchNorm/ReLU/dropout contract, so a model's numbers stay in the
core's caches.
A last, partial batch is padded to the batch size; `n_valid[m]` rows of model m's batch are in use and
its padded rows carry no gradient. The Linear biases before BatchNorm only enter the running mean:
their gradient is exactly zero (`trainer.PRE_NORM_NOTE`) and never written.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import torch

from toolchain.errors import ToolchainError
from toolchain.training.dropout import keep_scale, keep_threshold, multipliers
from toolchain.training.model import FCNN
from toolchain.training.native import NativeKernels


class ParamLayout:
    """Where each FCNN parameter sits in the flat per-model parameter vector (`named_parameters` order)."""

    def __init__(self, template: FCNN) -> None:
        self.slots: dict[str, tuple[int, tuple[int, ...]]] = {}
        offset = 0
        for name, p in template.named_parameters():
            self.slots[name] = (offset, tuple(p.shape))
            offset += p.numel()
        self.size = offset
        self.n_layers = len(template.blocks)
        first, norm, _, dropout = template.block_layers()[0]
        self.width = first.out_features
        if norm.momentum is None:
            raise ToolchainError("batched training needs BatchNorm layers with a momentum (not a cumulative average)")
        self.bn_eps, self.bn_momentum = float(norm.eps), float(norm.momentum)
        self.p = float(dropout.p)
        self.keep_threshold, self.keep_scale = keep_threshold(self.p), keep_scale(self.p)

    def flatten(self, model: FCNN) -> torch.Tensor:
        return torch.cat([p.detach().reshape(-1) for p in model.parameters()])

    def view(self, flat: torch.Tensor, name: str) -> torch.Tensor:
        offset, shape = self.slots[name]
        return flat[:, offset:offset + math.prod(shape)].view(flat.shape[0], *shape)

    def unpack(self, flat: torch.Tensor) -> Params:
        """Views of every model's parameters in `flat` [M, size], shaped for feature-major matmuls."""
        m = flat.shape[0]
        column = lambda name: self.view(flat, name).view(m, -1, 1)  # noqa: E731 - [M, n, 1] broadcasts over rows
        return Params(
            weights=[self.view(flat, f"blocks.{i}.0.weight") for i in range(self.n_layers)],
            biases=[column(f"blocks.{i}.0.bias") for i in range(self.n_layers)],
            gammas=[column(f"blocks.{i}.1.weight") for i in range(self.n_layers)],
            betas=[column(f"blocks.{i}.1.bias") for i in range(self.n_layers)],
            head_w=self.view(flat, "head.weight"), head_b=column("head.bias"))


@dataclass
class Params:
    """[M, ...] views of the parameters (or of their gradients): Linear weights [M, out, in]; biases,
    BatchNorm gamma and beta [M, width, 1]; the head [M, 1, width] and [M, 1, 1]."""

    weights: list[torch.Tensor]
    biases: list[torch.Tensor]
    gammas: list[torch.Tensor]
    betas: list[torch.Tensor]
    head_w: torch.Tensor
    head_b: torch.Tensor

    def prefix(self, k: int) -> Params:
        cut = lambda ts: [t[:k] for t in ts]  # noqa: E731
        return Params(cut(self.weights), cut(self.biases), cut(self.gammas), cut(self.betas),
                      self.head_w[:k], self.head_b[:k])


@dataclass
class StepRows:
    """The rows of one step's batches: `n_valid` [k] int32, and for masking in torch `valid` [k, 1, B]
    (1 in use, 0 padding) and `inv_n` [k, 1, 1]; `full` when no batch is partial."""

    n_valid: torch.Tensor
    valid: torch.Tensor
    inv_n: torch.Tensor
    full: bool

    @classmethod
    def of(cls, n_valid: np.ndarray, batch: int, dtype: torch.dtype, device: torch.device) -> StepRows:
        n = torch.from_numpy(np.ascontiguousarray(n_valid, dtype=np.int32))
        valid = (torch.arange(batch).unsqueeze(0) < n.unsqueeze(1)).to(dtype).unsqueeze(1)
        return cls(n_valid=n, valid=valid.to(device), inv_n=(1.0 / n.to(dtype)).view(-1, 1, 1).to(device),
                   full=bool((n_valid == batch).all()))


class Blocks(Protocol):
    """The elementwise half of a hidden block, forward (updating the running statistics) and backward
    (writing the gamma and beta gradients into their views)."""

    def forward(self, layer: int, z: torch.Tensor, rows: StepRows, params: Params, keys: np.ndarray,
                run_mean: torch.Tensor, run_var: torch.Tensor) -> tuple[torch.Tensor, tuple[torch.Tensor, ...]]: ...

    def backward(self, layer: int, g_out: torch.Tensor, saved: tuple[torch.Tensor, ...], rows: StepRows,
                 params: Params, grads: Params) -> torch.Tensor: ...


class NativeBlocks:
    def __init__(self, kernels: NativeKernels, layout: ParamLayout, dtype: torch.dtype) -> None:
        name = str(dtype).removeprefix("torch.")
        self.fwd, self.bwd = kernels.forward[name], kernels.backward[name]
        self.layout = layout

    def forward(self, layer: int, z: torch.Tensor, rows: StepRows, params: Params, keys: np.ndarray,
                run_mean: torch.Tensor, run_var: torch.Tensor) -> tuple[torch.Tensor, tuple[torch.Tensor, ...]]:
        k, width, batch = z.shape
        lay = self.layout
        out = torch.empty_like(z)
        mean, invstd = torch.empty(k, width, dtype=z.dtype), torch.empty(k, width, dtype=z.dtype)
        gamma, beta, bias = params.gammas[layer], params.betas[layer], params.biases[layer]
        self.fwd(k, width, batch, layer, z.data_ptr(), rows.n_valid.data_ptr(), gamma.data_ptr(), beta.data_ptr(),
                 bias.data_ptr(), gamma.stride(0), keys.ctypes.data, lay.keep_threshold, lay.keep_scale, lay.bn_eps,
                 lay.bn_momentum, out.data_ptr(), mean.data_ptr(), invstd.data_ptr(), _contiguous(run_mean).data_ptr(),
                 _contiguous(run_var).data_ptr())
        return out, (z, out, mean, invstd)

    def backward(self, layer: int, g_out: torch.Tensor, saved: tuple[torch.Tensor, ...], rows: StepRows,
                 params: Params, grads: Params) -> torch.Tensor:
        z, out, mean, invstd = saved
        k, width, batch = z.shape
        g_out, g_z = g_out.contiguous(), torch.empty_like(z)
        gamma, g_gamma, g_beta = params.gammas[layer], grads.gammas[layer], grads.betas[layer]
        self.bwd(k, width, batch, g_out.data_ptr(), out.data_ptr(), z.data_ptr(), rows.n_valid.data_ptr(),
                 mean.data_ptr(), invstd.data_ptr(), gamma.data_ptr(), gamma.stride(0), self.layout.keep_scale,
                 g_z.data_ptr(), g_gamma.data_ptr(), g_beta.data_ptr(), g_gamma.stride(0))
        return g_z


def _contiguous(t: torch.Tensor) -> torch.Tensor:
    if not t.is_contiguous():
        raise ToolchainError("native kernels need contiguous running statistics")  # a programming error
    return t


class TorchBlocks:
    def __init__(self, layout: ParamLayout) -> None:
        self.layout = layout
        self._masks = torch.empty(0)  # this step's dropout multipliers, drawn at layer 0

    def forward(self, layer: int, z: torch.Tensor, rows: StepRows, params: Params, keys: np.ndarray,
                run_mean: torch.Tensor, run_var: torch.Tensor) -> tuple[torch.Tensor, tuple[torch.Tensor, ...]]:
        lay = self.layout
        k, _, batch = z.shape
        if layer == 0:
            self._masks = multipliers(keys, lay.n_layers, lay.width, batch, lay.p, z.dtype).to(z.device)
        kept = self._masks[:, layer]
        if not rows.full:
            z = z * rows.valid
            kept = kept * rows.valid
        mean = z.sum(dim=2, keepdim=True) * rows.inv_n
        zc = z - mean
        if not rows.full:
            zc.mul_(rows.valid)
        sq_sum = (zc * zc).sum(dim=2, keepdim=True)
        invstd = torch.rsqrt(sq_sum * rows.inv_n + lay.bn_eps)
        scale = params.gammas[layer] * invstd
        out = torch.addcmul(params.betas[layer], zc, scale).relu_().mul_(kept)
        mom = lay.bn_momentum
        run_mean.mul_(1 - mom).add_((mean + params.biases[layer]).view(k, -1), alpha=mom)
        unbiased = sq_sum.view(k, -1) / (rows.n_valid.to(z.device, z.dtype) - 1).unsqueeze(1)
        run_var.mul_(1 - mom).add_(unbiased, alpha=mom)
        return out, (zc, invstd, scale, out)

    def backward(self, layer: int, g_out: torch.Tensor, saved: tuple[torch.Tensor, ...], rows: StepRows,
                 params: Params, grads: Params) -> torch.Tensor:  # noqa: ARG002 - the Blocks protocol
        zc, invstd, scale, out = saved
        ks = self.layout.keep_scale
        # out > 0 exactly where a unit is kept and positive; there d out / d y = keep_scale.
        g_y = torch.ops.aten.threshold_backward(g_out, out, 0)
        g_beta = g_y.sum(dim=2, keepdim=True) * ks
        g_gamma = (g_y * zc).sum(dim=2, keepdim=True) * (invstd * ks)
        # BatchNorm backward: scale * (g_y - mean(g_y) - x_hat * mean(g_y * x_hat))
        g_z = torch.addcmul(-scale * g_beta * rows.inv_n, g_y, scale * ks)
        g_z.addcmul_(zc, g_gamma * invstd * scale * rows.inv_n, value=-1.0)
        if not rows.full:
            g_z.mul_(rows.valid)
        grads.gammas[layer].copy_(g_gamma)
        grads.betas[layer].copy_(g_beta)
        return g_z


def train_step(layout: ParamLayout, blocks: Blocks, params: Params, grads: Params, x: torch.Tensor,
               y: torch.Tensor, rows: StepRows, keys: np.ndarray, run_mean: torch.Tensor,
               run_var: torch.Tensor) -> torch.Tensor:
    """One step of k models; returns each model's batch MSE [k].

    x [k, B, 14] standardized, y [k, B]; `keys` [k] the dropout keys of this step; run_mean / run_var
    [layer, k, width] are updated in place; `grads` (views of the flat gradient rows) receive
    d(MSE)/d(parameters), the pre-norm biases excepted (they stay zero)."""
    k, batch = y.shape
    saved = []
    h = x.transpose(1, 2)  # [k, 14, B]
    for i in range(layout.n_layers):
        z = torch.bmm(params.weights[i], h)
        out, block_saved = blocks.forward(i, z, rows, params, keys, run_mean[i], run_var[i])
        saved.append((h, block_saved))
        h = out
    pred = torch.baddbmm(params.head_b, params.head_w, h).view(k, batch)
    err = pred - y
    if not rows.full:
        err.mul_(rows.valid.view(k, batch))
    inv_n = rows.inv_n.view(k, 1)
    loss = (err * err).sum(dim=1) * inv_n.view(k)
    g_pred = (err * (2.0 * inv_n)).view(k, 1, batch)
    grads.head_w.copy_(torch.bmm(g_pred, h.transpose(1, 2)))
    grads.head_b.copy_(g_pred.sum(dim=2, keepdim=True))
    g_h = params.head_w.transpose(1, 2) * g_pred  # [k, width, 1] x [k, 1, B]: an outer product per model
    for i in reversed(range(layout.n_layers)):
        h_in, block_saved = saved[i]
        g_z = blocks.backward(i, g_h, block_saved, rows, params, grads)
        grads.weights[i].copy_(torch.bmm(g_z, h_in.transpose(1, 2)))
        if i > 0:
            g_h = torch.bmm(params.weights[i].transpose(1, 2), g_z)
    return loss


class FusedEpoch:
    """An epoch of training steps of many models in one native call (`kernels/fcnn_step.inc`): per step and
    model the forward, backward and Adam (in the order of torch's fused Adam, each model with its own
    step count), on rows it gathers and standardizes from the packed pool itself. The parameters,
    gradients and moments are [M, size] rows, the running statistics [layer, M, width]."""

    def __init__(self, kernels: NativeKernels, layout: ParamLayout, dtype: torch.dtype, batch: int,
                 lr: float, betas: tuple[float, float], adam_eps: float) -> None:
        name = str(dtype).removeprefix("torch.")
        self.fn, self.sse_fn = kernels.train_epoch[name], kernels.eval_sse[name]
        self.layout, self.dtype = layout, dtype
        names = [f"blocks.{i}.{part}" for i in range(layout.n_layers)
                 for part in ("0.weight", "0.bias", "1.weight", "1.bias")] + ["head.weight", "head.bias"]
        self.slots = np.array([layout.slots[n][0] for n in names], dtype=np.int64)
        self.n_inputs = layout.slots["blocks.0.0.weight"][1][1]
        self.batch = batch
        self.work = torch.empty(kernels.work_size(layout.n_layers, self.n_inputs, layout.width, batch), dtype=dtype)
        self.eval_work = torch.empty(kernels.eval_work_size(layout.n_layers, self.n_inputs, layout.width), dtype=dtype)
        self.adam = (float(lr), float(betas[0]), float(betas[1]), float(adam_eps))

    def validate(self, w: torch.Tensor, run_mean: torch.Tensor, run_var: torch.Tensor, pool: torch.Tensor,
                 rows: np.ndarray, n_rows: np.ndarray, mean: torch.Tensor, std: torch.Tensor) -> np.ndarray:
        """Eval-mode MSE of each of the M packed models on its validation rows: rows [M, >= max(n_rows)]
        int64 pool rows, n_rows [M]; the rest as for an epoch."""
        lay = self.layout
        for t in (w, pool, mean, std):
            _contiguous(t)
        for t in (run_mean, run_var):
            if t.stride(2) != 1 or t.stride(1) != lay.width or t.shape[1] != w.shape[0]:
                raise ToolchainError("fused validation: each model's running statistics must be a contiguous row")
        rows = np.ascontiguousarray(rows, dtype=np.int64)
        n = np.ascontiguousarray(n_rows, dtype=np.int32)
        if rows.shape[0] != w.shape[0] or len(n) != w.shape[0] or (rows.shape[1] < n).any():
            raise ToolchainError("fused validation: rows do not match the models")
        sse = np.zeros(w.shape[0])
        self.sse_fn(w.shape[0], lay.n_layers, self.n_inputs, lay.width, self.slots.ctypes.data, w.data_ptr(),
                    w.shape[1], run_mean.data_ptr(), run_var.data_ptr(), run_mean.stride(0), lay.bn_eps,
                    pool.data_ptr(), pool.shape[1], rows.ctypes.data, rows.shape[1], n.ctypes.data, mean.data_ptr(),
                    std.data_ptr(), sse.ctypes.data, self.eval_work.data_ptr())
        return np.asarray(sse / n)

    def __call__(self, active: np.ndarray, w: torch.Tensor, grad: torch.Tensor, exp_avg: torch.Tensor,
                 exp_avg_sq: torch.Tensor, pool: torch.Tensor, rows: np.ndarray, mean: torch.Tensor, std: torch.Tensor,
                 sizes: np.ndarray, keys: np.ndarray, run_mean: torch.Tensor, run_var: torch.Tensor,
                 adam_steps: np.ndarray, loss_sum: np.ndarray) -> None:
        """Run len(active) steps of the M packed models; step s trains the first active[s] of them.
        pool [N, width] packed rows (the inputs, then the target); rows [M, steps, B] int64 (each
        batch's pool rows, a partial one padded); mean / std [M, 14] the models' standardization;
        sizes [steps, M] int32 the rows in use, keys [steps, M] uint64 the dropout keys; adam_steps [M]
        float64 (incremented per step); loss_sum [M] float64 (+= each step's batch MSE)."""
        lay = self.layout
        n_models, batch = w.shape[0], self.batch
        for t in (w, grad, exp_avg, exp_avg_sq, pool, mean, std):
            _contiguous(t)
        arrays = {"active": (active, np.int32), "rows": (rows, np.int64), "sizes": (sizes, np.int32),
                  "keys": (keys, np.uint64), "adam_steps": (adam_steps, np.float64), "loss_sum": (loss_sum, np.float64)}
        for name, (a, dtype) in arrays.items():  # programming errors, caught before C reads past an array
            if a.dtype != dtype or not a.flags.c_contiguous:
                raise ToolchainError(f"fused epoch: {name} must be a contiguous {np.dtype(dtype)} array")
        n_steps = len(active)
        if rows.shape != (n_models, n_steps, batch) or not sizes.shape == keys.shape == (n_steps, n_models):
            raise ToolchainError("fused epoch: rows, sizes and keys do not match the models and steps")
        for t in (run_mean, run_var):
            if t.stride(2) != 1 or t.stride(1) != lay.width or t.shape[1] != n_models:
                raise ToolchainError("fused epoch: each model's running statistics must be a contiguous row")
        lr, beta1, beta2, eps = self.adam
        loss = torch.empty(n_models, dtype=self.dtype)
        self.fn(n_steps, active.ctypes.data, n_models, lay.n_layers, self.n_inputs, lay.width, batch,
                self.slots.ctypes.data, w.data_ptr(), grad.data_ptr(), exp_avg.data_ptr(), exp_avg_sq.data_ptr(),
                w.shape[1], pool.data_ptr(), pool.shape[1], rows.ctypes.data, n_steps * batch, mean.data_ptr(),
                std.data_ptr(), sizes.ctypes.data, keys.ctypes.data, lay.keep_threshold, lay.keep_scale, lay.bn_eps,
                lay.bn_momentum, run_mean.data_ptr(), run_var.data_ptr(), run_mean.stride(0),
                adam_steps.ctypes.data, lr, beta1, beta2, eps, loss_sum.ctypes.data, loss.data_ptr(),
                self.work.data_ptr())
