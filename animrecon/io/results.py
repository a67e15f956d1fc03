"""A result artifact read as exports draw it: its frames as recorded, the individual's posed
template, the keypoints and their quality (reprojection error, views, score) and the frame rate
it (or an input it was made from) records. Results: template, pose, fit (multi-view, points,
monocular), track (track-gs on a template), points3d and keypoints3d."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from animrecon.core.sampling import parse_range
from animrecon.errors import AnimreconError
from animrecon.io.artifact import Artifact, read_artifact, read_header
from animrecon.io.template import individual, read_template
from animrecon.models.template import PoseParams

POSED = ("animrecon.pose", "animrecon.fit", "animrecon.track")
POINTS = ("animrecon.points3d", "animrecon.keypoints3d")
SCHEMAS = ("animrecon.template",) + POSED + POINTS


@dataclass
class Result:
    """What an export reads off a result, for frames (T,) as recorded."""

    art: Artifact
    frames: np.ndarray
    template: object | None = None  # the individual's template (rest mesh, offsets included), float64
    pose: dict | None = None  # theta (T, B, 3), rotation, translation (T, 3), beta (B, 3), scale (3,)
    names: list | None = None  # keypoint names
    keypoints: np.ndarray | None = None  # (T, K, 3), NaN where missing
    vertices: np.ndarray | None = None  # (T, N, 3) posed
    colors: np.ndarray | None = None

    def take(self, keep: np.ndarray) -> "Result":
        cut = lambda x: None if x is None else x[keep]  # noqa: E731
        pose = None if self.pose is None else {k: (v[keep] if k in ("theta", "rotation", "translation") else v)
                                               for k, v in self.pose.items()}
        return replace(self, frames=self.frames[keep], pose=pose, keypoints=cut(self.keypoints), vertices=cut(self.vertices))


def _template_of(art: Artifact, given: Path | None):
    path = given if given is not None else art.input_path("template")
    if path is None:
        recorded = art.inputs.get("template", {}).get("path")
        raise AnimreconError(f"{art.path}: its template ({recorded or 'not recorded'}) is not there; give it with --template")
    return read_template(path, dtype=torch.float64)


def _posed(art: Artifact, template_path: Path | None) -> Result:
    f64 = lambda x: torch.as_tensor(np.asarray(x), dtype=torch.float64)  # noqa: E731
    if "theta" not in art:
        raise AnimreconError(f"{art.path}: a track of an MJCF model has no template to export; its joint angles are "
                             f"in {art.path.with_suffix('.mot').name} (OpenSim)")
    tmpl = _template_of(art, template_path)
    if art.names("bone_names") != tmpl.bone_names:
        raise AnimreconError(f"{art.path}: bone_names differ from the template's ({len(tmpl.bone_names)} bones); "
                             "give the template it was made with (--template)")
    init = art
    if art.schema.name == "animrecon.track":  # the individual's scales are those of the pose it started from
        recorded = Path(art.inputs.get("init", {}).get("path", ""))
        init = read_artifact(recorded, ("animrecon.pose", "animrecon.fit")) if recorded.is_file() else art
    B = tmpl.num_bones
    pose = {"theta": np.asarray(art["theta"], np.float64), "rotation": np.asarray(art["rotation"], np.float64),
            "translation": np.asarray(art["translation"], np.float64),
            "beta": np.asarray(init.get("beta", np.ones((B, 3))), np.float64), "scale": np.asarray(init.get("scale", np.ones(3)), np.float64)}
    tmpl = individual(tmpl, init)
    if "offsets" in init:
        tmpl = replace(tmpl, vertices=tmpl.vertices + f64(init["offsets"]))
    if "vertices" in art:  # a pose or fit holds its posed geometry
        V, K = np.asarray(art["vertices"], np.float64), np.asarray(art["keypoints"], np.float64)
    else:  # a track holds the angles only: pose the template
        out = tmpl(PoseParams(*(f64(pose[k]) for k in ("theta", "beta", "scale", "rotation", "translation"))))
        V, K = out.vertices.numpy(), out.keypoints.numpy()
    frames = np.asarray(art["frames"] if "frames" in art else np.arange(len(pose["theta"])), np.int64)
    return Result(art, frames, tmpl, pose, list(tmpl.keypoint_names), K, V,
                  np.asarray(init["colors"]) if "colors" in init else None)


def load_result(path: Path, template: Path | None = None) -> Result:
    """The result at ``path`` (any of :data:`SCHEMAS`) as :class:`Result`."""
    schema, _, _ = read_header(path)
    art = read_artifact(path, SCHEMAS if schema in SCHEMAS else None)
    if art.schema.name not in SCHEMAS:
        raise AnimreconError(f"{path}: a {art.schema.name} artifact; export takes a template, pose, fit, track, "
                             "points3d or keypoints3d")
    if art.schema.name == "animrecon.template":
        return Result(art, np.zeros(0, np.int64), read_template(path, dtype=torch.float64))
    if art.schema.name in POSED:
        return _posed(art, template)
    kp = np.asarray(art["keypoints"], np.float64)
    frames = np.asarray(art["frames"] if "frames" in art else np.arange(len(kp)), np.int64)
    return Result(art, frames, names=art.names("keypoint_names"), keypoints=kp)


def select_frames(result: Result, spec: str | None) -> Result:
    """The frames ``spec`` names (``A:B``, frame numbers A <= f < B as recorded; ``A:`` or ``:B``
    open), or all; a range outside the recorded frames is an error."""
    if spec is None or not len(result.frames):
        return result
    lo, hi = int(result.frames.min()), int(result.frames.max())
    try:
        a, b = parse_range(spec, lo, hi + 1)
    except ValueError as exc:
        raise AnimreconError(f"--frames {exc}") from None
    if a < lo or b > hi + 1:
        raise AnimreconError(f"--frames {spec}: outside the frames of {result.art.path.name} ({lo} to {hi})")
    keep = (result.frames >= a) & (result.frames < b)
    if not keep.any():
        raise AnimreconError(f"--frames {spec}: {result.art.path.name} has no frame in that range")
    return result.take(keep)


def recorded_fps(art: Artifact, depth: int = 3) -> float | None:
    """The frame rate the artifact records (``fps``), or the first an input it was made from
    records (``depth`` generations back)."""
    fps = art.attrs.get("fps")
    if fps:
        return float(fps)
    for entry in (art.inputs.values() if depth else ()):
        p = Path(entry.get("path", "")) if isinstance(entry, dict) else Path()
        if p.suffix == ".h5" and p.is_file():
            try:
                _, _, attrs = read_header(p)
                found = float(attrs["fps"]) if attrs.get("fps") else recorded_fps(read_artifact(p), depth - 1)
            except (AnimreconError, OSError, ValueError):
                continue
            if found:
                return found
    return None


def keypoint_quality(r: Result) -> dict:
    """Per keypoint and frame (T, K): ``error`` (reprojection, px), ``ncams`` (views) and ``score``
    (the least 2D confidence among the views that saw it, as anipose scores; from the 2D keypoints
    the points were triangulated from, when they are still there); None where the result has none."""
    a = r.art
    if a.schema.name != "animrecon.points3d":
        conf = a.get("confidence")
        return {"error": None, "ncams": None, "score": None if conf is None else np.asarray(conf)[rows_of(r)]}
    rows = rows_of(r)
    out = {"error": np.asarray(a["reprojection_error"], np.float64)[rows], "ncams": np.asarray(a["views"], np.float64)[rows]}
    out["ncams"] = np.where(out["ncams"] >= 2, out["ncams"], np.nan)
    out["score"] = None
    kp2d = Path(a.inputs.get("keypoints", {}).get("path", ""))
    if kp2d.is_file():
        try:
            k2 = read_artifact(kp2d, "animrecon.keypoints2d")
        except AnimreconError:
            return out
        col = {int(f): i for i, f in enumerate(k2["frames"] if "frames" in k2 else np.arange(k2["keypoints"].shape[1]))}
        if k2.names("keypoint_names") == r.names and all(int(f) in col for f in r.frames):
            idx = [col[int(f)] for f in r.frames]
            seen = np.isfinite(k2["keypoints"][:, idx]).all(-1)
            out["score"] = np.where(seen.any(0), np.where(seen, k2["confidence"][:, idx], np.inf).min(0), np.nan)
    return out


def rows_of(r: Result) -> np.ndarray:
    """Rows of the artifact's own arrays that the result's (selected) frames are."""
    own = np.asarray(r.art["frames"] if "frames" in r.art else np.arange(len(r.art["keypoints"])), np.int64)
    pos = {int(f): i for i, f in enumerate(own)}
    return np.array([pos[int(f)] for f in r.frames], np.int64)
