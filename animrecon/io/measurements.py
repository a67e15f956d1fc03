"""Body measurements as tables: the ``animrecon.measurements`` artifact or a CSV of manual
measurements.

CSV layout: a header row, the first column naming the subject (any header: ``subject``,
``id``, ``animal`` ...), then one column per measurement in the project's length unit; an
empty cell is a measurement not taken (NaN). Extra text columns named in ``text`` (``pose``)
are kept apart from the values.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from animrecon.errors import AnimreconError
from animrecon.io.artifact import atomic_path, read_artifact


def write_measurements_csv(path: Path, subjects: list[str], names: list[str], values: np.ndarray,
                           text: dict[str, list[str]] | None = None) -> Path:
    """One row per subject: subject, the ``text`` columns, then the values (6 significant digits)."""
    text = text or {}
    lines = [",".join(["subject", *text, *names])]
    for i, s in enumerate(subjects):
        cells = [str(s), *(str(col[i]) for col in text.values())]
        cells += ["" if not np.isfinite(x) else f"{x:.6g}" for x in values[i]]
        lines.append(",".join(cells))
    with atomic_path(Path(path)) as tmp:
        tmp.write_text("\n".join(lines) + "\n")
    return Path(path)


def read_measurements(path: Path, text: tuple[str, ...] = ("pose", "flags")) -> tuple[list[str], list[str], np.ndarray]:
    """(subjects, names, values (A, M)) from a measurements artifact or CSV. In a CSV with a
    ``pose`` column only the ``normalised`` rows are read."""
    path = Path(path)
    if not path.exists():
        raise AnimreconError(f"{path}: file not found")
    if path.suffix.lower() != ".csv":
        art = read_artifact(path, "animrecon.measurements")
        return art.names("subjects"), art.names("names"), art["values"].astype(np.float64)
    with open(path, newline="") as f:
        rows = [r for r in csv.reader(f) if r and any(c.strip() for c in r)]
    if len(rows) < 2 or len(rows[0]) < 2:
        raise AnimreconError(f"{path}: expected a header (subject, measurement names ...) and at least one row")
    header = [c.strip() for c in rows[0]]
    keep = [i for i, h in enumerate(header[1:], 1) if h not in text]
    pose_col = header.index("pose") if "pose" in header else None
    subjects, values = [], []
    for r, row in enumerate(rows[1:], 2):
        if len(row) != len(header):
            raise AnimreconError(f"{path}: row {r} has {len(row)} cells, the header {len(header)}")
        if pose_col is not None and row[pose_col].strip() != "normalised":
            continue
        vals = []
        for i in keep:
            cell = row[i].strip()
            try:
                vals.append(float(cell) if cell else np.nan)
            except ValueError:
                raise AnimreconError(f"{path}: row {r}, column '{header[i]}': expected a number, got {cell!r}") from None
        subjects.append(row[0].strip())
        values.append(vals)
    return subjects, [header[i] for i in keep], np.array(values, dtype=np.float64).reshape(len(subjects), len(keep))
