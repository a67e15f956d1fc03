"""Importer for the PIG skinned model (anl13/PIG_model, ``full_txt_files/`` layout).

Files: vertices.txt (N, 3) metres, faces_vert.txt (F, 3), t_pose_joints.txt (B, 3),
parents.txt (B), skinning_weights.txt and J_regressor.txt as rows ``joint vertex weight``,
sym.txt (N) mirror vertex, body_parts.txt (N) with body_part_defs.txt naming the labels.
Bone frames in the rest pose are axis-aligned (identity rotation) at the joint positions;
keypoints are the joints through the joint regressor; left/right from the joint names in
the model's Jointnames.jpg (right is -y).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from animrecon.errors import AnimreconError
from animrecon.io.registry import TEMPLATE_FORMATS
from animrecon.models.template import Template, sparse_from_coo

FILES = ("vertices.txt", "faces_vert.txt", "t_pose_joints.txt", "parents.txt",
         "skinning_weights.txt", "J_regressor.txt", "sym.txt", "body_parts.txt", "body_part_defs.txt")

# Transcribed from the model's Jointnames.jpg (index order). Duplicated names there
# ("L leg", "R leg") get a 2 on the second.
BONE_NAMES = [
    "hip", "spine1", "spine2", "spine3", "front_hip",
    "RF_hip", "RF_clavicle", "RF_leg", "RF_knee", "RF_foot", "RF_heel", "RF_toe_base", "RF_toe_end",
    "LF_hip", "LF_clavicle", "LF_leg", "LF_knee", "LF_foot", "LF_heel", "LF_toe_base", "LF_toe_end",
    "neck1", "neck2", "head", "R_eye", "L_eye",
    "R_ear", "R_ear1", "R_ear2", "R_ear3", "R_ear4", "L_ear", "L_ear1", "L_ear2", "L_ear3", "L_ear4",
    "jaw", "jaw_end",
    "R_leg", "R_leg2", "R_knee", "R_foot", "R_foot_base", "R_heel", "R_ball_back", "R_toe",
    "tail1", "tail2", "tail3", "tail4", "tail5", "tail6", "tail7", "tail8",
    "L_leg", "L_leg2", "L_knee", "L_foot", "L_foot_base", "L_heel", "L_ball_back", "L_toe",
]


def _is_pig_folder(path: Path) -> bool:
    return path.is_dir() and all((path / f).exists() for f in FILES)


def _load(path: Path, name: str, dtype=float, ncols: int | None = None) -> np.ndarray:
    file = path / name
    if not file.exists():
        raise AnimreconError(f"{file}: missing (needed by the pig-txt format)")
    try:
        arr = np.loadtxt(file, dtype=dtype, ndmin=2 if ncols else 1)
    except ValueError as exc:
        raise AnimreconError(f"{file}: cannot parse: {exc}") from None
    if ncols and arr.shape[1] != ncols:
        raise AnimreconError(f"{file}: expected {ncols} columns, got {arr.shape[1]}")
    return arr


def pair_bones_by_name(names: list[str]) -> list[tuple[int, int]]:
    """(left, right) pairs from names that differ only by an L/R prefix (L_, LF_, l_, left_)."""
    index = {n: i for i, n in enumerate(names)}
    pairs = []
    for i, n in enumerate(names):
        for left, right in (("LF_", "RF_"), ("LB_", "RB_"), ("L_", "R_"), ("l_", "r_"), ("left_", "right_")):
            if n.startswith(left) and right + n[len(left):] in index:
                pairs.append((i, index[right + n[len(left):]]))
                break
    return pairs


def sparse_rows(rows: np.ndarray, n_rows: int, n_cols: int, max_per_col: int, min_weight: float,
                source: Path, transpose: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows ``a b w`` -> COO (r, c, w), pruned and renormalised so each output row sums to 1."""
    a, b, w = rows[:, 0].astype(np.int64), rows[:, 1].astype(np.int64), rows[:, 2]
    if a.min() < 0 or a.max() >= n_rows or b.min() < 0 or b.max() >= n_cols:
        raise AnimreconError(f"{source}: indices outside ({n_rows}, {n_cols})")
    r, c = (b, a) if transpose else (a, b)
    keep = w >= min_weight
    r, c, w = r[keep], c[keep], w[keep]
    # keep the largest max_per_col entries of each output row
    order = np.lexsort((-w, r))
    r, c, w = r[order], c[order], w[order]
    rank = np.arange(len(r)) - np.searchsorted(r, r)
    keep = rank < max_per_col
    r, c, w = r[keep], c[keep], w[keep]
    sums = np.bincount(r, weights=w, minlength=(n_cols if transpose else n_rows))
    if (sums[np.unique(r)] <= 0).any():
        raise AnimreconError(f"{source}: a row has no positive weight")
    return r, c, w / sums[r]


