"""A human-scale capture as real detectors see it (``animrecon synth human``).

A walking person with bursts of fast limb motion (kicks, punches, waves at 2-4 Hz) and a
bystander, seen by four portrait 1088x1920 cameras 3-5 m away; BODY_25B keypoints in metres.
The detections are as rough as OpenPose's on such video, not the gentle Gaussian of the
other presets:

- heavy-tailed noise (Student-t, 3 degrees of freedom) of 5-20 px by camera and body part,
  plus a slowly wandering bias per track (errors are correlated over frames, as a detector's
  are on smooth video, so track jitter underestimates them);
- left/right swaps of whole limbs for runs of frames;
- long occlusions: a limb missing for 0.5-2.5 s, the person lost in a camera for up to
  1.5 s, keypoints outside the image not detected;
- wrong-person detections: single keypoints snapped to the bystander's, and frames in which
  the bystander is the most confident person (the one an importer picks);
- confidences only loosely tied to the error (a swapped or wrong-person keypoint is confident).

Everything is a function of the random generators passed in.
"""

from __future__ import annotations

import numpy as np

from animrecon.io.keypoints2d import OPENPOSE_BODY25B as NAMES
from animrecon.synth.observe import mirror_index

SEGMENTS = {"thigh": 0.44, "shank": 0.42, "upper_arm": 0.30, "forearm": 0.26}  # metres, for a 1.75 m person
# noise factor by keypoint: faces are sharp, hands and feet blur
PART_NOISE = {"Nose": 0.8, "LEye": 0.7, "REye": 0.7, "LEar": 0.9, "REar": 0.9, "HeadTop": 1.2, "UpperNeck": 1.0,
              "LShoulder": 1.0, "RShoulder": 1.0, "LElbow": 1.2, "RElbow": 1.2, "LWrist": 1.6, "RWrist": 1.6,
              "LHip": 1.3, "RHip": 1.3, "LKnee": 1.2, "RKnee": 1.2, "LAnkle": 1.4, "RAnkle": 1.4, "LBigToe": 1.6,
              "LSmallToe": 1.6, "LHeel": 1.5, "RBigToe": 1.6, "RSmallToe": 1.6, "RHeel": 1.5}
LIMBS = {"arm": ("Shoulder", "Elbow", "Wrist"), "leg": ("Knee", "Ankle", "Heel", "BigToe", "SmallToe")}


def _rot_z(a: np.ndarray) -> np.ndarray:
    c, s, z, o = np.cos(a), np.sin(a), np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)


def _rot_y(a: np.ndarray) -> np.ndarray:
    c, s, z, o = np.cos(a), np.sin(a), np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)], -2)


def _direction(sagittal: np.ndarray, abduction: np.ndarray, side: float) -> np.ndarray:
    """Unit vectors (T, 3) of a limb hanging down, swung forward by ``sagittal`` and out to
    ``side`` (+1 left, -1 right) by ``abduction`` (body frame: x forward, y left, z up)."""
    return np.stack([np.sin(sagittal) * np.cos(abduction), side * np.sin(abduction),
                     -np.cos(sagittal) * np.cos(abduction)], -1)


def _bursts(t: np.ndarray, rng: np.random.Generator, count: int) -> list[tuple[np.ndarray, float]]:
    """``count`` envelopes (T,) of fast-motion bursts (about 1 s each) with their frequency (Hz)."""
    out = []
    for _ in range(count):
        centre, width = rng.uniform(t[0], t[-1] + 1e-9), rng.uniform(0.3, 0.6)
        out.append((np.exp(-0.5 * ((t - centre) / width) ** 2), rng.uniform(2.0, 4.0)))
    return out


