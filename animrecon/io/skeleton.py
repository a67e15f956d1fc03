"""Skeleton specs (YAML) for ``animrecon build-template``, and their export from a template.

::

    units: mm
    bones:                       # parents before children; the first is the root
      - name: thorax
        head: [0, 0, 0]          # joint position, scan coordinates (or a keypoint's name)
        tail: [2, 0, 0]          # the bone's far end (weights follow the segment head -> tail)
        frame: [[1,0,0],[0,1,0],[0,0,1]]   # optional: columns = the bone's local x, y, z axes;
                                 # default: x along head -> tail, z as close to world z as it can
        limits_deg: [[-30, 30], [-20, 20], [-10, 10]]   # per local axis (default +-60)
        locked: [false, false, true]                    # axes that may not rotate
        deform: true             # false: a helper bone (an eye, an end) that moves no skin
      - {name: head, parent: thorax, head: [2, 0, 0], tail: [3, 0, 0]}
    pairs: [[L_leg, R_leg]]      # bilateral bone pairs (left, right)
    keypoints:                   # named landmark positions, bound to the nearest surface point
      head_tip: [3.1, 0, 0]
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from animrecon.errors import AnimreconError
from animrecon.io.yamlfile import read_yaml

BONE_KEYS = {"name", "parent", "head", "tail", "frame", "limits_deg", "locked", "deform"}
TOP_KEYS = {"units", "bones", "pairs", "keypoints"}


@dataclass
class SkeletonSpec:
    names: list[str]
    parents: np.ndarray       # (B,) -1 for the root
    heads: np.ndarray         # (B, 3)
    tails: np.ndarray         # (B, 3)
    frames: np.ndarray        # (B, 3, 3) columns = local axes in scan coordinates
    limits: np.ndarray        # (B, 3, 2) radians
    locked: np.ndarray        # (B, 3) bool
    deform: np.ndarray        # (B,) bool: the bone moves skin
    pairs: np.ndarray         # (P, 2) bone indices
    keypoint_names: list[str]
    keypoints: np.ndarray     # (K, 3)
    units: str


def _vec(v, where: str, n: int = 3) -> np.ndarray:
    a = np.asarray(v, float) if isinstance(v, (list, tuple)) else None
    if a is None or a.shape != (n,) or not np.isfinite(a).all():
        raise AnimreconError(f"{where}: expected a list of {n} finite numbers, got {v!r}")
    return a


def default_frame(head: np.ndarray, tail: np.ndarray) -> np.ndarray:
    """x along head -> tail; z the world z made perpendicular (world y when x is vertical)."""
    x = tail - head
    x = x / max(np.linalg.norm(x), 1e-12)
    up = np.array([0, 0, 1.0]) if abs(x[2]) < 0.9 else np.array([0, 1.0, 0])
    z = up - x * (up @ x)
    z /= np.linalg.norm(z)
    return np.stack([x, np.cross(z, x), z], 1)


def read_skeleton(path: Path) -> SkeletonSpec:
    data = read_yaml(path, "skeleton spec")
    if not isinstance(data, dict) or not isinstance(data.get("bones"), list) or not data["bones"]:
        raise AnimreconError(f"{path}: expected a mapping with a non-empty list 'bones'")
    unknown = set(data) - TOP_KEYS
    if unknown:
        raise AnimreconError(f"{path}: unknown key '{sorted(unknown)[0]}' (expected {', '.join(sorted(TOP_KEYS))})")
    kps = data.get("keypoints") or {}
    if not isinstance(kps, dict):
        raise AnimreconError(f"{path}: keypoints: expected a mapping of names to [x, y, z]")
    landmarks = {str(k): _vec(v, f"{path}: keypoints.{k}") for k, v in kps.items()}

    def point(v, where):  # a position, or the name of a keypoint landmark
        if isinstance(v, str):
            if v not in landmarks:
                raise AnimreconError(f"{where}: '{v}' is not one of the keypoints")
            return landmarks[v]
        return _vec(v, where)

    names, parents, heads, tails, frames, limits, locked, deform = [], [], [], [], [], [], [], []
    for i, b in enumerate(data["bones"]):
        where = f"{path}: bones[{i}]"
        if not isinstance(b, dict) or "name" not in b:
            raise AnimreconError(f"{where}: expected a mapping with 'name', 'head' and 'tail'")
        bad = set(b) - BONE_KEYS
        if bad:
            raise AnimreconError(f"{where}: unknown key '{sorted(bad)[0]}' (expected {', '.join(sorted(BONE_KEYS))})")
        name = str(b["name"])
        if name in names:
            raise AnimreconError(f"{where}: bone '{name}' appears twice")
        parent = b.get("parent")
        if parent is None:
            if names:
                raise AnimreconError(f"{where}: bone '{name}' has no parent; only the first bone is the root")
            parents.append(-1)
        elif parent not in names:
            raise AnimreconError(f"{where}.parent: '{parent}' is not a bone listed before '{name}'")
        else:
            parents.append(names.index(parent))
        names.append(name)
        h, t = point(b.get("head"), f"{where}.head"), point(b.get("tail"), f"{where}.tail")
        if np.linalg.norm(t - h) <= 0:
            raise AnimreconError(f"{where}: head and tail of '{name}' coincide")
        heads.append(h)
        tails.append(t)
        if "frame" in b:
            R = np.asarray(b["frame"], float)
            if R.shape != (3, 3) or not np.allclose(R.T @ R, np.eye(3), atol=1e-4) or np.linalg.det(R) < 0:
                raise AnimreconError(f"{where}.frame: expected a 3x3 rotation matrix (columns: local axes)")
            frames.append(R)
        else:
            frames.append(default_frame(h, t))
        lim = np.asarray(b.get("limits_deg", [[-60, 60]] * 3), float)
        if lim.shape != (3, 2) or (lim[:, 0] > lim[:, 1]).any():
            raise AnimreconError(f"{where}.limits_deg: expected 3 [lower, upper] pairs, lower <= upper")
        limits.append(np.deg2rad(lim))
        lk = np.asarray(b.get("locked", [False] * 3), bool)
        if lk.shape != (3,):
            raise AnimreconError(f"{where}.locked: expected 3 booleans")
        locked.append(lk)
        if not isinstance(b.get("deform", True), bool):
            raise AnimreconError(f"{where}.deform: expected true or false")
        deform.append(bool(b.get("deform", True)))
    pairs = []
    for i, pr in enumerate(data.get("pairs") or []):
        if not isinstance(pr, (list, tuple)) or len(pr) != 2 or any(p not in names for p in pr):
            raise AnimreconError(f"{path}: pairs[{i}]: {pr!r} does not name two bones")
        pairs.append([names.index(pr[0]), names.index(pr[1])])
    kp = np.array(list(landmarks.values())).reshape(-1, 3)
    if not any(deform):
        raise AnimreconError(f"{path}: every bone has deform: false; at least one must move the skin")
    return SkeletonSpec(names, np.array(parents), np.array(heads), np.array(tails), np.array(frames),
                        np.array(limits), np.array(locked), np.array(deform),
                        np.array(pairs, dtype=np.int64).reshape(-1, 2),
                        list(landmarks), kp, str(data.get("units", "")))


def spec_from_template(template) -> dict:
    """A skeleton spec (YAML-ready dict) of an existing template: its joints as heads, its
    bind frames, limits, locks, pairs and rest keypoints. A bone's tail lies twice as far from
    its head as the centroid of the vertices it dominates (so the segment spans them); a bone
    that dominates none ends at its children's mean head, or, a leaf, half its parent's
    length onwards."""
    import torch

    A = template.rest_transforms.detach().cpu().double().numpy()
    heads = A[:, :3, 3]
    parents = template.parents.cpu().numpy()
    dominant = template.weights.to_dense().double().cpu().numpy().argmax(1)
    V = template.vertices.detach().double().cpu().numpy()
    kp = template(template.rest_params()).keypoints
    kp = kp.detach().double().cpu().numpy() if isinstance(kp, torch.Tensor) else kp
    bones = []
    for b, name in enumerate(template.bone_names):
        kids = np.flatnonzero(parents == b)
        own = V[dominant == b]
        if len(own) >= 3:  # twice as far as the centroid of the vertices the bone dominates
            tail = heads[b] + 2 * (own.mean(0) - heads[b])
        elif len(kids):
            tail = heads[kids].mean(0)
        elif parents[b] >= 0:  # a leaf that dominates nothing (an eye, a tip): half its parent, onwards
            tail = heads[b] + 0.5 * (heads[b] - heads[parents[b]])
        else:
            tail = heads[b] + A[b, :3, 0] * 1e-3
        if np.linalg.norm(tail - heads[b]) < 1e-9:
            tail = heads[b] + A[b, :3, 0] * 1e-3
        entry = {"name": name, "head": heads[b].round(6).tolist(), "tail": tail.round(6).tolist(),
                 "frame": A[b, :3, :3].round(9).tolist(),
                 "limits_deg": np.rad2deg(template.joint_limits[b].cpu().double().numpy()).round(4).tolist(),
                 "locked": [bool(x) for x in template.locked_axes[b].cpu().numpy()]}
        if len(own) < 3:  # it dominates no skin in the template: a helper bone
            entry["deform"] = False
        if parents[b] >= 0:
            entry = {"name": name, "parent": template.bone_names[parents[b]], **{k: v for k, v in entry.items() if k != "name"}}
        bones.append(entry)
    names = template.bone_names
    return {"units": template.units, "bones": bones,
            "pairs": [[names[a], names[b]] for a, b in template.bone_pairs.cpu().numpy().reshape(-1, 2)],
            "keypoints": {n: kp[i].round(6).tolist() for i, n in enumerate(template.keypoint_names)}}
