"""A procedural bumblebee (Bombus worker, about 16 mm long), in millimetres.

Body frame: x forward (head), y to the bee's left, z up; the thorax is the root. Bones (51):
thorax, head, three abdomen segments, per antenna a scape and four flagellum segments, per
leg coxa, trochanter, femur, tibia, basitarsus and distal tarsus. The surface is nine closed
tubes (body, six legs, two antennae) with skinning weights that blend smoothly along each
tube. Bone frames: x along the bone, y the joint's main hinge axis, z = x cross y; right-side
frames mirror the left ones (``S F D`` with S, D = diag(1, -1, 1)), so a left rotation
(a, b, c) mirrors to (-a, b, -c) on the right.

Joint-limit classes (degrees, per local axis x, y, z; 0 = locked):
ThC thorax-coxa, CTr coxa-trochanter (and the nearly fused trochanter-femur), FTi
femur-tibia, TiB tibia-basitarsus (and basitarsus-tarsus), BE body (neck, petiole,
abdomen), CE cephalic (antennal) joints.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.interpolate import PchipInterpolator

from animrecon.models.template import Template, sparse_from_coo
from animrecon.synth.tubes import make_tube, smooth_partition

LEGS = ("L1", "L2", "L3", "R1", "R2", "R3")
LEG_SEGMENTS = ("coxa", "trochanter", "femur", "tibia", "basitarsus", "tarsus")
ANTENNA_SEGMENTS = ("scape", "flagellum1", "flagellum2", "flagellum3", "flagellum4")
PART_NAMES = ["background", "head", "thorax", "abdomen", "antennae", "legs"]

# (x, y radius, z radius, z centre) along the body, head tip to abdomen tip
BODY_PROFILE = np.array([
    [5.7, 0.05, 0.05, 0.25], [5.5, 0.9, 1.0, 0.25], [4.8, 1.5, 1.6, 0.3], [4.0, 1.4, 1.5, 0.4],
    [3.4, 0.75, 0.75, 0.4], [3.0, 1.6, 1.7, 0.3], [1.5, 2.4, 2.3, 0.2], [0.0, 2.1, 2.0, 0.1],
    [-0.8, 0.8, 0.8, 0.0], [-1.4, 2.2, 2.1, -0.1], [-3.5, 3.0, 2.8, -0.2], [-6.0, 2.8, 2.6, -0.3],
    [-8.5, 1.8, 1.6, -0.4], [-9.8, 0.6, 0.6, -0.5], [-10.1, 0.05, 0.05, -0.5],
])
# body bones and the x of their joints; segments run head tip -> abdomen tip
BODY_BONES = (("head", 3.4), ("thorax", 1.5), ("abdomen1", -0.8), ("abdomen2", -4.0), ("abdomen3", -7.0))

# per leg (left side): base on the thorax, then per segment (length, radius y, radius z, direction)
LEG_GEOMETRY = {
    "1": ((2.7, 0.8, -1.2), [(0.9, 0.40, 0.40, (0.35, 0.25, -1)), (0.5, 0.28, 0.28, (0.5, 0.8, -0.2)),
                             (2.4, 0.30, 0.30, (0.55, 0.85, 0.15)), (2.4, 0.28, 0.28, (0.45, 0.35, -1.0)),
                             (1.3, 0.20, 0.20, (0.55, 0.2, -0.8)), (1.2, 0.12, 0.12, (0.7, 0.1, -0.7))]),
    "2": ((1.4, 1.1, -1.5), [(0.9, 0.40, 0.40, (0.0, 0.35, -1)), (0.5, 0.28, 0.28, (0.0, 1.0, -0.25)),
                             (2.7, 0.30, 0.30, (-0.05, 1.0, 0.3)), (2.9, 0.30, 0.28, (-0.15, 0.45, -1)),
                             (1.5, 0.22, 0.20, (-0.2, 0.3, -0.8)), (1.3, 0.12, 0.12, (-0.3, 0.2, -0.7))]),
    "3": ((0.1, 1.0, -1.3), [(1.0, 0.42, 0.42, (-0.35, 0.3, -1)), (0.6, 0.30, 0.30, (-0.3, 1.0, -0.25)),
                             (3.0, 0.32, 0.32, (-0.55, 0.9, 0.25)), (3.6, 0.45, 0.25, (-0.7, 0.45, -0.9)),
                             (2.0, 0.30, 0.20, (-0.8, 0.2, -0.6)), (1.4, 0.12, 0.12, (-0.85, 0.1, -0.5))]),
}
ANTENNA_BASE = (5.1, 0.55, 1.2)
ANTENNA_GEOMETRY = [(1.3, 0.13, (0.55, 0.3, 0.78)), (0.75, 0.11, (0.8, 0.35, 0.0)), (0.75, 0.1, (0.8, 0.35, -0.15)),
                    (0.75, 0.1, (0.8, 0.3, -0.3)), (0.75, 0.09, (0.75, 0.3, -0.45))]

D = np.deg2rad
LIMIT_CLASSES = {  # (x, y, z) as (lo, hi) in radians; (0, 0) = locked
    "ThC": ((-D(25), D(25)), (-D(40), D(40)), (-D(35), D(35))),
    "CTr": ((0, 0), (-D(50), D(40)), (-D(10), D(10))),
    "TrF": ((0, 0), (-D(8), D(8)), (0, 0)),
    "FTi": ((0, 0), (-D(60), D(80)), (0, 0)),
    "TiB": ((0, 0), (-D(40), D(40)), (-D(15), D(15))),
    "neck": ((-D(25), D(25)), (-D(30), D(30)), (-D(35), D(35))),
    "petiole": ((-D(10), D(10)), (-D(25), D(25)), (-D(15), D(15))),
    "abdomen": ((0, 0), (-D(15), D(15)), (-D(10), D(10))),
    "scape": ((0, 0), (-D(50), D(50)), (-D(50), D(50))),
    "pedicel": ((0, 0), (-D(40), D(40)), (-D(30), D(30))),
    "flagellum": ((0, 0), (-D(15), D(15)), (-D(15), D(15))),
    "free": ((-np.pi, np.pi),) * 3,
}
SEGMENT_CLASS = {"coxa": "ThC", "trochanter": "CTr", "femur": "TrF", "tibia": "FTi", "basitarsus": "TiB",
                 "tarsus": "TiB", "scape": "scape", "flagellum1": "pedicel", "flagellum2": "flagellum",
                 "flagellum3": "flagellum", "flagellum4": "flagellum", "thorax": "free", "head": "neck",
                 "abdomen1": "petiole", "abdomen2": "abdomen", "abdomen3": "abdomen"}
# the class family named in BioMTBee for each limit class
LIMIT_FAMILY = {"ThC": "ThC", "CTr": "CTr", "TrF": "CTr", "FTi": "FTi", "TiB": "TiB", "neck": "BE",
                "petiole": "BE", "abdomen": "BE", "scape": "CE", "pedicel": "CE", "flagellum": "CE", "free": "root"}

COLORS = {"black": (0.07, 0.06, 0.06), "yellow": (0.95, 0.76, 0.16), "white": (0.93, 0.91, 0.86),
          "limb": (0.12, 0.09, 0.07), "stripe": (0.75, 0.62, 0.38)}
S_MIRROR = np.diag([1.0, -1.0, 1.0])


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def _frame(direction: np.ndarray, hinge: np.ndarray) -> np.ndarray:
    x = _unit(direction)
    y = hinge - (hinge @ x) * x
    y = _unit(y)
    return np.stack([x, y, np.cross(x, y)], axis=1)  # columns


def _chain(base, segments, stations_per_segment: int, blend: float):
    """Centreline stations, radii, per-station segment weights, and joints of a limb chain.

    segments: list of (length, radius_y, radius_z, direction)."""
    joints = [np.asarray(base, dtype=float)]
    for length, _, _, direction in segments:
        joints.append(joints[-1] + length * _unit(direction))
    joints = np.array(joints)
    centres, radii, s_of = [], [], []
    arc = np.concatenate([[0], np.cumsum([seg[0] for seg in segments])])
    for j, (length, ry, rz, _) in enumerate(segments):
        nxt = segments[j + 1] if j + 1 < len(segments) else (0, ry * 0.6, rz * 0.6, None)
        for f in np.arange(stations_per_segment) / stations_per_segment:
            centres.append(joints[j] + f * (joints[j + 1] - joints[j]))
            r = np.array([ry, rz]) * (1 - f) + np.array([nxt[1], nxt[2]]) * f if f > 0.5 else np.array([ry, rz])
            radii.append(r)
            s_of.append(arc[j] + f * length)
    centres.append(joints[-1])
    radii.append(np.array(segments[-1][1:3]) * 0.6)
    s_of.append(arc[-1])
    s_of = np.array(s_of)
    weights = smooth_partition(s_of, arc[:-1], blend)
    return np.array(centres), np.array(radii), weights, joints


def build_bee(n_around_body: int = 24, n_around_limb: int = 8) -> Template:
    """The canonical bee template (rest pose, millimetres)."""
    names: list[str] = ["thorax", "head", "abdomen1", "abdomen2", "abdomen3"]
    parents = [-1, 0, 0, 2, 3]
    body_x = {n: x for n, x in BODY_BONES}
    zc = PchipInterpolator(BODY_PROFILE[::-1, 0], BODY_PROFILE[::-1, 3])
    frames = [np.eye(3)] * 5
    origins = [np.array([x, 0.0, float(zc(x))]) for x in (body_x[n] for n in names)]
    for side in ("L", "R"):  # antennae
        for i, seg in enumerate(ANTENNA_SEGMENTS):
            names.append(f"{side}_{seg}")
            parents.append(1 if i == 0 else len(names) - 2)
    for leg in LEGS:
        for i, seg in enumerate(LEG_SEGMENTS):
            names.append(f"{leg}_{seg}")
            parents.append(0 if i == 0 else len(names) - 2)
    B = len(names)
    index = {n: i for i, n in enumerate(names)}
    frames = frames + [None] * (B - 5)
    origins = origins + [None] * (B - 5)

    verts, faces, weights, parts, colors = [], [], [], [], []
    rings: dict[str, np.ndarray] = {}
    offset = 0

    def add(tube, bone_ids, part, color_fn):
        nonlocal offset
        W = np.zeros((len(tube.vertices), B))
        W[:, bone_ids] = tube.weights
        verts.append(tube.vertices)
        faces.append(tube.faces + offset)
        weights.append(W)
        parts.append(np.full(len(tube.vertices), part) if np.isscalar(part) else part)
        colors.append(color_fn(tube))
        start = offset
        offset += len(tube.vertices)
        return start

    # body: one tube along x, bones by x with smooth blends
    xs = np.concatenate([np.linspace(5.7, 5.3, 4), np.linspace(5.2, -9.7, 50), np.linspace(-9.8, -10.1, 4)])
    prof = PchipInterpolator(BODY_PROFILE[::-1, 0], BODY_PROFILE[::-1, 1:], axis=0)(xs)
    centres = np.stack([xs, np.zeros_like(xs), prof[:, 2]], axis=1)
    w_body = smooth_partition(-xs, -np.array([5.7, 3.4, -0.8, -4.0, -7.0]), 0.35)
    body = make_tube(centres, prof[:, [1, 0]], w_body, n_around_body, up=np.array([0, 0, 1.0]), cap=0.3)
    # parts: head / thorax / abdomen by the dominant bone
    dominant = body.weights.argmax(1)
    body_parts = np.array([1, 2, 3, 3, 3])[dominant]

    def body_colors(tube):
        x = tube.vertices[:, 0]
        up = tube.vertices[:, 2] - np.interp(x, BODY_PROFILE[::-1, 0], BODY_PROFILE[::-1, 3])
        c = np.tile(COLORS["black"], (len(x), 1))
        c[(x > 2.1) & (x < 3.2) & (up > -0.8)] = COLORS["yellow"]   # collar
        c[(x < -0.3) & (x > -1.2) & (up > 0)] = COLORS["yellow"]     # scutellum band
        c[(x < -2.7) & (x > -4.6)] = COLORS["yellow"]                # abdominal band (T2)
        c[x < -8.0] = COLORS["white"]                                # tail
        return c

    start = add(body, [index["head"], index["thorax"], index["abdomen1"], index["abdomen2"], index["abdomen3"]],
                body_parts, body_colors)
    n = n_around_body
    k = np.arange(n)
    # ring vertex k sits at angle 2 pi k / n from +z towards +y: its mirror is vertex n - k
    body_mirror = np.concatenate([start + s * n + (n - k) % n for s in range(len(xs))]
                                 + [start + len(xs) * n + np.arange(2)])  # the two apexes map to themselves
    station = {"head_front": 2, "neck": int(np.argmin(abs(xs - 3.4))), "thorax_top": int(np.argmin(abs(xs - 1.5))),
               "petiole": int(np.argmin(abs(xs + 0.8))), "abdomen_tip": len(xs) - 2}
    for key, s in station.items():
        ring = body.rings[s] + start
        rings[key] = ring[:1] if key == "thorax_top" else ring  # the dorsal vertex / ring centre

    def limb_color(tube):  # dark, with a pale stripe down one side: turns about the long axis show
        c = np.tile(COLORS["limb"], (len(tube.vertices), 1))
        n = len(tube.rings[0])
        c[np.concatenate([ring[: max(1, n // 4)] for ring in tube.rings])] = COLORS["stripe"]
        return c

    starts: dict[str, tuple[int, int]] = {}
    chains = [(f"{side}_antenna", [f"{side}_{s}" for s in ANTENNA_SEGMENTS], ANTENNA_BASE,
               [(L, r, r, d) for L, r, d in ANTENNA_GEOMETRY], 4, 0.06, 6) for side in ("L", "R")]
    chains += [(leg, [f"{leg}_{s}" for s in LEG_SEGMENTS], *LEG_GEOMETRY[leg[1]], 3, 0.12, n_around_limb)
               for leg in LEGS]
    for chain, bones, base, segs, per_seg, blend, around in chains:
        right = chain.startswith("R")
        centres, radii, w, joints = _chain(base, segs, per_seg, blend)  # left side
        femur_dir = _unit(segs[min(2, len(segs) - 1)][3])
        hinge = np.cross([0, 0, 1.0], _unit([femur_dir[0], femur_dir[1], 0]))
        tube = make_tube(centres, radii, w, around, up=np.array([0, 0, 1.0]))
        for j, b in enumerate(bones):
            F = _frame(joints[j + 1] - joints[j], hinge)
            frames[index[b]] = S_MIRROR @ F @ S_MIRROR if right else F
            origins[index[b]] = joints[j] @ S_MIRROR if right else joints[j]
        if right:  # the exact mirror of the left tube: same vertex order, flipped winding
            tube.vertices = tube.vertices @ S_MIRROR
            tube.faces = tube.faces[:, [0, 2, 1]]
        start = add(tube, [index[b] for b in bones], 4 if "antenna" in chain else 5, limb_color)
        starts[chain] = (start, len(tube.vertices))
        # keypoints: the ring centre at each joint station and at the tip
        joint_rings = [tube.rings[j * per_seg] + start for j in range(len(bones))]
        if "antenna" in chain:
            rings[f"{chain}_base"], rings[f"{chain}_elbow"] = joint_rings[0], joint_rings[1]
            rings[f"{chain}_tip"] = tube.rings[-1] + start
        else:
            for j, kp in ((1, "CTr"), (3, "FTi"), (4, "TiTa"), (5, "TaTa")):
                rings[f"{chain}_{kp}"] = joint_rings[j]
            rings[f"{chain}_claw"] = tube.rings[-1] + start
    mirror_map = np.arange(offset)
    mirror_map[: len(body_mirror)] = body_mirror
    for chain, (start, count) in starts.items():
        if chain.startswith("L"):
            twin, _ = starts["R" + chain[1:]]
            mirror_map[start:start + count] = twin + np.arange(count)
            mirror_map[twin:twin + count] = start + np.arange(count)

    V = np.vstack(verts)
    W = np.vstack(weights)
    W[W < 1e-4] = 0
    W /= W.sum(1, keepdims=True)
    rest = np.tile(np.eye(4), (B, 1, 1))
    for b in range(B):
        rest[b, :3, :3] = frames[b]
        rest[b, :3, 3] = origins[b]
    limits = np.zeros((B, 3, 2))
    for b, name in enumerate(names):
        seg = name.split("_", 1)[-1]
        lim = np.array(LIMIT_CLASSES[SEGMENT_CLASS[seg]])
        if name.startswith("R"):  # mirrored: x and z flip sign
            lim[[0, 2]] = -lim[[0, 2]][:, ::-1]
        limits[b] = lim
    locked = limits[..., 0] == limits[..., 1]
    pairs = [(index[n], index["R" + n[1:]]) for n in names if n.startswith("L")]
    kp_names = list(rings)
    kp_rows = np.concatenate([np.full(len(r), i) for i, r in enumerate(rings.values())])
    kp_cols = np.concatenate(list(rings.values()))
    kp_vals = np.concatenate([np.full(len(r), 1.0 / len(r)) for r in rings.values()])
    rows, cols = np.nonzero(W)
    f64 = lambda x: torch.as_tensor(np.asarray(x), dtype=torch.float64)  # noqa: E731
    return Template(
        vertices=f64(V), faces=torch.as_tensor(np.vstack(faces)), bone_names=names,
        parents=torch.as_tensor(parents), rest_transforms=f64(rest),
        weights=sparse_from_coo(rows, cols, W[rows, cols], W.shape, torch.float64),
        keypoint_names=kp_names, keypoint_map=sparse_from_coo(kp_rows, kp_cols, kp_vals, (len(kp_names), len(V)), torch.float64),
        joint_limits=f64(limits), locked_axes=torch.as_tensor(locked), bone_pairs=torch.as_tensor(pairs).reshape(-1, 2),
        mirror=torch.as_tensor(mirror_map), part_labels=torch.as_tensor(np.concatenate(parts)),
        part_names=list(PART_NAMES), vertex_colors=f64(np.vstack(colors)), units="mm",
    )
