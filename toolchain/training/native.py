"""The batched trainer's native kernels (kernels/fcnn_blocks.c), built with the system C compiler on
first use and cached, and loaded with ctypes.

Two CPU paths live in the library (`NativeStatus.path` names the one in use):
- "fused step": one call per training step runs every model's whole step (forward, backward and Adam,
  the matmuls in the library's own FMA kernel, `fcnn_step.inc`). It needs x86-64 with AVX2 and FMA;
- "block kernels": the BatchNorm/ReLU/dropout half of each block in C, the matmuls and Adam in torch
  (any other CPU the compiler targets).

The library is cached under `$TOOLCHAIN_CACHE_DIR` (default `$XDG_CACHE_HOME/toolchain`, else
`~/.cache/toolchain`) by a hash of its source, compiler, flags and the machine's architecture, written
to a temporary name and renamed, so concurrent processes (Ray workers, parallel tests) never load a
half-written file. `$CC` may carry flags (`ccache gcc`). Without a compiler, with
`TOOLCHAIN_NATIVE_KERNELS=0` (or an unknown setting), or when the build fails, `load()` returns a
`NativeStatus` without kernels and with the reason; the trainer then runs the same step in torch
operations (slower on a CPU, the path on CUDA/MPS).
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import shlex
import shutil
import subprocess
import tempfile
from dataclasses import dataclass, replace
from functools import cache
from pathlib import Path
from typing import Any

SOURCE = Path(__file__).with_name("kernels") / "fcnn_blocks.c"
SOURCES = (SOURCE, SOURCE.with_suffix(".inc"), SOURCE.with_name("fcnn_step.inc"))  # included per precision
# No FMA contraction: with the block kernels' fixed summation order, their results do not depend on the
# vector ISA. The fused step's FMAs are explicit, and it runs only on CPUs that have them.
CFLAGS = ("-std=gnu99", "-O3", "-ffp-contract=off", "-fno-math-errno", "-fPIC", "-shared")

_P, _I, _L, _U32, _D = ctypes.c_void_p, ctypes.c_int, ctypes.c_long, ctypes.c_uint32, ctypes.c_double


@dataclass(frozen=True)
class NativeKernels:
    """The loaded library: its path and the forward/backward entry points per dtype name."""

    path: Path
    forward: dict[str, Any]  # ctypes function pointers
    backward: dict[str, Any]
    dropout_bits: Any
    train_epoch: dict[str, Any]  # an epoch of fused steps per dtype name; empty where the CPU cannot run it
    eval_sse: dict[str, Any]  # the fused path's validation pass, likewise
    work_size: Any
    eval_work_size: Any

    @property
    def step_path(self) -> str:
        return "fused step" if self.train_epoch else "block kernels"


@dataclass(frozen=True)
class NativeStatus:
    kernels: NativeKernels | None
    reason: str  # what was loaded, or why nothing was

    @property
    def path(self) -> str:
        """The CPU step the batched trainer runs: "fused step", "block kernels" or "torch ops"; each
        rounds differently from the others."""
        return self.kernels.step_path if self.kernels is not None else "torch ops"


def cache_dir() -> Path:
    if os.environ.get("TOOLCHAIN_CACHE_DIR"):
        return Path(os.environ["TOOLCHAIN_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "toolchain"


def _compiler() -> list[str] | None:
    """The compiler command: $CC (split like a shell would), else cc, gcc or clang on PATH."""
    given = shlex.split(os.environ.get("CC", ""))
    for command in (given, ["cc"], ["gcc"], ["clang"]):
        if command and shutil.which(command[0]):
            return command
    return None


def _run(command: list[str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(command, capture_output=True, text=True, errors="replace")


def _build(cc: list[str]) -> Path:
    version = _run([*cc, "--version"]).stdout
    key = "\0".join([*(p.read_text() for p in SOURCES), *cc, version, *CFLAGS, platform.machine()])
    digest = hashlib.sha256(key.encode()).hexdigest()[:16]
    folder = cache_dir()
    target = folder / f"libfcnn_blocks-{digest}.so"
    if target.exists():
        return target
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=target.name, suffix=".tmp")
    except OSError as exc:
        raise OSError(f"cannot write the kernel cache {folder} ({exc.strerror}); set TOOLCHAIN_CACHE_DIR to a "
                      "writable folder") from None
    os.close(fd)
    try:
        done = _run([*cc, *CFLAGS, "-o", tmp, str(SOURCE), "-lm"])
        if done.returncode != 0:
            raise OSError(f"{' '.join(cc)} failed on {SOURCE.name}: {done.stderr.strip()[:500]}")
        os.replace(tmp, target)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return target


def _bind(lib: ctypes.CDLL, path: Path) -> NativeKernels:
    forward, backward, train_epoch, eval_sse = {}, {}, {}, {}
    lib.fcnn_fused_step_available.restype, lib.fcnn_fused_step_available.argtypes = _I, []
    fused = bool(lib.fcnn_fused_step_available())
    for name, real in (("float32", ctypes.c_float), ("float64", ctypes.c_double)):
        suffix = "f32" if name == "float32" else "f64"
        fwd = getattr(lib, f"fcnn_block_forward_{suffix}")
        fwd.restype = None
        fwd.argtypes = [_I, _I, _I, _I, _P, _P, _P, _P, _P, _L, _P, _U32, real, real, real, _P, _P, _P, _P, _P]
        bwd = getattr(lib, f"fcnn_block_backward_{suffix}")
        bwd.restype = None
        bwd.argtypes = [_I, _I, _I, _P, _P, _P, _P, _P, _P, _P, _L, real, _P, _P, _P, _L]
        forward[name], backward[name] = fwd, bwd
        if fused:
            epoch = getattr(lib, f"fcnn_train_epoch_{suffix}")
            epoch.restype = None
            epoch.argtypes = [_I, _P, _I, _I, _I, _I, _I, _P, _P, _P, _P, _P, _L, _P, _L, _P, _L, _P, _P, _P, _P, _U32,
                              real, real, real, _P, _P, _L, _P, _D, _D, _D, _D, _P, _P, _P]
            train_epoch[name] = epoch
            sse = getattr(lib, f"fcnn_eval_sse_{suffix}")
            sse.restype = None
            sse.argtypes = [_I, _I, _I, _I, _P, _P, _L, _P, _P, _L, real, _P, _L, _P, _L, _P, _P, _P, _P, _P]
            eval_sse[name] = sse
    bits = lib.fcnn_dropout_bits
    bits.restype, bits.argtypes = _U32, [ctypes.c_uint64, _U32]
    work = lib.fcnn_step_work_size
    work.restype, work.argtypes = _L, [_I, _I, _I, _I]
    eval_work = lib.fcnn_eval_work_size
    eval_work.restype, eval_work.argtypes = _L, [_I, _I, _I]
    return NativeKernels(path=path, forward=forward, backward=backward, dropout_bits=bits, train_epoch=train_epoch,
                         eval_sse=eval_sse, eval_work_size=eval_work,
                         work_size=work)


SETTINGS = ("1", "blocks", "0")  # TOOLCHAIN_NATIVE_KERNELS: the best path, block kernels only, none


@cache
def load() -> NativeStatus:
    """The native kernels, built if needed; without them (and with the reason) where they cannot be.

    TOOLCHAIN_NATIVE_KERNELS=blocks keeps the block kernels but not the fused step (to reproduce models
    trained on that path bit for bit, or to match Ray workers without AVX2 + FMA); =0 uses none."""
    setting = os.environ.get("TOOLCHAIN_NATIVE_KERNELS", "1")
    if setting not in SETTINGS:
        return NativeStatus(None, f"TOOLCHAIN_NATIVE_KERNELS={setting!r} is not one of {', '.join(SETTINGS)}: "
                                  "native kernels off")
    if setting == "0":
        return NativeStatus(None, "native kernels off (TOOLCHAIN_NATIVE_KERNELS=0)")
    cc = _compiler()
    if cc is None:
        return NativeStatus(None, "no C compiler (cc, gcc or clang) on PATH: install one for the fast CPU trainer")
    try:
        path = _build(cc)
        kernels = _bind(ctypes.CDLL(str(path)), path)
    except (OSError, RuntimeError) as exc:  # RuntimeError: Path.home() without a home folder
        return NativeStatus(None, f"native kernels unavailable: {exc}")
    if setting == "blocks":
        kernels = replace(kernels, train_epoch={}, eval_sse={})
        detail = ", TOOLCHAIN_NATIVE_KERNELS=blocks"
    else:
        detail = "" if kernels.train_epoch else ", the CPU has no AVX2 + FMA for the fused step"
    return NativeStatus(kernels, f"native {kernels.step_path} ({' '.join(cc)}, {path.name}{detail})")
