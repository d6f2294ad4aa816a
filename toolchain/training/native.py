"""The batched trainer's native kernels (kernels/fcnn_blocks.c), built with the system C compiler on
first use and cached, and loaded with ctypes.

The library is cached under `$TOOLCHAIN_CACHE_DIR` (default `$XDG_CACHE_HOME/toolchain`, else
`~/.cache/toolchain`) by a hash of its source, compiler and flags, written to a temporary name and
renamed, so concurrent processes (Ray workers, parallel tests) never load a half-written file.
Without a compiler, or with `TOOLCHAIN_NATIVE_KERNELS=0`, `load()` returns None and says why; the
trainer then runs the same step in torch operations (slower on a CPU, the path on CUDA/MPS).
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

SOURCE = Path(__file__).with_name("kernels") / "fcnn_blocks.c"
SOURCES = (SOURCE, SOURCE.with_suffix(".inc"))  # the .c includes the .inc once per precision
# No FMA contraction: with the kernels' fixed summation order, results do not depend on the vector ISA.
CFLAGS = ("-std=gnu99", "-O3", "-ffp-contract=off", "-fno-math-errno", "-fPIC", "-shared")

_P, _I, _L, _U32 = ctypes.c_void_p, ctypes.c_int, ctypes.c_long, ctypes.c_uint32


@dataclass(frozen=True)
class NativeKernels:
    """The loaded library: its path and the forward/backward entry points per dtype name."""

    path: Path
    forward: dict[str, Any]  # ctypes function pointers
    backward: dict[str, Any]
    dropout_bits: Any


@dataclass(frozen=True)
class NativeStatus:
    kernels: NativeKernels | None
    reason: str  # what was loaded, or why nothing was


def cache_dir() -> Path:
    if os.environ.get("TOOLCHAIN_CACHE_DIR"):
        return Path(os.environ["TOOLCHAIN_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "toolchain"


def _compiler() -> str | None:
    for name in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if name and shutil.which(name):
            return name
    return None


def _build(cc: str) -> Path:
    version = subprocess.run([cc, "--version"], capture_output=True, text=True).stdout
    key = "\0".join([*(p.read_text() for p in SOURCES), cc, version, *CFLAGS])
    digest = hashlib.sha256(key.encode()).hexdigest()[:16]
    target = cache_dir() / f"libfcnn_blocks-{digest}.so"
    if target.exists():
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=target.name, suffix=".tmp")
    os.close(fd)
    try:
        done = subprocess.run([cc, *CFLAGS, "-o", tmp, str(SOURCE), "-lm"], capture_output=True, text=True)
        if done.returncode != 0:
            raise OSError(f"{cc} failed on {SOURCE.name}: {done.stderr.strip()[:500]}")
        os.replace(tmp, target)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return target


def _bind(lib: ctypes.CDLL, path: Path) -> NativeKernels:
    forward, backward = {}, {}
    for name, real in (("float32", ctypes.c_float), ("float64", ctypes.c_double)):
        suffix = "f32" if name == "float32" else "f64"
        fwd = getattr(lib, f"fcnn_block_forward_{suffix}")
        fwd.restype = None
        fwd.argtypes = [_I, _I, _I, _I, _P, _P, _P, _P, _P, _L, _P, _U32, real, real, real, _P, _P, _P, _P, _P]
        bwd = getattr(lib, f"fcnn_block_backward_{suffix}")
        bwd.restype = None
        bwd.argtypes = [_I, _I, _I, _P, _P, _P, _P, _P, _P, _P, _L, real, _P, _P, _P, _L]
        forward[name], backward[name] = fwd, bwd
    bits = lib.fcnn_dropout_bits
    bits.restype, bits.argtypes = _U32, [ctypes.c_uint64, _U32]
    return NativeKernels(path=path, forward=forward, backward=backward, dropout_bits=bits)


@cache
def load() -> NativeStatus:
    """The native kernels, built if needed; None (with the reason) where they cannot be."""
    if os.environ.get("TOOLCHAIN_NATIVE_KERNELS", "1") == "0":
        return NativeStatus(None, "native kernels off (TOOLCHAIN_NATIVE_KERNELS=0)")
    cc = _compiler()
    if cc is None:
        return NativeStatus(None, "no C compiler (cc, gcc or clang) on PATH: install one for the fast CPU trainer")
    try:
        path = _build(cc)
        return NativeStatus(_bind(ctypes.CDLL(str(path)), path), f"native kernels ({cc}, {path.name})")
    except OSError as exc:
        return NativeStatus(None, f"native kernels unavailable: {exc}")
