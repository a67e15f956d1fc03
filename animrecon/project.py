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

A stage that writes runs under :meth:`Project.writing`: the project's lock (one writer at a
time, ``.animrecon.lock``) and one transaction (its outputs renamed into place together when
it succeeds, none when it fails). The stage's key (a hash of its name, config and the bytes of
its inputs) is recorded last, beside its first output in ``.NAME.stage.json`` with a
fingerprint of every output, so a run killed half-way is redone rather than called up to date.
See docs/reliability.md.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import socket
import sys
import time
from contextlib import contextmanager
from dataclasses import asdict
from pathlib import Path
from typing import Any, Iterator, Mapping

import yaml

from animrecon.config import SECTIONS, build_section, default_config_yaml, former_defaults, read_config_file
from animrecon.errors import AnimreconError, ArtifactError

CONFIG_NAME = "animrecon.yaml"
SUBFOLDERS = ("raw", "meshes", "reports")
LOCK_NAME = ".animrecon.lock"
_HELD: set[str] = set()  # resolved project folders whose lock this process holds
_TOLD: set = set()  # (config file, section) whose former defaults were noted


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` exists on this machine."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process
        return True
    return True


def record_path(output: Path) -> Path:
    """Where a stage records the key of the outputs whose first is ``output``."""
    output = Path(output)
    return output.with_name(f".{output.name}.stage.json")


def writes(run):
    """Decorator of a stage's ``run(project, ...)``: it runs under ``project.writing()``."""

    stage = run.__module__.rpartition(".")[2]

    @functools.wraps(run)
    def wrapped(project: "Project", *args, **kwargs):
        part = kwargs.get("frame_range")  # a part over a frame range: its outputs are its own (Project.lock)
        with project.writing(None if part is None else f"{stage}-{part[0]}-{part[1]}"):
            try:
                return run(project, *args, **kwargs)
            except EOFError as exc:  # a reader met the end of a cut-off file (the CLI would say only "Aborted")
                raise AnimreconError(f"an input file ends early (empty or truncated?): {exc}") from None

    return wrapped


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
                 device: str | None = None, force: bool = False, settings: dict[str, dict] | None = None):
        self.root = Path(root)
        if not self.root.is_dir():
            raise AnimreconError(f"{self.root}: project folder not found (create one with `animrecon init`)")
        if config_file is None and (self.root / CONFIG_NAME).exists():
            config_file = self.root / CONFIG_NAME
        self.config_file = Path(config_file) if config_file is not None else None
        self.file_config = read_config_file(self.config_file) if self.config_file else {}
        for section, values in (settings or {}).items():  # --set SECTION.KEY=VALUE, over the file
            self.file_config[section] = {**self.file_config.get(section, {}), **values}
        self.device_flag = device
        self.force = force

    def config(self, section: str, **overrides: Any):
        """Resolved config section: defaults < config file < ``overrides`` (None = not given)."""
        if section not in SECTIONS:
            raise KeyError(section)
        stale = former_defaults(section, self.file_config.get(section))
        if stale and (self.config_file, section) not in _TOLD:
            from animrecon.console import note

            _TOLD.add((self.config_file, section))
            note(f"{self.config_file.name} sets {', '.join(stale)}: a value animrecon init wrote before it "
                 "was measured from the data; delete the line to use the new default")
        return build_section(section, (str(self.config_file), self.file_config.get(section)),
                             ("command line", overrides))

    def path(self, p: Path | str) -> Path:
        """``p`` relative to the project folder (absolute paths pass through)."""
        p = Path(p)
        return p if p.is_absolute() else self.root / p

    def cameras(self, path: Path, moving: bool = False):
        """Cameras from ``path``: a cameras.h5, or a calibration file read as it is (its unit
        from the file, else ``project.units``). Moving cameras (a pose per frame) are an
        error unless ``moving`` (the stage uses each frame's pose)."""
        from animrecon.io.cameras import load_cameras

        return load_cameras(path, self.config("project").units or None, moving)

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

    # -- one writer at a time, outputs all or none -------------------------------------------
    @contextmanager
    def writing(self, part: str | None = None) -> Iterator[None]:
        """The project's lock and one transaction around a stage (re-entrant: a stage that
        runs another holds the lock once, and the inner stage commits its own outputs);
        ``part``: see :meth:`lock`."""
        from animrecon.io.artifact import transaction

        with self.lock(part), transaction():
            yield

    @contextmanager
    def lock(self, part: str | None = None) -> Iterator[None]:
        """Hold ``.animrecon.lock`` (an flock, so a killed holder's lock is free at once): a
        second writer waits up to ``project.lock_wait_s`` seconds, then fails naming the
        holder. Stale temporaries of dead processes are removed once it is held.

        A ``part`` of a stage (a run over a frame range, whose outputs are its own) holds it
        shared, with ``.animrecon.lock.PART`` alone: the parts of one recording run side by
        side, and a whole stage waits for them (and they for it)."""
        name = str(self.root.resolve())
        if name in _HELD:  # a stage that runs another: the outer one holds it
            yield
            return
        wait = self.config("project").lock_wait_s
        own = self.root / LOCK_NAME
        alone = own.with_name(f"{LOCK_NAME}.{part}")  # the part's own lock
        fd = self._acquire(wait, own, shared=part is not None)
        try:
            mine = self._acquire(wait, alone) if part is not None else None
        except BaseException:
            self._release(fd, own, unlink=False)
            raise
        _HELD.add(name)
        try:
            if part is None:  # no other writer here: what is left of a dead one can go
                from animrecon.io.artifact import remove_stale_temporaries

                remove_stale_temporaries(self.root, pid_alive)
            yield
        finally:
            _HELD.discard(name)
            if mine is not None:
                self._release(mine, alone)
            self._release(fd, own, unlink=part is None)  # a shared holder leaves the file to the others

    def _acquire(self, wait_s: float, path: Path, shared: bool = False) -> int:
        import fcntl

        deadline, said = time.monotonic() + max(wait_s, 0.0), False
        while True:
            try:
                fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as exc:
                raise AnimreconError(f"{self.root}: cannot write in this project folder "
                                     f"({exc.strerror or exc}); animrecon writes its outputs there") from None
            try:
                fcntl.flock(fd, (fcntl.LOCK_SH if shared else fcntl.LOCK_EX) | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = _read_holder(fd)
                os.close(fd)
                if time.monotonic() >= deadline:
                    raise AnimreconError(f"{self.root}: another animrecon is writing this project ({holder}); "
                                         "wait for it to finish, or set project.lock_wait_s to wait longer") from None
                if not said:
                    from animrecon.console import note

                    note(f"waiting for {holder} to finish writing {self.root}")
                    said = True
                time.sleep(0.2)
                continue
            try:  # the holder before may have removed the file we opened: lock the one there now
                same = os.fstat(fd).st_ino == os.stat(path).st_ino
            except FileNotFoundError:
                same = False
            if not same:
                os.close(fd)
                continue
            info = {"pid": os.getpid(), "host": socket.gethostname(), "command": " ".join(sys.argv),
                    "since": time.strftime("%Y-%m-%d %H:%M:%S")}
            os.ftruncate(fd, 0)
            os.write(fd, (json.dumps(info) + "\n").encode())
            return fd

    @staticmethod
    def _release(fd: int, path: Path, unlink: bool = True) -> None:
        try:
            if unlink:
                path.unlink(missing_ok=True)
        finally:
            os.close(fd)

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
        for role, p in paths.items():
            if not Path(p).exists():
                hint = (hints or {}).get(role)
                raise AnimreconError(f"{p}: file not found" + (f" ({hint})" if hint else ""))

    def start_stage(self, stage: str, config_text: str, inputs: Mapping[str, Path],
                    outputs: list[Path], shown: Path | None = None) -> str | None:
        """The stage key to record in the outputs, or None (after saying so) when the outputs
        already record it: the caller then skips the stage.

        Inside :meth:`writing`, the key is recorded once every output is in place, and the
        transaction aborts (nothing written) if an input changed while the stage ran."""
        from animrecon.io.artifact import current_transaction, fingerprint

        key = self.stage_key(stage, config_text, inputs)
        if self.up_to_date(outputs, key):
            from animrecon.console import note

            note(f"{shown or outputs[0]}: up to date (use --force to redo)")
            return None
        tx = current_transaction()
        if tx is None:
            return key
        seen = {role: fingerprint(Path(p)) for role, p in inputs.items()}

        def inputs_unchanged() -> None:
            for role, p in inputs.items():
                if fingerprint(Path(p)) != seen[role]:
                    raise AnimreconError(f"{p}: changed while {stage} ran ({role}); nothing was written, "
                                         "run it again")
            record_path(outputs[0]).unlink(missing_ok=True)  # no claim while outputs are replaced

        def record() -> None:
            from animrecon.io.artifact import atomic_path

            entry = {"stage": stage, "key": key, "outputs": {_rel(o, outputs[0]): _output_print(Path(o)) for o in outputs}}
            with atomic_path(record_path(outputs[0])) as tmp:
                tmp.write_text(json.dumps(entry, indent=1) + "\n")

        tx.before.append(inputs_unchanged)
        tx.after.append(record)
        return key

    def up_to_date(self, outputs: list[Path], key: str) -> bool:
        """True when the stage record beside the first output holds ``key`` and every output
        is still the file it recorded (and not --force)."""
        if self.force:
            return False
        try:
            entry = json.loads(record_path(outputs[0]).read_text())
        except (OSError, ValueError):
            return False
        if not isinstance(entry, dict) or entry.get("key") != key:
            return False
        recorded = entry.get("outputs") or {}
        for out in outputs:
            out, name = Path(out), _rel(out, outputs[0])
            if not out.exists() or name not in recorded:
                return False
            was = recorded[name]
            if _output_print(out, was) != was:
                return False
        return True


def _rel(path: Path, first: Path) -> str:
    return os.path.relpath(Path(path), Path(first).parent)


def _output_print(path: Path, known: dict | None = None) -> dict:
    """An output's size, mtime and SHA-256; the hash is reused from ``known`` while size and
    mtime agree (a copied project is re-hashed once, not redone)."""
    from animrecon.io.artifact import sha256_file

    st = path.stat()
    if known and known.get("size") == st.st_size and known.get("mtime_ns") == st.st_mtime_ns:
        return dict(known)
    print_ = {"size": st.st_size, "mtime_ns": st.st_mtime_ns, "sha256": sha256_file(path)}
    if known and known.get("sha256") == print_["sha256"]:
        return dict(known)  # same bytes, touched or copied
    return print_


def _read_holder(fd: int) -> str:
    try:
        info = json.loads(os.pread(fd, 4096, 0).decode() or "{}")
    except (OSError, ValueError):
        info = {}
    if not info:
        return "another process"
    return f"pid {info.get('pid')} on {info.get('host')}: `{info.get('command')}` since {info.get('since')}"
