from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch

# pytest-xdist's workers are told COLUMNS=80; the tests read tables as a log gets them (120)
os.environ.pop("COLUMNS", None)
if os.environ.get("PYTEST_XDIST_WORKER"):  # `make test` runs one worker per core: a thread each
    torch.set_num_threads(max(1, (os.cpu_count() or 1) // int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))))

from animrecon.io.bundled import model_dir  # noqa: E402

PIG_DIR = Path(os.environ.get("ANIMRECON_PIG") or model_dir("pig"))  # the PIG model shipped with animrecon


@pytest.fixture(scope="session", autouse=True)
def _cache(tmp_path_factory):
    """The shipped models' template artifacts in a cache of the test session's own."""
    os.environ["ANIMRECON_CACHE"] = str(tmp_path_factory.mktemp("cache"))


@pytest.fixture(autouse=True)
def _loud():
    """Each test starts with notes on: a `-q` run before it leaves the console quiet."""
    from animrecon.console import set_quiet

    set_quiet(False)


@pytest.fixture(scope="session")
def pig_dir() -> Path:
    if not (PIG_DIR / "vertices.txt").exists():
        pytest.fail(f"the PIG model is expected at {PIG_DIR}")
    return PIG_DIR


@pytest.fixture(scope="session")
def pig(pig_dir):
    """The PIG template in float64."""
    from animrecon.io.pig import load_pig

    return load_pig(pig_dir)


@pytest.fixture(scope="session")
def pig_h5(pig, tmp_path_factory) -> Path:
    from animrecon.io.template import write_template

    path = tmp_path_factory.mktemp("pig") / "template.h5"
    write_template(path, pig)
    return path


@pytest.fixture
def gen():
    return torch.Generator().manual_seed(0)


def small_tree(dtype=torch.float64):
    """A 5-bone tree with rotated rest frames: root -> a -> b, root -> c -> d."""
    from animrecon.core.rotations import rotvec_to_matrix

    parents = torch.tensor([-1, 0, 1, 0, 3])
    g = torch.Generator().manual_seed(3)
    R = rotvec_to_matrix(torch.randn(5, 3, generator=g, dtype=dtype) * 0.7)
    t = torch.randn(5, 3, generator=g, dtype=dtype)
    A = torch.eye(4, dtype=dtype).repeat(5, 1, 1)
    A[:, :3, :3], A[:, :3, 3] = R, t
    return parents, A
