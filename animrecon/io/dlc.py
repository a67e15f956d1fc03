"""DeepLabCut keypoint files: ``.h5`` with key ``df_with_missing``, a pandas DataFrame whose
columns are a MultiIndex ``scorer / bodyparts / coords`` (coords x, y, likelihood), one row
per frame, as DeepLabCut's ``analyze_videos`` writes them (PyTables "table" format)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from animrecon.io.artifact import atomic_path

DLC_KEY = "df_with_missing"


def dlc_dataframe(xy: np.ndarray, likelihood: np.ndarray, bodyparts: list[str], scorer: str):
    """xy (T, K, 2), likelihood (T, K) -> the DataFrame DeepLabCut writes."""
    import pandas as pd

    T, K, _ = xy.shape
    columns = pd.MultiIndex.from_product([[scorer], list(bodyparts), ["x", "y", "likelihood"]],
                                         names=["scorer", "bodyparts", "coords"])
    data = np.concatenate([xy, likelihood[..., None]], axis=-1).reshape(T, K * 3)
    return pd.DataFrame(data, columns=columns, index=pd.RangeIndex(T))


def write_dlc_h5(path: Path, xy: np.ndarray, likelihood: np.ndarray, bodyparts: list[str], scorer: str) -> Path:
    """Write a DeepLabCut ``.h5`` file atomically."""
    df = dlc_dataframe(xy, likelihood, bodyparts, scorer)
    with atomic_path(Path(path)) as tmp:
        # index=False: no PyTables search index, whose creation time would make files differ
        df.to_hdf(tmp, key=DLC_KEY, mode="w", format="table", index=False)
    return Path(path)


def write_dlc_csv(path: Path, xy: np.ndarray, likelihood: np.ndarray, bodyparts: list[str],
                  scorer: str | None) -> Path:
    """Write a DeepLabCut ``.csv`` atomically: the scorer, bodyparts and coords header rows, or
    (``scorer`` None) without the scorer row, as tables edited by hand often come."""
    T, K, _ = xy.shape
    rows = ([",".join(["scorer"] + [scorer] * 3 * K)] if scorer else []) + [
        ",".join(["bodyparts"] + [b for b in bodyparts for _ in range(3)]),
        ",".join(["coords"] + ["x", "y", "likelihood"] * K)]
    for t in range(T):
        rows.append(",".join([str(t)] + [f"{v:.6g}" for k in range(K) for v in (*xy[t, k], likelihood[t, k])]))
    with atomic_path(Path(path)) as tmp:
        tmp.write_text("\n".join(rows) + "\n")
    return Path(path)
