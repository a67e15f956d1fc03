"""``animrecon merge PART... --out FILE``: a stage's parts over frame ranges as the one artifact
the stage would have written (:mod:`animrecon.io.parts`).

The merged artifact carries the stage key of the whole run (the parts' config without the
range, the same inputs): the stage itself then finds it up to date, and ``inspect`` lists the
parts it came from. A fit's ``*_masks.h5`` parts are merged beside it; a triangulation writes
its ``.trc``, a track its ``.mot``. ``animrecon batch --chunk-frames`` runs this after the parts.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from animrecon.console import note, wrote
from animrecon.errors import AnimreconError
from animrecon.io.artifact import sha256_file, write_artifact
from animrecon.io.parts import OUTPUT, Merged, assemble
from animrecon.project import Project, writes


def _write(path: Path, m: Merged, key: str) -> None:
    write_artifact(path, m.schema, m.data, units=m.units, config=m.config, inputs=m.input_paths, stage_key=key,
                   compress=True, attrs=m.attrs | {"parts": m.parts})


def _companions(m: Merged, parts: list[Path], out: Path) -> list[tuple[Path, Merged | None]]:
    """The files the stage writes beside its artifact: (path, merged parts or None when it is
    made from the artifact itself)."""
    if m.stage == "fit" and m.schema == "animrecon.fit":
        return [(out.with_name(f"{out.stem}_masks.h5"), assemble([p.with_name(f"{p.stem}_masks.h5") for p in parts]))]
    if m.stage in ("triangulate-bpst", "track-gs"):
        return [(out.with_suffix(".trc" if m.stage == "triangulate-bpst" else ".mot"), None)]
    return []


def _text_file(project: Project, path: Path, m: Merged) -> None:
    """The OpenSim file a triangulation (.trc) or a track (.mot) writes beside its artifact, at
    the frame rate it records (else the stage's configured one)."""
    from animrecon.io.opensim import write_mot, write_trc

    fps = float(m.attrs.get("fps") or project.config("triangulate" if path.suffix == ".trc" else "track_gs").fps)
    names = [str(n.decode() if isinstance(n, bytes) else n) for n in m.data.get("keypoint_names", m.data.get("dof_names"))]
    if path.suffix == ".trc":
        write_trc(path, m.data["keypoints"], names, fps, m.units, m.data["frames"])
    else:
        mask = np.asarray(m.data["tracked"], bool)
        write_mot(path, np.asarray(m.data["q_deg"])[:, mask], [n for n, k in zip(names, mask) if k], fps)


@writes
def run(project: Project, parts: list[Path], out: Path | None = None) -> Path | None:
    """Reads the ``parts``; writes ``out`` (default: the stage's own output name) and its
    companions; None when they are up to date."""
    paths = [project.path(p) for p in parts]
    project.require({f"part {i + 1}": p for i, p in enumerate(paths)})
    m = assemble(paths)
    for role, (p, sha) in m.inputs.items():
        if not p.exists():
            raise AnimreconError(f"{p}: file not found ({role}, an input of the parts)")
        if sha and sha != sha256_file(p):
            raise AnimreconError(f"{p}: changed since the parts were made ({role}); run them again")
    out = project.path(out or OUTPUT.get(m.stage, f"{m.stage}.h5"))
    if out in paths:
        raise AnimreconError(f"{out}: is one of the parts; merge into another file")
    side = _companions(m, paths, out)
    key = project.start_stage(m.stage, m.config, m.input_paths, [out] + [p for p, part in side if part is not None])
    if key is None:
        return None
    _write(out, m, key)
    for path, part in side:
        if part is not None:
            _write(path, part, key)
        else:
            _text_file(project, path, m)
    T = len(m.data["frames"])
    wrote(f"{out}: {T} frames from {len(paths)} parts" + "".join(f", {p.name}" for p, _ in side))
    if m.differ:
        note(f"[yellow]note:[/] the parts differ in {', '.join(m.differ)} (no frame axis): {out.name} holds "
             f"{paths[0].name}'s")
    return out

