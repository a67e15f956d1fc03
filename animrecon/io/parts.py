"""Parts of one stage's artifact, each over a range of frames, and their merge.

A stage run with ``--frame-range START:STOP`` (``fit``, ``triangulate-bpst``, ``track-gs``)
writes a *part*: the artifact the stage writes, over the frame numbers START <= f < STOP only,
with the attributes ``frame_range`` [START, STOP] and ``stage``, and the range as the last
line of its config. ``animrecon batch --chunk-frames`` runs overlapping parts side by side and
:func:`assemble` puts them back together: every dataset with a frame axis (``T`` in its
schema's dims) from the part that owns each frame (the overlap of two parts cut at its middle,
so that both ends of every owned row lie ``overlap`` frames from a part's edge), every other
dataset from the first part, and the provenance of each part in the attribute ``parts``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from animrecon.core.sampling import owned_rows
from animrecon.errors import AnimreconError
from animrecon.io.artifact import Artifact, read_artifact

RANGE = "# frame range: "
OUTPUT = {"fit": "fit.h5", "triangulate-bpst": "points3d.h5", "track-gs": "track.h5"}  # each stage's own output
OWN_ATTRS = ("schema", "schema_version", "animrecon_version", "created", "config", "inputs", "stage_key", "units",
             "frame_range", "stage")


def range_line(frame_range: tuple[int, int] | None) -> str:
    """The config line that makes a part's stage key its own ("" for a whole run)."""
    return "" if frame_range is None else f"{RANGE}{frame_range[0]}:{frame_range[1]}\n"


def part_attrs(stage: str, frame_range: tuple[int, int] | None) -> dict:
    """The attributes that mark an artifact as a part of ``stage``'s output ({} for a whole run)."""
    return {} if frame_range is None else {"frame_range": [int(frame_range[0]), int(frame_range[1])], "stage": stage}


def whole_config(text: str) -> str:
    """A part's config text without its frame range: the config of the whole run."""
    return "".join(line for line in text.splitlines(keepends=True) if not line.startswith(RANGE))


@dataclass
class Merged:
    """What :func:`assemble` puts together, ready for ``write_artifact``."""

    schema: str
    stage: str
    data: dict[str, np.ndarray]
    attrs: dict
    config: str
    inputs: dict[str, tuple[Path, str]]  # role -> (path, the SHA-256 the parts recorded)
    units: str
    parts: list[dict]  # provenance: path, frame range, frames owned, stage key, created
    differ: list[str]  # datasets without a frame axis that the parts do not agree on (the first part's kept)

    @property
    def input_paths(self) -> dict[str, Path]:
        return {role: p for role, (p, _) in self.inputs.items()}


def _frame_axis(art: Artifact, name: str) -> int | None:
    spec = art.schema.datasets.get(name)
    dims = list(spec.dims) if spec is not None else []
    return dims.index("T") if "T" in dims else None


def _check_alike(arts: list[Artifact]) -> None:
    first = arts[0]
    for a in arts[1:]:
        if a.schema.name != first.schema.name or a.attrs.get("stage") != first.attrs.get("stage"):
            raise AnimreconError(f"{a.path}: a {a.attrs.get('stage')} part ({a.schema.name}); {first.path.name} "
                                 f"is a {first.attrs.get('stage')} part ({first.schema.name})")
        if whole_config(str(a.attrs.get("config", ""))) != whole_config(str(first.attrs.get("config", ""))):
            raise AnimreconError(f"{a.path}: config differs from {first.path.name}'s: parts of one run share "
                                 "their config (run the part again)")
        mine, theirs = a.inputs, first.inputs
        for role in sorted(set(mine) | set(theirs)):
            if mine.get(role, {}).get("sha256") != theirs.get(role, {}).get("sha256"):
                raise AnimreconError(f"{a.path}: input {role} ({mine.get(role, {}).get('path')}) is not the file "
                                     f"{first.path.name} was made from: run the part again")


