"""The project folder: layered configuration, paths, devices and make-like stage skipping.

Layout of a project folder (``animrecon init DIR``)::

    DIR/
      animrecon.yaml     every stage's settings (defaults written, commented)
      raw/               what users bring: DeepLabCut/SLEAP files, videos, masks, CT stacks
      *.h5               artifacts, one per stage output (template.h5, pose.h5, ...)
      *.ply              meshes beside the artifacts (template.ply)
      meshes/            per-frame meshes
      reports/           PNG plots and metrics.json

Relative paths given to a stage are taken relative to the project folder.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict
from pathlib import Path
from typing import Any, Mapping

import yaml

from animrecon.config import SECTIONS, build_section, default_config_yaml, read_config_file
from animrecon.errors import AnimreconError, ArtifactError

CONFIG_NAME = "animrecon.yaml"
SUBFOLDERS = ("raw", "meshes", "reports")


def init_project(folder: Path, force: bool = False, values: dict | None = None) -> Path:
    """Create a project folder with a commented ``animrecon.yaml`` (``values`` replace some
    defaults); never overwrite one unless ``force``."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise AnimreconError(f"{folder}: exists and is not a folder")
    cfg = folder / CONFIG_NAME
    if cfg.exists() and not force:
        raise AnimreconError(f"{cfg}: already exists; pass --force to overwrite it with the defaults")
    folder.mkdir(parents=True, exist_ok=True)
    for sub in SUBFOLDERS:
        (folder / sub).mkdir(exist_ok=True)
    from animrecon.io.artifact import atomic_path

    with atomic_path(cfg) as tmp:
        tmp.write_text(default_config_yaml(values))
    return cfg


class Project:
    """A project folder plus the global options of one command."""

    def __init__(self, root: Path = Path("."), config_file: Path | None = None, *,
                 device: str | None = None, force: bool = False):
        self.root = Path(root)
        if not self.root.is_dir():
            raise AnimreconError(f"{self.root}: project folder not found (create one with `animrecon init`)")
        if config_file is None and (self.root / CONFIG_NAME).exists():
            config_file = self.root / CONFIG_NAME
        self.config_file = Path(config_file) if config_file is not None else None
        self.file_config = read_config_file(self.config_file) if self.config_file else {}
        self.device_flag = device
        self.force = force

    def config(self, section: str, **overrides: Any):
        """Resolved config section: defaults < config file < ``overrides`` (None = not given)."""
        if section not in SECTIONS:
            raise KeyError(section)
        return build_section(section, (str(self.config_file), self.file_config.get(section)),
                             ("command line", overrides))

    def path(self, p: Path | str) -> Path:
        """``p`` relative to the project folder (absolute paths pass through)."""
        p = Path(p)
        return p if p.is_absolute() else self.root / p

    def device(self):
        """The torch device from ``--device`` or ``project.device``; 'cuda' without CUDA errs."""
        import torch

        choice = self.device_flag or self.config("project").device
        if choice == "auto":
            return torch.device("cuda" if torch.cuda.is_available() else "cpu")
        if choice == "cuda" and not torch.cuda.is_available():
            raise AnimreconError("--device cuda: no CUDA device is available (use --device cpu)")
        if choice not in ("cpu", "cuda"):
            raise AnimreconError(f"--device: expected auto, cpu or cuda, got {choice!r}")
        return torch.device(choice)

    # -- make-like skipping -------------------------------------------------------------
    @staticmethod
    def config_text(*sections) -> str:
        """YAML text of resolved config sections (saved in every artifact)."""
        names = {cls: name for name, cls in SECTIONS.items()}
        return yaml.safe_dump({names[type(s)]: asdict(s) for s in sections}, sort_keys=False)

    def stage_key(self, stage: str, config_text: str, inputs: Mapping[str, Path],
                  extra: Mapping[str, Any] | None = None) -> str:
        """Hash of the stage name, its resolved config, its inputs' contents and ``extra``."""
        from animrecon.io.artifact import sha256_file

        for role, p in inputs.items():
            if not Path(p).exists():
                raise ArtifactError(f"{p}: file not found ({role})")
        record = {
            "stage": stage, "config": config_text, "extra": extra or {},
            "inputs": {role: sha256_file(Path(p)) for role, p in sorted(inputs.items())},
        }
        return hashlib.sha256(json.dumps(record, sort_keys=True, default=str).encode()).hexdigest()

    @staticmethod
    def require(paths: Mapping[str, Path], hints: Mapping[str, str] | None = None) -> None:
        """A one-line error for the first of ``paths`` (role -> path) that does not exist,
        with the role's hint (how to make it), if any."""
        from animrecon.errors import AnimreconError

        for role, p in paths.items():
            if not Path(p).exists():
                hint = (hints or {}).get(role)
                raise AnimreconError(f"{p}: file not found" + (f" ({hint})" if hint else ""))

    def start_stage(self, stage: str, config_text: str, inputs: Mapping[str, Path],
                    outputs: list[Path], shown: Path | None = None) -> str | None:
        """The stage key to record in the outputs, or None (after saying so) when the outputs
        already record it: the caller then skips the stage."""
        key = self.stage_key(stage, config_text, inputs)
        if self.up_to_date(outputs, key):
            from animrecon.console import note

            note(f"{shown or outputs[0]}: up to date (use --force to redo)")
            return None
        return key

    def up_to_date(self, outputs: list[Path], key: str) -> bool:
        """True when every output exists and every HDF5 output records ``key`` (and not --force)."""
        if self.force:
            return False
        from animrecon.io.artifact import read_header

        for out in outputs:
            out = Path(out)
            if not out.exists():
                return False
            if out.suffix == ".h5":
                try:
                    _, _, attrs = read_header(out)
                except ArtifactError:
                    return False
                if attrs.get("stage_key") != key:
                    return False
        return True
