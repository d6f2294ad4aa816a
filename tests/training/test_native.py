"""The native kernels' build: cached by source, compiler and flags; every way it cannot be says why."""

from __future__ import annotations

import platform
from collections.abc import Iterator
from pathlib import Path

import pytest

from toolchain.training import native


@pytest.fixture(autouse=True)
def fresh_load(tmp_path, monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    monkeypatch.setenv("TOOLCHAIN_CACHE_DIR", str(tmp_path / "cache"))
    native.load.cache_clear()
    yield
    native.load.cache_clear()


def test_builds_once_into_the_cache(tmp_path) -> None:
    first = native.load()
    assert first.kernels is not None, first.reason
    assert first.kernels.path.parent == tmp_path / "cache" and first.kernels.path.name.startswith("libfcnn_blocks-")
    built = first.kernels.path.stat().st_mtime_ns
    native.load.cache_clear()
    again = native.load()
    assert again.kernels is not None and again.kernels.path == first.kernels.path
    assert again.kernels.path.stat().st_mtime_ns == built  # reused, not rebuilt
    assert [p.name for p in (tmp_path / "cache").iterdir()] == [first.kernels.path.name]  # no temporary left


def test_switched_off_by_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("TOOLCHAIN_NATIVE_KERNELS", "0")
    status = native.load()
    assert status.kernels is None and "TOOLCHAIN_NATIVE_KERNELS=0" in status.reason


def test_no_compiler_is_named(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(native, "_compiler", lambda: None)
    status = native.load()
    assert status.kernels is None and "no C compiler" in status.reason


def test_failing_compiler_is_named_and_leaves_nothing(tmp_path, monkeypatch: pytest.MonkeyPatch) -> None:
    fake = tmp_path / "bin" / "cc"
    fake.parent.mkdir()
    fake.write_text("#!/bin/sh\n[ \"$1\" = --version ] && echo fake-cc 1.0 && exit 0\n"
                    "echo 'error: broken' >&2\nexit 1\n")
    fake.chmod(0o755)
    monkeypatch.setenv("CC", str(fake))
    status = native.load()
    assert status.kernels is None and "failed on fcnn_blocks.c" in status.reason and "broken" in status.reason
    assert not list((tmp_path / "cache").iterdir())


def test_cc_may_carry_a_launcher(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CC", "env gcc")
    status = native.load()
    assert status.kernels is not None and "(env gcc," in status.reason


def test_unwritable_cache_names_the_setting(tmp_path, monkeypatch: pytest.MonkeyPatch) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("TOOLCHAIN_CACHE_DIR", str(blocker / "cache"))
    status = native.load()
    assert status.kernels is None and "TOOLCHAIN_CACHE_DIR" in status.reason


@pytest.mark.skipif(platform.machine() != "x86_64" or not Path("/proc/cpuinfo").is_file(),
                    reason="the fused step is built for x86-64; /proc/cpuinfo names the CPU's features on Linux")
def test_the_fused_step_is_used_exactly_where_the_cpu_has_avx2_and_fma() -> None:
    flags = set(next(line for line in Path("/proc/cpuinfo").read_text().splitlines()
                     if line.startswith("flags")).split(":", 1)[1].split())
    status = native.load()
    assert status.kernels is not None, status.reason
    expected = "fused step" if {"avx2", "fma"} <= flags else "block kernels"
    assert status.path == expected and f"native {expected}" in status.reason
    assert bool(status.kernels.train_epoch) == bool(status.kernels.eval_sse) == (expected == "fused step")


def test_without_kernels_the_path_is_torch_ops(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("TOOLCHAIN_NATIVE_KERNELS", "0")
    assert native.load().path == "torch ops"


def test_the_block_kernels_can_be_chosen(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("TOOLCHAIN_NATIVE_KERNELS", "blocks")
    status = native.load()
    assert status.kernels is not None and status.path == "block kernels", status.reason
    assert "TOOLCHAIN_NATIVE_KERNELS=blocks" in status.reason and not status.kernels.eval_sse


def test_an_unknown_setting_is_named(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("TOOLCHAIN_NATIVE_KERNELS", "fast")
    status = native.load()
    assert status.kernels is None and "TOOLCHAIN_NATIVE_KERNELS='fast'" in status.reason