def _stack(pieces: list[np.ndarray], axis: int, name: str, where: Path) -> np.ndarray:
    """Pieces joined along ``axis``; other axes that differ (a history's length) padded with NaN."""
    shape = np.max([p.shape for p in pieces], axis=0)
    out = []
    for p in pieces:
        pad = [(0, 0 if i == axis else int(shape[i] - n)) for i, n in enumerate(p.shape)]
        if any(b for _, b in pad):
            if p.dtype.kind != "f":
                raise AnimreconError(f"{where}: dataset '{name}' has shape {p.shape}; the other parts' differ")
            p = np.pad(p, pad, constant_values=np.nan)
        out.append(p)
    return np.concatenate(out, axis=axis)


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    if a.shape != b.shape:
        return False
    if a.dtype.kind == "f" and b.dtype.kind == "f":
        return bool(np.allclose(a, b, rtol=1e-6, atol=1e-9, equal_nan=True))
    return bool(np.array_equal(a, b))


def assemble(paths: list[Path]) -> Merged:
    """The parts ``paths`` (artifacts of one stage over overlapping frame ranges) as one
    artifact over all their frames; a one-line error for a file that is not a part, parts of
    different runs (config, inputs), frames in no part, or a part inside another."""
    if not paths:
        raise AnimreconError("merge: no parts given")
    arts = [read_artifact(p) for p in paths]
    for a in arts:
        if "frame_range" not in a.attrs or "frames" not in a:
            raise AnimreconError(f"{a.path}: not a part (no frame_range attribute): made without --frame-range")
    _check_alike(arts)
    arts.sort(key=lambda a: int(np.asarray(a["frames"])[0]))
    for prev, nxt in zip(arts, arts[1:]):
        (_, stop), (start, _) = prev.json_attr("frame_range"), nxt.json_attr("frame_range")
        if start > stop:
            raise AnimreconError(f"{nxt.path}: frames {stop}:{start} are in no part (its range starts at {start}, "
                                 f"{prev.path.name}'s ends at {stop})")
    numbers = np.unique(np.concatenate([np.asarray(a["frames"], np.int64) for a in arts]))
    spans = []
    for a in arts:
        f = np.asarray(a["frames"], np.int64)
        i = int(np.searchsorted(numbers, f[0]))
        if not np.array_equal(numbers[i:i + len(f)], f):
            raise AnimreconError(f"{a.path}: dataset 'frames' is not a run of the frames the other parts hold")
        spans.append((i, i + len(f)))
    try:
        owned = owned_rows(spans)
    except ValueError as exc:
        raise AnimreconError(f"merge of {arts[0].path.name} ..: frames {exc}".replace("rows", "frame rows")) from None
    data, differ = {}, []
    for name, first in arts[0].data.items():
        axis = _frame_axis(arts[0], name)
        if axis is None:
            data[name] = first
            if not all(name in a and _same(np.asarray(a[name]), np.asarray(first)) for a in arts[1:]):
                differ.append(name)
            continue
        pieces = []
        for a, (i, _), (lo, hi) in zip(arts, spans, owned):
            if name not in a:
                raise AnimreconError(f"{a.path}: dataset '{name}' missing ({arts[0].path.name} has it)")
            pieces.append(np.take(np.asarray(a[name]), np.arange(lo - i, hi - i), axis=axis))
        data[name] = _stack(pieces, axis, name, arts[0].path)
    parts = [{"path": str(a.path), "frame_range": a.json_attr("frame_range"),
              "owned": [int(numbers[lo]), int(numbers[hi - 1]) + 1] if hi > lo else [],
              "stage_key": a.stage_key, "created": str(a.attrs.get("created", ""))} for a, (lo, hi) in zip(arts, owned)]
    first = arts[0]
    attrs = {k: (first.json_attr(k) if isinstance(v, str) and v[:1] in "[{" else v.item() if hasattr(v, "item") else v)
             for k, v in first.attrs.items() if k not in OWN_ATTRS}
    return Merged(first.schema.name, str(first.attrs["stage"]), data, attrs, whole_config(str(first.attrs.get("config", ""))),
                  {role: (Path(rec["path"]), rec.get("sha256", "")) for role, rec in first.inputs.items()}, first.units, parts, differ)


def provenance(attrs: dict) -> list[dict]:
    """The ``parts`` an artifact was merged from ([] for one made in one run)."""
    value = attrs.get("parts")
    return [] if value is None else json.loads(value) if isinstance(value, str) else list(value)
