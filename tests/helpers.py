"""Helpers shared by the CLI tests."""

import os
from pathlib import Path

from animrecon.cli import main


def one_line_error(capsys, args, *needles):
    """Run the CLI; expect exit 2 and exactly one stderr line, 'error: ...', holding ``needles``."""
    capsys.readouterr()
    assert main([str(a) for a in args]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), lines
    for n in needles:
        assert n in lines[0]


def project_copy(src, dst, monkeypatch, ignore=None):
    """A copy of the project ``src`` at ``dst``, made the current directory (paths given on
    the command line are the current directory's, as a user in the folder gives them)."""
    import shutil

    shutil.copytree(src, dst, ignore=ignore)
    monkeypatch.chdir(dst)
    return dst


def set_config(root, section: str, **values) -> None:
    """Set ``section.key = value`` in ``root/animrecon.yaml``, keeping its other keys."""
    import yaml

    path = Path(root) / "animrecon.yaml"
    cfg = (yaml.safe_load(path.read_text()) if path.exists() else None) or {}
    cfg.setdefault(section, {}).update(values)
    path.write_text(yaml.safe_dump(cfg))


def imported_copy(src, dst, section: str, values: dict):
    """A copy of a synth project with its true cameras as cameras.h5, masks and frames imported
    (segment-import), and ``values`` set in config ``section`` (over what synth wrote there)."""
    import shutil

    import yaml

    shutil.copytree(src, dst)
    shutil.copy(dst / "truth" / "cameras.h5", dst / "cameras.h5")
    assert main(["-p", str(dst), "segment-import"]) == 0
    cfg = yaml.safe_load((dst / "animrecon.yaml").read_text()) or {}
    cfg[section] = {**cfg.get(section, {}), **values}
    (dst / "animrecon.yaml").write_text(yaml.safe_dump(cfg))
    return dst


def shared_synth(tmp_path_factory, preset: str, *args) -> Path:
    """``animrecon synth PRESET --out .../PRESET ARGS`` made once per test run, by whichever
    pytest-xdist worker asks first (synth is byte-deterministic; the others wait for it), and
    copied into this worker's own temporary folder (a test may write into its copy)."""
    import hashlib
    import shutil

    from filelock import FileLock

    base = tmp_path_factory.getbasetemp()
    root = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base  # the workers' common folder
    made = root / "synth_cache" / hashlib.sha1(repr((preset, args)).encode()).hexdigest()[:12] / preset
    made.parent.mkdir(parents=True, exist_ok=True)
    with FileLock(str(made.parent) + ".lock"):
        if not made.exists():
            part = made.parent / "part" / preset  # the same folder name: it names a pig scene's animal
            shutil.rmtree(part.parent, ignore_errors=True)
            assert main(["synth", preset, "--out", str(part), *map(str, args)]) == 0
            part.rename(made)
    out = tmp_path_factory.mktemp("synth") / preset
    shutil.copytree(made, out)
    return out


def pinhole(K, R, t, size):
    """Cameras without distortion from K (C, 3, 3), R (C, 3, 3), t (C, 3) at image size (W, H)."""
    import torch

    from animrecon.core.cameras import Cameras

    C = len(K)
    return Cameras(K, torch.zeros(C, 5, dtype=K.dtype, device=K.device), R, t, torch.tensor([list(size)] * C),
                   [f"cam{i}" for i in range(C)])