@TEMPLATE_FORMATS.register("pig-txt", "PIG model text files (anl13/PIG_model full_txt_files)", _is_pig_folder)
def load_pig(path: Path, max_influences: int = 16, min_weight: float = 1e-4,
             joint_limit_deg: float = 60.0, color=(0.85, 0.62, 0.58)) -> Template:
    """Read the PIG model folder into a Template (metres)."""
    path = Path(path)
    v = _load(path, "vertices.txt", ncols=3)
    f = _load(path, "faces_vert.txt", dtype=np.int64, ncols=3)
    joints = _load(path, "t_pose_joints.txt", ncols=3)
    parents = _load(path, "parents.txt", dtype=np.int64)
    N, B = len(v), len(joints)
    if len(parents) != B:
        raise AnimreconError(f"{path / 'parents.txt'}: {len(parents)} entries, expected {B} (one per joint)")
    if B != len(BONE_NAMES):
        raise AnimreconError(f"{path / 't_pose_joints.txt'}: {B} joints, expected {len(BONE_NAMES)}")
    sw = sparse_rows(_load(path, "skinning_weights.txt", ncols=3), B, N, max_influences, min_weight,
                     path / "skinning_weights.txt", transpose=True)
    jr = sparse_rows(_load(path, "J_regressor.txt", ncols=3), B, N, N, 0.0,
                     path / "J_regressor.txt", transpose=False)
    if len(np.unique(sw[0])) != N:
        raise AnimreconError(f"{path / 'skinning_weights.txt'}: some vertices have no weight")
    mirror = _load(path, "sym.txt", dtype=np.int64)
    parts = _load(path, "body_parts.txt", dtype=np.int64)
    part_names = (path / "body_part_defs.txt").read_text().split()
    for name, arr in (("sym.txt", mirror), ("body_parts.txt", parts)):
        if len(arr) != N:
            raise AnimreconError(f"{path / name}: {len(arr)} entries, expected {N} (one per vertex)")
    rest = np.tile(np.eye(4), (B, 1, 1))
    rest[:, :3, 3] = joints
    lim = np.deg2rad(joint_limit_deg)
    limits = np.stack([np.full((B, 3), -lim), np.full((B, 3), lim)], axis=-1)
    limits[0] = [[-np.pi, np.pi]] * 3  # the root turns freely
    f64 = lambda x: torch.as_tensor(x, dtype=torch.float64)  # noqa: E731
    return Template(
        vertices=f64(v), faces=torch.as_tensor(f), bone_names=list(BONE_NAMES),
        parents=torch.as_tensor(parents), rest_transforms=f64(rest),
        weights=sparse_from_coo(*sw, (N, B), torch.float64),
        keypoint_names=list(BONE_NAMES), keypoint_map=sparse_from_coo(*jr, (B, N), torch.float64),
        joint_limits=f64(limits), locked_axes=torch.zeros(B, 3, dtype=torch.bool),
        bone_pairs=torch.as_tensor(pair_bones_by_name(BONE_NAMES), dtype=torch.long).reshape(-1, 2),
        mirror=torch.as_tensor(mirror), part_labels=torch.as_tensor(parts), part_names=part_names,
        vertex_colors=f64(np.tile(np.asarray(color, dtype=float), (N, 1))), units="m",
    )


# Surface landmarks of the PIG mesh (vertex indices, rest pose), picked once by rule on the
# rest mesh: nose and poll the most forward / highest HEAD vertex; withers, mid back and tail
# head the highest MAIN_BODY (TAIL) vertex on the midline at front_hip, spine2 and tail1;
# shoulder the most forward front-leg or body vertex at the height between clavicle and leg
# joint; hook (tuber coxae) the most lateral dorsal body vertex 1 cm ahead of the hip; pin
# (tuber ischii) the rearmost lateral body vertex above the hind leg joint; hip joint
# (trochanter) the most lateral vertex within 2 cm of the hind leg joint; hooves the lowest
# vertex of each leg. Left is +y.
PIG_LANDMARKS = {
    "nose": [10897], "poll": [8346], "withers": [8344], "mid_back": [8335], "tail_head": [10801],
    "R_shoulder": [6866], "L_shoulder": [1524], "R_hook": [7678], "L_hook": [2336],
    "R_pin": [7833], "L_pin": [2491], "R_hip_joint": [7705], "L_hip_joint": [2363],
    "R_front_hoof": [10516], "L_front_hoof": [5069], "R_hind_hoof": [9017], "L_hind_hoof": [3625],
}


def pig_measurements():
    """The nine body measurements of the cattle standard, on the PIG (metres), read off the
    neutral-pose mesh with :func:`animrecon.core.measurements.measure_all`; points are PIG
    bones or :data:`PIG_LANDMARKS`. The chest section lies just behind the front legs."""
    from animrecon.core.measurements import MeasureSpec as M

    body = (1,)
    chest = ("front_hip", "spine3")
    return [
        M("withers_height", "height", ("withers",), body),
        M("hip_height", "height", ("R_hook", "L_hook"), body, at=0.5),
        M("chest_depth", "depth", chest, body, at=0.3),
        M("chest_width", "width", chest, body, at=0.3),
        M("heart_girth", "girth", chest, body, at=0.3),
        M("ilium_width", "breadth", ("R_hook", "L_hook")),
        M("hip_joint_width", "breadth", ("R_hip_joint", "L_hip_joint")),
        M("oblique_body_length", "distance", ("R_shoulder", "R_pin")),
        M("hip_length", "length", ("R_hook", "R_pin")),
    ]


def is_pig(template) -> bool:
    """The template is the PIG (its bones), so its built-in landmarks and measurements apply."""
    return list(template.bone_names) == list(BONE_NAMES)


def builtin_landmarks(template) -> dict[str, list[int]]:
    """:data:`PIG_LANDMARKS` for the PIG, none for another template."""
    return dict(PIG_LANDMARKS) if is_pig(template) else {}


def builtin_specs(template) -> list[dict]:
    """:func:`pig_measurements` as config entries for the PIG, none for another template."""
    if not is_pig(template):
        return []
    return [{"name": s.name, "kind": s.kind, "points": list(s.points), "parts": list(s.parts), "at": s.at}
            for s in pig_measurements()]
