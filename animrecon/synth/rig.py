"""Camera rigs: BioMTBee-like multi-view rigs and a Kinect-like depth rig."""

from __future__ import annotations

import numpy as np


def look_at(centre: np.ndarray, target: np.ndarray, up=(0.0, 0.0, 1.0)) -> tuple[np.ndarray, np.ndarray]:
    """World-to-camera (R, t) of a camera at ``centre`` looking at ``target``, image y down."""
    z = target - centre
    z = z / np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-8:  # looking along up: pick any image x
        x = np.cross(z, [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    return R, -R @ centre


def ring_rig(n: int, size: tuple[int, int], rng: np.random.Generator, distance: float = 250.0,
             mm_per_px_full: float = 0.035, full_width: int = 1440, target=(0.0, 0.0, 0.0)) -> dict:
    """``n`` cameras around ``target`` at about ``distance`` (BioMTBee: 250 mm, 25 mm lens on a
    1440x1080 sensor, about 0.035 mm per pixel at the animal), alternating low and high
    elevations, with mild lens distortion. The focal length scales with the image width so
    that the animal fills the same share of every image size."""
    W, H = size
    f = distance / mm_per_px_full * W / full_width
    target = np.asarray(target, dtype=float)
    Ks, dists, Rs, ts = [], [], [], []
    for i in range(n):
        az = 2 * np.pi * i / n + rng.uniform(-0.15, 0.15)
        el = np.deg2rad((25.0 if i % 2 == 0 else 55.0) + rng.uniform(-5, 5))
        d = distance * rng.uniform(0.95, 1.05)
        centre = target + d * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        R, t = look_at(centre, target)
        Ks.append(np.array([[f * rng.uniform(0.98, 1.02), 0, (W - 1) / 2 + rng.uniform(-0.02, 0.02) * W],
                            [0, 0, (H - 1) / 2 + rng.uniform(-0.02, 0.02) * H], [0, 0, 1]]))
        Ks[-1][1, 1] = Ks[-1][0, 0]
        dists.append(np.array([rng.uniform(-0.08, 0.08), rng.uniform(-0.05, 0.05),
                               rng.uniform(-5e-4, 5e-4), rng.uniform(-5e-4, 5e-4), 0.0]))
        Rs.append(R)
        ts.append(t)
    return {"names": [f"cam{i + 1}" for i in range(n)], "image_size": np.tile([W, H], (n, 1)),
            "K": np.stack(Ks), "dist": np.stack(dists), "R": np.stack(Rs), "t": np.stack(ts)}


def orbit(cams: dict, frames: int, deg_per_frame: float, target, follow: np.ndarray | None = None
          ) -> tuple[np.ndarray, np.ndarray]:
    """The rig ``cams`` flown round the vertical (z) axis through ``target``, ``deg_per_frame``
    a frame, each camera still looking the way it looked at the target: world-to-camera R
    (T, C, 3, 3) and t (T, C, 3); frame 0 is the rig as it is. With ``follow`` (T, 3), the
    rig is carried along with that point (from where it is at frame 0), as a camera operator
    keeps a walking animal framed."""
    a = np.radians(deg_per_frame) * np.arange(frames)
    c, s = np.cos(a), np.sin(a)
    Q = np.zeros((frames, 3, 3))
    Q[:, 0, 0], Q[:, 0, 1], Q[:, 1, 0], Q[:, 1, 1], Q[:, 2, 2] = c, -s, s, c, 1.0
    target = np.asarray(target, dtype=float)
    centres = -np.einsum("cji,cj->ci", cams["R"], cams["t"])
    along = np.zeros((frames, 3)) if follow is None else np.asarray(follow, dtype=float) - follow[0]
    moved = np.einsum("fij,cj->fci", Q, centres - target) + target + along[:, None]
    R = np.einsum("cij,fkj->fcik", cams["R"], Q)  # R Q^T
    return R, -np.einsum("fcij,fcj->fci", R, moved)


KINECT_V2 = {"size": (512, 424), "fx": 365.0, "fy": 365.0, "cx": 255.5, "cy": 211.5}


def depth_rig(target: np.ndarray, distance: float = 1.3, height: float = 2.2) -> dict:
    """Three Kinect-v2-like depth cameras (left, right, top) around a passage (metres)."""
    target = np.asarray(target, dtype=float)
    centres = {"left": target + [0.0, distance, 0.35], "right": target + [0.0, -distance, 0.35],
               "top": target + [0.01, 0.0, height]}
    K = np.array([[KINECT_V2["fx"], 0, KINECT_V2["cx"]], [0, KINECT_V2["fy"], KINECT_V2["cy"]], [0, 0, 1]])
    Rs, ts = zip(*(look_at(c, target, up=(1.0, 0, 0) if n == "top" else (0, 0, 1.0)) for n, c in centres.items()))
    n = len(centres)
    return {"names": list(centres), "image_size": np.tile(KINECT_V2["size"], (n, 1)), "K": np.tile(K, (n, 1, 1)),
            "dist": np.zeros((n, 5)), "R": np.stack(Rs), "t": np.stack(ts)}
