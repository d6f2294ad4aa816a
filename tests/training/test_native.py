"""The native kernels' build: cached by source, compiler and flags; every way it cannot be says why."""

from __future__ import annotations

from collections.abc import Iterator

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