def person(frames: int, fps: float, rng: np.random.Generator, *, walk_radius: float = 0.7,
           centre=(0.0, 0.0), speed: float = 0.9, bursts: int = 4) -> np.ndarray:
    """Keypoints (T, 25, 3) in BODY_25B order, metres, z up: a person walking a loop of about
    ``walk_radius`` around ``centre`` (0: on the spot) with ``bursts`` fast kicks, punches or waves."""
    t = np.arange(frames) / fps
    s = rng.uniform(0.92, 1.08)  # body size
    L = {k: v * s for k, v in SEGMENTS.items()}
    # a loop: position and heading along it; standing people still sway and turn a little
    w0 = speed / max(walk_radius, 1e-6) if walk_radius > 0 else 0.0
    phase0 = rng.uniform(0, 2 * np.pi)
    u = w0 * t + phase0
    xy = np.stack([walk_radius * np.cos(u), 0.7 * walk_radius * np.sin(2 * u) / 2 + walk_radius * 0.3 * np.sin(u)], -1)
    xy = xy + np.asarray(centre, dtype=float)
    vel = np.gradient(xy, axis=0) * fps
    heading = np.unwrap(np.arctan2(vel[:, 1], vel[:, 0])) if walk_radius > 0 else \
        rng.uniform(-np.pi, np.pi) + 0.4 * np.sin(2 * np.pi * 0.1 * t)
    walking = float(walk_radius > 0)
    phi = 2 * np.pi * 0.9 * t + rng.uniform(0, 2 * np.pi)  # stride phase
    joints = {}
    sag = {"hip": {}, "knee": {}, "shoulder": {}, "elbow": {}}
    for side, off in (("L", 0.0), ("R", np.pi)):
        p = phi + off
        sag["hip"][side] = walking * 0.42 * np.sin(p) + 0.03
        sag["knee"][side] = 0.1 + walking * 0.6 * np.clip(np.sin(p - 1.2), 0, None) ** 1.5
        sag["shoulder"][side] = -walking * 0.3 * np.sin(p) + 0.05
        sag["elbow"][side] = 0.35 + 0.15 * np.sin(p + 0.5)
    abd = {"hip": 0.04, "shoulder": 0.12}
    sh_abd = {"L": np.full(frames, abd["shoulder"]), "R": np.full(frames, abd["shoulder"])}
    lean = np.full(frames, 0.06)
    for env, f in _bursts(t, rng, bursts):
        side = rng.choice(["L", "R"])
        wave = np.sin(2 * np.pi * f * t)
        kind = rng.choice(["kick", "punch", "wave"])
        if kind == "kick":
            sag["hip"][side] = sag["hip"][side] + 0.7 * env * (1 + wave) / 2
            sag["knee"][side] = sag["knee"][side] + 0.9 * env * (1 - wave) / 2
        elif kind == "punch":
            sag["shoulder"][side] = sag["shoulder"][side] + 1.3 * env * (1 + wave) / 2
            sag["elbow"][side] = sag["elbow"][side] + 1.2 * env * (1 - wave) / 2
            lean = lean + 0.15 * env * wave
        else:
            sh_abd[side] = sh_abd[side] + 1.6 * env * (1 + 0.4 * wave)
            sag["elbow"][side] = sag["elbow"][side] + 0.8 * env * (1 + wave) / 2
    pelvis = np.column_stack([np.zeros(frames), np.zeros(frames), 0.93 * s + walking * 0.025 * np.cos(2 * phi)])
    twist = walking * 0.12 * np.sin(phi)
    R_trunk = _rot_z(twist) @ _rot_y(lean)
    neck = pelvis + R_trunk @ np.array([0.0, 0.0, 0.50 * s])
    joints["UpperNeck"] = neck + R_trunk @ np.array([0.0, 0.0, 0.10 * s])
    R_head = R_trunk @ _rot_z(0.4 * np.sin(2 * np.pi * rng.uniform(0.15, 0.35) * t)) @ _rot_y(-lean)
    for name, v in {"Nose": (0.10, 0.0, 0.07), "LEye": (0.085, 0.033, 0.105), "REye": (0.085, -0.033, 0.105),
                    "LEar": (0.0, 0.075, 0.09), "REar": (0.0, -0.075, 0.09), "HeadTop": (0.0, 0.0, 0.22)}.items():
        joints[name] = joints["UpperNeck"] + R_head @ (np.asarray(v) * s)
    for side, sg in (("L", 1.0), ("R", -1.0)):
        joints[f"{side}Hip"] = pelvis + np.array([0.0, sg * 0.09 * s, 0.0])
        a_hip, k = sag["hip"][side], sag["knee"][side]
        joints[f"{side}Knee"] = joints[f"{side}Hip"] + L["thigh"] * _direction(a_hip, np.full(frames, abd["hip"]), sg)
        joints[f"{side}Ankle"] = joints[f"{side}Knee"] + L["shank"] * _direction(a_hip - k, np.full(frames, abd["hip"]), sg)
        R_foot = _rot_y(-0.5 * np.clip(a_hip - k, -0.6, 0.6))
        for name, v in {"Heel": (-0.05, 0.0, -0.065), "BigToe": (0.16, 0.02, -0.075),
                        "SmallToe": (0.13, 0.065, -0.075)}.items():
            joints[f"{side}{name}"] = joints[f"{side}Ankle"] + R_foot @ (np.array([v[0], sg * v[1], v[2]]) * s)
        joints[f"{side}Shoulder"] = neck + R_trunk @ np.array([0.0, sg * 0.18 * s, -0.02 * s])
        a_sh, e = sag["shoulder"][side], sag["elbow"][side]
        upper = (R_trunk @ _direction(a_sh, sh_abd[side], sg)[..., None])[..., 0]
        fore = (R_trunk @ _direction(a_sh + e, sh_abd[side], sg)[..., None])[..., 0]
        joints[f"{side}Elbow"] = joints[f"{side}Shoulder"] + L["upper_arm"] * upper
        joints[f"{side}Wrist"] = joints[f"{side}Elbow"] + L["forearm"] * fore
    body = np.stack([joints[n] for n in NAMES], 1)  # (T, K, 3) in the body frame
    world = (_rot_z(heading)[:, None] @ body[..., None])[..., 0]
    world[..., :2] += xy[:, None]
    return world


