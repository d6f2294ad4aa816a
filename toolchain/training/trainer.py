"""Single-model training of the FCNN: physical-unit arrays in, a `TrainedModel` out.

`train_model(x_train, y_train, x_val, y_val, config, seed)` fits a `Standardizer` on `x_train`, trains
an `FCNN` with Adam and MSE on mini-batches, evaluates the validation MSE after every epoch and stops
when it has not improved for `config.patience` epochs, keeping the best epoch's weights.

All randomness of one model comes from its integer seed, split by `model_seeds` into three streams:
weight initialisation (torch), batch order (numpy permutation per epoch, cut by `batch_sizes`: every
training row once per epoch) and dropout masks (`dropout.py`: a hash of the step's key and the unit).
Adam is torch's fused kernel. The batched study trainer (`batched.py`) uses exactly the same streams
and the same Adam kernel, so a study fold model equals `train_model` with the same data and seed up
to float rounding.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from toolchain.config import to_dict
from toolchain.errors import ToolchainError
from toolchain.interface import N_INPUTS
from toolchain.training.dropout import multipliers, step_keys
from toolchain.training.model import FCNN, Standardizer

EVAL_CHUNK = 65536  # rows per forward pass when evaluating; bounds memory, not results
TORCH_DTYPES = {"float32": torch.float32, "float64": torch.float64}
NUMPY_DTYPES = {torch.float32: np.float32, torch.float64: np.float64}


@dataclass
class TrainConfig:
    """Hyper-parameters of one FCNN fit (the paper's: Adam 1e-3, MSE, batch 64, <= 100 epochs, patience 10)."""

    epochs: int = 100
    batch_size: int = 64
    lr: float = 1e-3
    betas: tuple[float, float] = (0.9, 0.999)
    adam_eps: float = 1e-8
    patience: int = 10          # epochs without a validation improvement before stopping
    min_delta: float = 0.0      # an improvement must lower the best validation MSE by more than this
    dtype: str = "float32"      # "float64" only for numerics checks (batched vs single trainer)

    def __post_init__(self) -> None:
        if self.dtype not in TORCH_DTYPES:
            raise ToolchainError(f"training config: dtype must be one of {', '.join(TORCH_DTYPES)}, got {self.dtype!r}")
        for name in ("epochs", "patience"):
            if int(getattr(self, name)) < 1:
                raise ToolchainError(f"training config: {name} must be >= 1, got {getattr(self, name)}")
        if int(self.batch_size) < 3:  # BatchNorm needs 2 rows, and a lone last row joins a batch (batch_sizes)
            raise ToolchainError(f"training config: batch_size must be >= 3, got {self.batch_size}")
        if not self.lr > 0:
            raise ToolchainError(f"training config: lr must be > 0, got {self.lr}")
        self.betas = (float(self.betas[0]), float(self.betas[1]))


@dataclass
class TrainedModel:
    """An FCNN in eval mode with the standardizer fitted on its training split and its training record."""

    model: FCNN
    standardizer: Standardizer
    history: dict[str, list[float]]  # "train_loss" (mean over steps, dropout on), "val_loss" per epoch
    best_epoch: int                  # 1-based epoch whose weights the model holds
    best_val_loss: float
    stopped_early: bool
    seed: int
    config: TrainConfig = field(default_factory=TrainConfig)

    def predict(self, x: np.ndarray) -> np.ndarray:
        """Hip moment [Nm/kg] for physical-unit inputs [N, 14]."""
        return predict(self.model, self.standardizer, x)

    def checkpoint(self) -> dict[str, Any]:
        """The `model.pt` payload of the contracts: state_dict, standardizer, config."""
        return {
            "state_dict": {k: v.detach().clone() for k, v in self.model.state_dict().items()},
            "standardizer": self.standardizer.to_dict(),
            "config": {**to_dict(self.config), "seed": int(self.seed), "best_epoch": int(self.best_epoch)},
        }


def model_seeds(seed: int) -> tuple[int, int, int]:
    """(init, batch order, dropout) seeds of one model, derived from its seed."""
    init, order, dropout = np.random.SeedSequence(int(seed)).generate_state(3)
    return int(init), int(order), int(dropout)


def init_fcnn(init_seed: int, dtype: torch.dtype = torch.float32) -> FCNN:
    """A freshly initialised FCNN whose weights depend only on `init_seed` (global RNG left untouched)."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(int(init_seed))
        return FCNN().to(dtype)


def batch_sizes(n: int, batch_size: int) -> np.ndarray:
    """Rows of each batch of an epoch over n rows: full batches and a last partial one of
    n mod batch_size rows. BatchNorm needs two rows, so a remainder of one row is not a batch of its
    own: the last full batch and that row are cut into two batches (33 + 32 rows for 64)."""
    if n < 2:
        raise ToolchainError(f"training split has {n} sample(s); BatchNorm needs batches of at least 2")
    full, rest = divmod(n, batch_size)
    sizes = [batch_size] * full + ([rest] if rest else [])
    if rest == 1 and full > 0:
        sizes[-2:] = [(batch_size + 2) // 2, (batch_size + 1) // 2]
    return np.asarray(sizes, dtype=np.int64)


def epoch_batches(rng: np.random.Generator, n: int, batch_size: int) -> tuple[np.ndarray, np.ndarray]:
    """One shuffled epoch: row indices [n_steps, batch_size] (a partial batch padded with zeros) and
    the rows in use of each step [n_steps]. Every row is in exactly one batch."""
    sizes = batch_sizes(n, batch_size)
    order = rng.permutation(n)
    rows = np.zeros((len(sizes), batch_size), dtype=np.int64)
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    for step in np.flatnonzero(sizes < batch_size):
        rows[step, : sizes[step]] = order[starts[step]: starts[step] + sizes[step]]
    full = sizes == batch_size
    rows[full] = order[: int(full.sum()) * batch_size].reshape(-1, batch_size)
    return rows, sizes


def step_dropout(dropout_seed: int, step: int, n_layers: int, width: int, n_rows: int, config: TrainConfig,
                 p: float, dtype: torch.dtype) -> torch.Tensor:
    """Dropout multipliers [layer, n_rows, width] of one step of `train_model` (see `dropout.py`)."""
    keys = step_keys(np.array([dropout_seed]), np.array([step]))
    return multipliers(keys, n_layers, width, config.batch_size, p, dtype)[0, :, :, :n_rows].transpose(1, 2)


def drop_pre_norm_bias_grads(model: FCNN) -> None:
    """Remove the gradient of each Linear bias that feeds a BatchNorm (see `PRE_NORM_NOTE`)."""
    for linear, _, _, _ in model.block_layers():
        linear.bias.grad = None


PRE_NORM_NOTE = (
    "The bias of a Linear layer followed by train-mode BatchNorm has an exact gradient of zero (the batch "
    "mean is subtracted). In float arithmetic it gets rounding noise instead, which Adam's per-parameter "
    "normalisation turns into lr-sized random steps; the running mean then lags behind those steps and the "
    "eval-mode output jitters. Both trainers therefore use the exact gradient, zero, for those biases."
)


def dropout_p(model: FCNN) -> float:
    return float(model.block_layers()[0][3].p)


def forward_with_masks(model: FCNN, x: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    """Train-mode forward with explicit dropout masks [layer, batch, width] (None: no dropout)."""
    for i, (linear, norm, relu, _) in enumerate(model.block_layers()):
        x = relu(norm(linear(x)))
        if mask is not None:
            x = x * mask[i]
    return model.head(x)


def predict(model: FCNN, standardizer: Standardizer, x: np.ndarray) -> np.ndarray:
    """Eval-mode predictions [N] in Nm/kg for physical-unit inputs [N, 14], in bounded chunks."""
    x = np.asarray(x)
    was_training = model.training
    model.eval()
    out = np.empty(len(x), dtype=np.float32)
    dtype = model.head.weight.dtype
    with torch.no_grad():
        for start in range(0, len(x), EVAL_CHUNK):
            xb = standardize(standardizer, x[start:start + EVAL_CHUNK], dtype)
            out[start:start + EVAL_CHUNK] = model(xb)[:, 0].numpy()
    model.train(was_training)
    return out


def standardize(standardizer: Standardizer, x: np.ndarray, dtype: torch.dtype) -> torch.Tensor:
    """Standardized inputs as a tensor of `dtype` (float64 is computed in float64, not via float32)."""
    return torch.from_numpy(standardizer.transform(x, NUMPY_DTYPES[dtype]))


def check_xy(x: np.ndarray, y: np.ndarray, what: str) -> tuple[np.ndarray, np.ndarray]:
    """Validate a (inputs, target) pair: shapes [N, 14] and [N], finite values."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64).reshape(-1)
    if x.ndim != 2 or x.shape[1] != N_INPUTS:
        raise ToolchainError(f"{what}: inputs must have shape [N, {N_INPUTS}], got {list(x.shape)}")
    if len(y) != len(x):
        raise ToolchainError(f"{what}: {len(x)} input rows but {len(y)} targets")
    for name, arr in (("inputs", x), ("target", y)):
        bad = np.flatnonzero(~np.isfinite(arr).reshape(len(arr), -1).all(axis=1))
        if len(bad):
            raise ToolchainError(f"{what}: {len(bad)} rows with NaN/inf {name} (first rows {bad[:5].tolist()}); "
                                 "drop or fill them before training")
    return x, y


def train_model(
    x_train: np.ndarray,
    y_train: np.ndarray,
    x_val: np.ndarray,
    y_val: np.ndarray,
    config: TrainConfig | None = None,
    seed: int = 0,
) -> TrainedModel:
    """Train one FCNN on physical-unit inputs; early stopping on (x_val, y_val) keeps the best weights."""
    config = config or TrainConfig()
    x_train, y_train = check_xy(x_train, y_train, "training split")
    x_val, y_val = check_xy(x_val, y_val, "validation split")
    batch_sizes(len(x_train), config.batch_size)  # raises on a split too small for one batch
    if len(x_val) == 0:
        raise ToolchainError("validation split is empty; early stopping needs validation samples")

    init_seed, order_seed, dropout_seed = model_seeds(seed)
    dtype = TORCH_DTYPES[config.dtype]
    standardizer = Standardizer.fit(x_train)
    xt = standardize(standardizer, x_train, dtype)
    yt = torch.from_numpy(y_train).to(dtype)
    xv = standardize(standardizer, x_val, dtype)
    yv = y_val.astype(NUMPY_DTYPES[dtype])

    model = init_fcnn(init_seed, dtype)
    p = dropout_p(model)
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr, betas=config.betas, eps=config.adam_eps,
                                 fused=True)
    order_rng = np.random.default_rng(order_seed)
    width = model.block_layers()[0][0].out_features
    n_layers, step = len(model.blocks), 0

    history: dict[str, list[float]] = {"train_loss": [], "val_loss": []}
    best_val, best_epoch, bad_epochs = float("inf"), 0, 0
    best_state = copy.deepcopy(model.state_dict())
    stopped_early = False
    for epoch in range(1, config.epochs + 1):
        model.train()
        rows, sizes = epoch_batches(order_rng, len(xt), config.batch_size)
        loss_sum = 0.0
        for batch_rows, n_rows in zip(rows, sizes):
            mask = step_dropout(dropout_seed, step, n_layers, width, int(n_rows), config, p, dtype) if p > 0 else None
            idx = torch.from_numpy(batch_rows[:n_rows])
            step += 1
            pred = forward_with_masks(model, xt[idx], mask)
            loss = F.mse_loss(pred[:, 0], yt[idx])
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            drop_pre_norm_bias_grads(model)
            optimizer.step()
            loss_sum += float(loss.detach())
        model.eval()
        val = float(np.mean((predict_standardized(model, xv) - yv) ** 2, dtype=np.float64))
        history["train_loss"].append(loss_sum / len(sizes))
        history["val_loss"].append(val)
        if val < best_val - config.min_delta:
            best_val, best_epoch, bad_epochs = val, epoch, 0
            best_state = copy.deepcopy(model.state_dict())
        else:
            bad_epochs += 1
            if bad_epochs >= config.patience:
                stopped_early = epoch < config.epochs
                break
    model.load_state_dict(best_state)
    model.eval()
    return TrainedModel(model=model, standardizer=standardizer, history=history, best_epoch=best_epoch,
                        best_val_loss=best_val, stopped_early=stopped_early, seed=int(seed), config=config)


def predict_standardized(model: FCNN, xs: torch.Tensor) -> np.ndarray:
    """Eval-mode outputs [N] for already standardized inputs (in the model's dtype, and returned in it)."""
    out = np.empty(len(xs), dtype=NUMPY_DTYPES[xs.dtype])
    with torch.no_grad():
        for start in range(0, len(xs), EVAL_CHUNK):
            out[start:start + EVAL_CHUNK] = model(xs[start:start + EVAL_CHUNK])[:, 0].numpy()
    return out
