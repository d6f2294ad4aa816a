"""Session fixtures shared by every stage's tests (see docs/contracts.md).

- `shared_data`: the real sample trials (../shared/data/gtech2023-sample, or $TOOLCHAIN_SHARED_DATA/
  gtech2023-sample), skipped with the reason when absent.
- `paper_table1`: the paper's Table 1 as printed (../shared/data/paper/table1.csv), skipped when absent.
- `quick_twin`: root of a quick synthetic twin, generated once per session under pytest's temp folder.
- `quick_dataset`: that twin loaded with `load_dataset`.
- `quick_build`: `toolchain build-model --quick` on that twin, run once per session; tests read it and
  never write into it (a HIL run takes `--out` elsewhere).
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest


def shared_data_root() -> Path:
    env = os.environ.get("TOOLCHAIN_SHARED_DATA")
    return Path(env) if env else Path(__file__).resolve().parents[2] / "shared" / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    sample = shared_data_root() / "gtech2023-sample"
    if not sample.is_dir():
        pytest.skip(f"real sample files not found at {sample} (set TOOLCHAIN_SHARED_DATA to the shared/data folder)")
    return sample


@pytest.fixture(scope="session")
def paper_table1() -> Path:
    path = shared_data_root() / "paper" / "table1.csv"
    if not path.is_file():
        pytest.skip(f"the paper's Table 1 not found at {path} (set TOOLCHAIN_SHARED_DATA to the shared/data folder)")
    return path


@pytest.fixture(scope="session")
def quick_twin(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from toolchain.data import ensure_twin

    return ensure_twin(cache_dir=tmp_path_factory.mktemp("twin-cache"), quick=True, seed=0)


@pytest.fixture(scope="session")
def quick_dataset(quick_twin: Path):
    from toolchain.data import load_dataset

    return load_dataset(quick_twin)


@pytest.fixture(scope="session")
def quick_build(tmp_path_factory: pytest.TempPathFactory, quick_twin: Path) -> Path:
    from toolchain.cli import main

    out = tmp_path_factory.mktemp("quick-build") / "artifacts"
    assert main(["build-model", "--data", str(quick_twin), "--out", str(out), "--quick"]) == 0
    return out