def camera_ring(n: int, rng: np.random.Generator, size=(1088, 1920), distance=(3.0, 5.0)) -> dict:
    """``n`` portrait cameras on tripods (1.1-2.0 m high) around the capture area at
    ``distance`` metres, looking at the centre at 1 m, with mild lens distortion."""
    from animrecon.synth.rig import look_at

    W, H = size
    Ks, dists, Rs, ts = [], [], [], []
    for i in range(n):
        az = np.pi / 4 + 2 * np.pi * i / n + rng.uniform(-0.25, 0.25)
        d = rng.uniform(*distance)
        centre = np.array([d * np.cos(az), d * np.sin(az), rng.uniform(1.1, 2.0)])
        R, tv = look_at(centre, np.array([0.0, 0.0, 1.0]) + rng.uniform(-0.2, 0.2, 3))
        f = 1500.0 * d / 4.0 * rng.uniform(0.95, 1.05)  # the person fills about the same share of each image
        Ks.append(np.array([[f, 0, (W - 1) / 2 + rng.uniform(-10, 10)], [0, f, (H - 1) / 2 + rng.uniform(-10, 10)],
                            [0, 0, 1]]))
        dists.append(np.array([rng.uniform(-0.08, 0.02), rng.uniform(-0.02, 0.05), 0.0, 0.0, 0.0]))
        Rs.append(R)
        ts.append(tv)
    return {"names": [f"cam{i + 1:02d}" for i in range(n)], "image_size": np.tile([W, H], (n, 1)),
            "K": np.stack(Ks), "dist": np.stack(dists), "R": np.stack(Rs), "t": np.stack(ts)}


