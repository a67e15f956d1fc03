"""A multi-view fit's progress on disk (``animrecon.fit_resume``): Stage I's shape and each
finished frame's poses, saved after every batch so that a killed ``fit`` resumes where it
stopped. Plain arrays only: nothing in the file can run code."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from animrecon.fitting.multiview import TERMS, Shape
from animrecon.io.artifact import read_artifact, write_artifact
from animrecon.models.template import Poses


def save_resume(path: Path, state: dict, units: str) -> None:
    """The fit's progress as plain arrays (``animrecon.fit_resume``), renamed into place at
    once: a killed run loses at most the frames since the last save."""
    frames = state["frames"]
    if frames:
        done = {k: torch.cat([getattr(r["poses"], k) for r in frames]).cpu() for k in ("theta", "rotation",
                                                                                          "translation")}
    else:
        B = state["shape"].beta.shape[0]
        done = {"theta": np.zeros((0, B, 3)), "rotation": np.zeros((0, 3)), "translation": np.zeros((0, 3))}
    J = max([len(r["history"]) for r in frames] + [1])
    history = np.full((len(frames), J), np.nan)
    for i, r in enumerate(frames):
        history[i, :len(r["history"])] = r["history"]
    shape, init = state["shape"], state["init"]
    write_artifact(path, "animrecon.fit_resume", {
        "beta": shape.beta.cpu(), "scale": shape.scale.cpu(), "colors": shape.colors.cpu(),
        "init/theta": init.theta.cpu(), "init/rotation": init.rotation.cpu(), "init/translation": init.translation.cpu(),
        "stage1_history": np.asarray(state["stage1_history"] or [np.nan], dtype=np.float64),
        **{f"done/{k}": v for k, v in done.items()},
        "done/terms": np.array([[r["terms"].get(k, np.nan) for k in TERMS] for r in frames]).reshape(-1, len(TERMS)),
        "done/loss": np.array([r["loss"] for r in frames], dtype=np.float64),
        "done/history": history, "done/history_length": np.array([len(r["history"]) for r in frames], dtype=np.int64),
        "done/switch": np.array([r["switch"] for r in frames], dtype=np.int64),
        "done/seconds": np.array([r["seconds"] for r in frames], dtype=np.float64),
    }, units=units, attrs={"resume_key": state["key"], "stage1_switch": int(state["stage1_switch"])}, defer=False)


def load_resume(path: Path, key: str, device, dtype=torch.float64) -> dict | None:
    """The progress saved by :func:`save_resume` for stage ``key``, else None (a damaged or
    foreign file only costs the work it held)."""
    from animrecon.errors import ArtifactError

    if not path.exists():
        return None
    try:
        art = read_artifact(path, "animrecon.fit_resume")
    except ArtifactError:
        return None
    if art.attrs.get("resume_key") != key:
        return None
    t = lambda name: torch.as_tensor(art[name], dtype=dtype, device=device)  # noqa: E731
    poses = Poses(t("done/theta"), t("done/rotation"), t("done/translation"))
    frames = []
    for i in range(len(art["done/loss"])):
        n = int(art["done/history_length"][i])
        frames.append({"poses": poses.frame(i), "loss": float(art["done/loss"][i]),
                       "terms": {k: float(v) for k, v in zip(TERMS, art["done/terms"][i]) if np.isfinite(v)},
                       "history": art["done/history"][i, :n].tolist(), "switch": int(art["done/switch"][i]),
                       "seconds": float(art["done/seconds"][i])})
    history = art["stage1_history"]
    return {"key": key, "frames": frames, "shape": Shape(t("beta"), t("scale"), t("colors")),
            "init": Poses(t("init/theta"), t("init/rotation"), t("init/translation")),
            "stage1_history": [] if np.isnan(history).all() else history.tolist(),
            "stage1_switch": int(art.attrs.get("stage1_switch", 0))}
