"""``animrecon batch --chunk-frames N``: one folder's chain as steps, a long recording's
frame-by-frame stages split into overlapping parts that run side by side.

A folder's chain becomes a sequence of steps, each a list of tasks that may run at once: the
stages before a chunked one in one task; the chunked stage (``fit``'s multi-view fit,
``triangulate-bpst``, ``track-gs`` of a template) as one task per part (``--frame-range``, written under ``parts/``; each
part starts afresh, from the keypoint-only warm-up, so none waits for another); then
``animrecon merge`` of the parts into the stage's own output; then the rest. Each part keeps its
own stage key, so a batch run again skips the parts (and the merge) that are done.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from animrecon.core.sampling import chunk_ranges
from animrecon.errors import AnimreconError
from animrecon.io.parts import OUTPUT

# stage -> (its input's options, default input); its output: io.parts.OUTPUT
CHUNKED = {"fit": (("--keypoints", "-k"), "points3d.h5"), "triangulate-bpst": (("--keypoints", "-k"), "keypoints2d.h5"),
           "track-gs": (("--init",), "fit.h5")}
WHOLE = ("--monocular", "--points", "--frame-range", "--max-frames", "--model")  # modes and options that run all at once
OUT = ("--out", "-o")


def chunked(cmd: list[str]) -> bool:
    return cmd[0] in CHUNKED and not set(WHOLE) & set(cmd)


def _option(cmd: list[str], names: tuple[str, ...], default: str) -> str:
    for i, a in enumerate(cmd[:-1]):
        if a in names:
            return cmd[i + 1]
    return next((a.split("=", 1)[1] for a in cmd if a.split("=", 1)[0] in names), default)


def _without(cmd: list[str], names: tuple[str, ...]) -> list[str]:
    out, skip = [], False
    for a in cmd:
        if skip:
            skip = False
        elif a in names:
            skip = True
        elif a.split("=", 1)[0] not in names:
            out.append(a)
    return out


def frame_numbers(path: Path) -> np.ndarray:
    """The frame numbers of an artifact's rows (its ``frames``, else 0 .. T-1 of the first
    dataset with a T axis), read without loading the arrays."""
    import json

    import h5py

    if not path.exists():
        raise AnimreconError(f"{path}: file not found (the input of the stage to split into chunks)")
    try:
        with h5py.File(path, "r") as f:
            if "frames" in f:
                return np.asarray(f["frames"][()], np.int64)
            for name in ("keypoints", "theta"):
                dims = json.loads(f[name].attrs.get("dims", "[]")) if name in f else []
                if "T" in dims:
                    return np.arange(f[name].shape[dims.index("T")])
    except OSError as exc:
        raise AnimreconError(f"{path}: not a readable HDF5 file ({exc})") from None
    raise AnimreconError(f"{path}: holds no frames to split (no 'frames' dataset)")


def parts_of(folder: Path, cmd: list[str], size: int, overlap: int) -> tuple[list[list[str]], list[str] | None]:
    """The part commands of a chunked stage and the merge that follows them; ([cmd], None)
    when the recording fits one chunk."""
    inputs, default_in = CHUNKED[cmd[0]]
    numbers = frame_numbers(folder / _option(cmd, inputs, default_in))
    ranges = chunk_ranges(numbers, size, overlap)
    if len(ranges) == 1:
        return [cmd], None
    out = folder / _option(cmd, OUT, OUTPUT[cmd[0]])
    base = _without(cmd, OUT)
    names = [str(folder / "parts" / f"{out.stem}.{a:06d}-{b:06d}{out.suffix}") for a, b in ranges]
    (folder / "parts").mkdir(parents=True, exist_ok=True)
    return ([[*base, "--frame-range", f"{a}:{b}", "--out", n] for (a, b), n in zip(ranges, names)],
            ["merge", *names, "--out", str(out)])


def _collapse(stage: str, results: list[dict], parts: int) -> dict:
    """The results of a stage's ``parts`` and of their merge (when it ran) as one entry."""
    statuses = [r["status"] for r in results]
    failed = next((r for r in results if r["status"] in ("failed", "lost", "not run")), None)
    status = failed["status"] if failed else "done" if "done" in statuses else "skipped"
    return {"stage": stage, "status": status, "seconds": round(sum(r["seconds"] for r in results), 3),
            "error": failed["error"] if failed else "", "parts": parts}


def steps(folder: Path, commands: list[list[str]], size: int, overlap: int):
    """A generator of a folder's steps: it yields lists of command chains (tasks that may run
    at once) and is sent back each task's stage results; it returns the folder's stage
    results, one entry per command (a chunked stage's parts and merge collapsed into one)."""
    done: list[dict] = []
    i = 0
    while i < len(commands):
        if size and chunked(commands[i]):
            stage = " ".join(commands[i])
            try:
                parts, merge = parts_of(folder, commands[i], size, overlap)
            except (AnimreconError, ValueError) as exc:
                done.append({"stage": stage, "status": "failed", "seconds": 0.0, "error": str(exc)[:300]})
                break
            results = [r for task in (yield [[c] for c in parts]) for r in task]
            if merge is not None and all(r["status"] in ("done", "skipped") for r in results):
                results += (yield [[merge]])[0]
            done.append(_collapse(stage, results, len(parts)) if merge is not None else {**results[0], "stage": stage})
            i += 1
        else:
            j = i
            while j < len(commands) and not (size and chunked(commands[j])):
                j += 1
            done += (yield [commands[i:j]])[0]
            i = j
        if any(r["status"] in ("failed", "lost", "not run") for r in done):
            break
    names = {r["stage"] for r in done}
    return done + [{"stage": " ".join(c), "status": "not run", "seconds": 0.0, "error": ""}
                   for c in commands if " ".join(c) not in names]