def project_all(X: np.ndarray, cams: dict) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (C, T, K, 2) of points X (T, K, 3) and whether each is in front of the camera and
    inside its image (C, T, K)."""
    import torch

    from animrecon.core.cameras import project, world_to_camera

    f = lambda a: torch.as_tensor(np.asarray(a), dtype=torch.float64)  # noqa: E731
    P = f(X.reshape(-1, 3))
    uv, ok = [], []
    for c in range(len(cams["names"])):
        K, d, R, t = (f(cams[k][c]) for k in ("K", "dist", "R", "t"))
        p = project(P, K, d, R, t).numpy().reshape(X.shape[:-1] + (2,))
        z = world_to_camera(P, R, t)[:, 2].numpy().reshape(X.shape[:-1])
        W, H = cams["image_size"][c]
        ok.append((z > 0.1) & (p[..., 0] >= 0) & (p[..., 0] < W) & (p[..., 1] >= 0) & (p[..., 1] < H))
        uv.append(p)
    return np.stack(uv), np.stack(ok)


def _episodes(T: int, rng: np.random.Generator, rate_per_frame: float, length: tuple[int, int]) -> np.ndarray:
    """(T,) bool: runs of ``length`` frames starting at ``rate_per_frame``."""
    out = np.zeros(T, dtype=bool)
    for start in np.flatnonzero(rng.random(T) < rate_per_frame):
        out[start:start + rng.integers(length[0], length[1] + 1)] = True
    return out


def detect(uv: np.ndarray, inside: np.ndarray, other_uv: np.ndarray, other_inside: np.ndarray, fps: float,
           rng: np.random.Generator, noise_px=(5.0, 12.0)) -> dict:
    """What a detector reports of the subject (``uv``, ``inside``: (C, T, K, 2), (C, T, K)) with
    a bystander in view (``other_*``). Returns xy and confidence (C, T, K) of the subject's
    detection, the bystander's own detection (xy_other, conf_other), and flags (C, T, K):
    ``swapped``, ``wrong_person``, ``lost`` (the whole person missed), ``occluded``."""
    C, T, K, _ = uv.shape
    part = np.array([PART_NOISE[n] for n in NAMES])
    sigma = rng.uniform(*noise_px, size=C)[:, None] * part[None]  # (C, K) px
    white = rng.standard_t(3, size=(C, T, K, 2))
    drift = np.zeros((C, T, K, 2))  # a wandering bias: AR(1) with a correlation time of 1/3 s
    rho = np.exp(-3.0 / fps)
    step = rng.standard_normal((C, T, K, 2)) * np.sqrt(1 - rho ** 2)
    drift[:, 0] = rng.standard_normal((C, K, 2))
    for t in range(1, T):
        drift[:, t] = rho * drift[:, t - 1] + step[:, t]
    err = sigma[:, None, :, None] * (0.8 * white + 0.6 * drift)
    xy = uv + err
    twins = mirror_index(NAMES)
    index = {n: i for i, n in enumerate(NAMES)}
    swapped = np.zeros((C, T, K), dtype=bool)
    occluded = np.zeros((C, T, K), dtype=bool)
    lost = np.zeros((C, T), dtype=bool)
    for c in range(C):
        for limb, parts in LIMBS.items():
            idx = [index[s + p] for s in "LR" for p in parts]
            swap = _episodes(T, rng, 1.0 / (4 * fps), (2, int(0.3 * fps)))  # a limb pair swapped, about every 4 s
            swapped[c][np.ix_(swap, idx)] = True
            for s in "LR":  # a limb hidden behind the body for 0.5-2.5 s, about every 8 s
                hide = _episodes(T, rng, 1.0 / (8 * fps), (int(0.5 * fps), int(2.5 * fps)))
                occluded[c][np.ix_(hide, [index[s + p] for p in parts])] = True
        lost[c] = _episodes(T, rng, 1.0 / (12 * fps), (int(0.3 * fps), int(1.5 * fps)))
    xy = np.where(swapped[..., None], xy[:, :, twins], xy)
    other_xy = other_uv + sigma[:, None, :, None] * 1.3 * rng.standard_t(3, size=other_uv.shape)
    # single keypoints snapped to the bystander's (1%) and gross outliers anywhere (0.5%)
    wrong = (rng.random((C, T, K)) < 0.01) & other_inside
    xy = np.where(wrong[..., None], other_xy, xy)
    size = np.array([1088.0, 1920.0])
    gross = rng.random((C, T, K)) < 0.005
    xy = np.where(gross[..., None], rng.random((C, T, K, 2)) * size, xy)
    dist = np.linalg.norm(xy - uv, axis=-1) / (3 * sigma[:, None])
    conf = np.clip(0.85 - 0.2 * np.minimum(dist, 2) + 0.08 * rng.standard_normal((C, T, K)), 0.05, 0.98)
    conf = np.where(swapped | wrong, np.clip(conf + 0.1, 0, 0.95), conf)
    conf = np.where(gross, rng.uniform(0.1, 0.6, (C, T, K)), conf)
    seen = inside & ~occluded & ~lost[..., None]
    conf = np.where(seen, conf, 0.0)
    xy = np.where(seen[..., None], xy, np.nan)
    conf_other = np.where(other_inside, np.clip(0.7 + 0.08 * rng.standard_normal((C, T, K)), 0.05, 0.95), 0.0)
    return {"xy": xy, "confidence": conf, "xy_other": np.where(other_inside[..., None], other_xy, np.nan),
            "conf_other": conf_other, "swapped": swapped & seen, "wrong_person": wrong & seen, "lost": lost,
            "occluded": occluded & inside, "sigma_px": sigma}
