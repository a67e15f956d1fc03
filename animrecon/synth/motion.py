"""Plausible motion inside the joint limits: a tripod gait, antenna sweeps, abdomen pumping,
body translation and turning, and a few bursts of fast limb motion; plus individual shape.

Every joint angle is squashed smoothly into its limits (``mid + half * tanh((x - mid) / half)``),
so trajectories stay smooth and never leave the limits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from animrecon.models.template import Template


@dataclass
class Motion:
    theta: np.ndarray        # (T, B, 3) axis-angle
    rotation: np.ndarray     # (T, 3) global axis-angle (heading)
    translation: np.ndarray  # (T, 3) global translation
    beta: np.ndarray         # (B, 3) per-bone scale of this individual
    scale: np.ndarray        # (3,) body size
    fps: float


def squash_into_limits(theta: np.ndarray, limits: np.ndarray, margin: float = 0.9) -> np.ndarray:
    """Smoothly map angles into ``margin`` of each limit interval; locked axes become 0."""
    lo, hi = limits[..., 0], limits[..., 1]
    mid, half = (lo + hi) / 2, margin * (hi - lo) / 2
    safe = np.where(half > 0, half, 1.0)
    return np.where(half > 0, mid + half * np.tanh((theta - mid) / safe), mid)


def individual_shape(template: Template, rng: np.random.Generator, bone_sd: float = 0.04,
                     size_sd: float = 0.06) -> tuple[np.ndarray, np.ndarray]:
    """Per-bone scales (B, 3), equal on left/right pairs, and an isotropic body size (3,)."""
    B = template.num_bones
    beta = np.clip(1 + bone_sd * rng.standard_normal((B, 3)), 0.85, 1.15)
    for left, right in template.bone_pairs.tolist():
        beta[right] = beta[left]
    size = float(np.clip(1 + size_sd * rng.standard_normal(), 0.85, 1.15))
    return beta, np.full(3, size)


def _yaw(a: np.ndarray) -> np.ndarray:
    return np.stack([np.zeros_like(a), np.zeros_like(a), a], axis=-1)


def bee_motion(template: Template, frames: int, fps: float, rng: np.random.Generator,
               stride_hz: float = 6.0, speed: float = 12.0, bursts: int = 3) -> Motion:
    """Walking bee motion (millimetres, radians) for the template of :mod:`animrecon.synth.bee`."""
    idx = {n: i for i, n in enumerate(template.bone_names)}
    B = template.num_bones
    t = np.arange(frames) / fps
    theta = np.zeros((frames, B, 3))
    tripod = {"L1": 0.0, "R2": 0.0, "L3": 0.0, "R1": np.pi, "L2": np.pi, "R3": np.pi}
    w = 2 * np.pi * stride_hz
    for leg, phase in tripod.items():
        psi = w * t + phase + 0.15 * rng.standard_normal()
        side = 1.0 if leg[0] == "L" else -1.0
        theta[:, idx[f"{leg}_coxa"], 2] = side * 0.35 * np.sin(psi)           # protraction / retraction
        theta[:, idx[f"{leg}_coxa"], 1] = 0.10 * np.cos(psi)
        theta[:, idx[f"{leg}_coxa"], 0] = side * 0.25 * np.sin(psi + 0.9)     # rotation about its long axis
        theta[:, idx[f"{leg}_trochanter"], 1] = -0.35 * np.clip(np.cos(psi), 0, None) ** 2  # lift in swing
        theta[:, idx[f"{leg}_tibia"], 1] = 0.30 * np.sin(psi + 0.6)
        theta[:, idx[f"{leg}_basitarsus"], 1] = 0.20 * np.sin(psi + 1.2)
        theta[:, idx[f"{leg}_tarsus"], 1] = 0.15 * np.sin(psi + 1.6)
    for side, sgn in (("L", 1.0), ("R", -1.0)):  # antenna sweeps
        f = 2 * np.pi * rng.uniform(1.5, 3.0)
        ph = rng.uniform(0, 2 * np.pi)
        theta[:, idx[f"{side}_scape"], 1] = 0.45 * np.sin(f * t + ph)
        theta[:, idx[f"{side}_scape"], 2] = sgn * 0.35 * np.sin(0.7 * f * t + ph + 1.0)
        theta[:, idx[f"{side}_flagellum1"], 1] = 0.3 * np.sin(f * t + ph + 0.8)
    pump = 2 * np.pi * rng.uniform(2.0, 4.0)  # abdomen pumping
    theta[:, idx["abdomen1"], 1] = 0.12 * np.sin(pump * t)
    theta[:, idx["abdomen2"], 1] = 0.10 * np.sin(pump * t - 0.6)
    theta[:, idx["abdomen3"], 1] = 0.08 * np.sin(pump * t - 1.2)
    theta[:, idx["head"], 2] = 0.15 * np.sin(2 * np.pi * 1.3 * t)
    theta[:, idx["thorax"], 0] = 0.03 * np.sin(w * t)  # body roll with the tripods
    theta[:, idx["thorax"], 1] = 0.02 * np.sin(2 * w * t)
    duration = max(t[-1], 1e-9)
    for _ in range(bursts):  # fast limb motion: a leg or an antenna flicks
        centre, width = rng.uniform(0, duration), rng.uniform(0.03, 0.08)
        env = np.exp(-0.5 * ((t - centre) / width) ** 2)
        bone = rng.choice([f"{rng.choice(['L1', 'R1'])}_tibia", f"{rng.choice(['L', 'R'])}_scape",
                           f"{rng.choice(['L2', 'R2', 'L3', 'R3'])}_trochanter"])
        theta[:, idx[bone], 1] += 0.6 * env * np.sin(2 * np.pi * rng.uniform(15, 25) * t)
    theta = squash_into_limits(theta, template.joint_limits.numpy())
    turn = rng.uniform(-1.5, 1.5) * np.sin(2 * np.pi * t / max(2 * duration, 1e-9))  # rad/s, smooth
    heading = np.cumsum(turn) / fps + rng.uniform(-np.pi, np.pi)
    step = speed / fps * np.stack([np.cos(heading), np.sin(heading), np.zeros_like(heading)], 1)
    translation = np.cumsum(step, axis=0)
    translation -= translation.mean(0)  # keep the walk centred on the cameras' target
    translation[:, 2] += 0.15 * np.sin(2 * w * t)  # bobbing
    beta, scale = individual_shape(template, rng)
    return Motion(theta, _yaw(heading), translation, beta, scale, fps)


def pig_motion(template: Template, frames: int, fps: float, rng: np.random.Generator, stride_hz: float = 1.6,
               speed: float = 0.1, radius: float = 0.15) -> Motion:
    """A walking pig (metres, radians) for the PIG template (:func:`animrecon.io.pig.load_pig`):
    a walk with diagonal legs in phase (left fore with right hind), knees and feet following,
    the spine flexing with the stride, the head nodding and turning, tail and ears moving; the
    animal walks round a circle of ``radius`` about the origin at ``speed``, bobbing."""
    idx = {n: i for i, n in enumerate(template.bone_names)}
    t = np.arange(frames) / fps
    theta = np.zeros((frames, template.num_bones, 3))
    w = 2 * np.pi * stride_hz
    legs = {("LF_leg", "LF_knee", "LF_foot"): (0.0, 1.0), ("RF_leg", "RF_knee", "RF_foot"): (np.pi, 1.0),
            ("R_leg", "R_knee", "R_foot"): (0.0, -1.0), ("L_leg", "L_knee", "L_foot"): (np.pi, -1.0)}
    for (hip, knee, foot), (phase, fore) in legs.items():
        psi = w * t + phase + 0.1 * rng.standard_normal()
        theta[:, idx[hip], 1] = 0.35 * np.sin(psi)                              # swing fore and aft
        theta[:, idx[knee], 1] = fore * 0.5 * np.clip(np.cos(psi), 0, None) ** 2  # the knee folds in the swing
        theta[:, idx[foot], 1] = -fore * 0.25 * np.sin(psi + 1.0)
        theta[:, idx[hip], 0] = 0.05 * np.sin(psi + 0.5)
    for k, bone in enumerate(("spine1", "spine2", "spine3")):  # the back flexes sideways with the stride
        theta[:, idx[bone], 2] = 0.04 * np.sin(w * t + 0.4 * k)
    look = 2 * np.pi * rng.uniform(0.2, 0.4)
    theta[:, idx["neck1"], 1] = 0.08 * np.sin(2 * w * t)                        # the head nods with the steps
    theta[:, idx["neck2"], 2] = 0.35 * np.sin(look * t + rng.uniform(0, 2 * np.pi))  # and looks about
    theta[:, idx["jaw"], 1] = 0.1 * np.clip(np.sin(2 * np.pi * 0.7 * t), 0, None)
    wag = 2 * np.pi * rng.uniform(1.0, 2.0)
    for k in range(1, 5):
        theta[:, idx[f"tail{k}"], 2] = 0.3 * np.sin(wag * t - 0.5 * k)
    for side in ("L", "R"):
        theta[:, idx[f"{side}_ear"], 0] = 0.2 * np.sin(2 * np.pi * rng.uniform(0.3, 0.8) * t + rng.uniform(0, 6))
    theta = squash_into_limits(theta, template.joint_limits.numpy())
    heading = rng.uniform(-np.pi, np.pi) + speed / radius * t
    translation = radius * np.stack([np.sin(heading), -np.cos(heading), np.zeros_like(heading)], 1)
    translation[:, 2] += 0.008 * np.sin(2 * w * t)
    beta, scale = individual_shape(template, rng, bone_sd=0.03, size_sd=0.06)
    return Motion(theta, _yaw(heading), translation, beta, scale, fps)
