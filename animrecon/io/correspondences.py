"""Dense pixel-to-vertex correspondences as CSE-style models give them (NPZ, HDF5).

One file holds one camera's maps over T frames, in either form:

- **vertex maps**: ``vertex`` (T, H, W) integer, the template vertex each pixel shows (-1:
  none), with ``confidence`` (T, H, W) in 0..1 (1 where absent);
- **embeddings** (Continuous Surface Embeddings): ``embedding`` (T, H, W, D) or (T, D, H, W)
  per pixel and the template's ``vertex_embedding`` (V, D) (in the same file or another):
  a pixel's vertex is the one with the nearest embedding (Euclidean); ``confidence`` as above.

Pixels outside the object's mask (when given) and those without a vertex are dropped; of the
rest at most ``max_points`` per frame are kept, drawn uniformly. Files are read with
``allow_pickle=False``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from animrecon.errors import AnimreconError
from animrecon.io.arrays import read_arrays


@dataclass
class Correspondences:
    """Per frame, up to P pixels (T, P, 2) (x, y; NaN padding), their template vertices
    (T, P) (-1 padding) and confidences (T, P) (0 padding)."""

    xy: np.ndarray
    vertex: np.ndarray
    confidence: np.ndarray


def _nearest_vertex(emb: np.ndarray, table: np.ndarray, chunk: int = 65536) -> np.ndarray:
    """The row of ``table`` (V, D) nearest each embedding (P, D), in chunks (|a|^2 - 2ab + |b|^2)."""
    import torch

    tb = torch.as_tensor(table, dtype=torch.float32)
    out = np.empty(len(emb), np.int64)
    for s in range(0, len(emb), chunk):
        e = torch.as_tensor(emb[s:s + chunk], dtype=torch.float32)
        out[s:s + chunk] = torch.cdist(e, tb).argmin(1).numpy()
    return out


def read_correspondences(path: Path, image_size: tuple[int, int], n_vertices: int, *,
                         masks: np.ndarray | None = None, vertex_embedding: Path | None = None,
                         max_points: int = 2000, seed: int = 0) -> Correspondences:
    """The correspondences of ``path`` for a camera of ``image_size`` (W, H) and a template of
    ``n_vertices``; ``masks`` (T, H, W) keeps the pixels on the object."""
    arrays = read_arrays(path)
    W, H = image_size
    conf = arrays.get("confidence")
    if "vertex" in arrays:
        maps, kind = np.asarray(arrays["vertex"]), "vertex"
        if maps.ndim != 3 or not np.issubdtype(maps.dtype, np.integer):
            raise AnimreconError(f"{path}: vertex has shape {maps.shape} ({maps.dtype}); expected integer (T, H, W)")
        emb = None
    elif "embedding" in arrays:
        emb, kind = np.asarray(arrays["embedding"]), "embedding"
        table_src = read_arrays(vertex_embedding) if vertex_embedding is not None else arrays
        if "vertex_embedding" not in table_src:
            raise AnimreconError(f"{vertex_embedding or path}: no vertex_embedding (V, D): the template's per-vertex "
                                 "embedding is needed to turn pixel embeddings into vertices")
        table = np.asarray(table_src["vertex_embedding"], dtype=np.float32)
        if emb.ndim != 4:
            raise AnimreconError(f"{path}: embedding has shape {emb.shape}; expected (T, H, W, D) or (T, D, H, W)")
        if emb.shape[-1] != table.shape[-1] and emb.shape[1] == table.shape[-1]:
            emb = emb.transpose(0, 2, 3, 1)
        if table.ndim != 2 or emb.shape[-1] != table.shape[1]:
            raise AnimreconError(f"{path}: embedding has {emb.shape[-1]} channels, vertex_embedding "
                                 f"{table.shape}: expected (V, {emb.shape[-1]})")
        if len(table) != n_vertices:
            raise AnimreconError(f"{vertex_embedding or path}: vertex_embedding has {len(table)} rows, the template "
                                 f"{n_vertices} vertices")
        maps = None
    else:
        raise AnimreconError(f"{path}: neither a vertex map (vertex) nor pixel embeddings (embedding); the file "
                             f"has {', '.join(arrays) or 'nothing'}")
    shape = (maps if maps is not None else emb).shape[:3]
    T = shape[0]
    if shape[1:] != (H, W):
        raise AnimreconError(f"{path}: {kind} maps are {shape[2]}x{shape[1]}, the camera's images {W}x{H}")
    if conf is not None and np.shape(conf) != shape:
        raise AnimreconError(f"{path}: confidence has shape {np.shape(conf)}, {kind} {shape}: expected {shape}")
    if masks is not None and masks.shape != shape:
        raise AnimreconError(f"{path}: {T} frames of {kind} maps, but the masks have {masks.shape[0]}")
    rng = np.random.default_rng(seed)
    xy = np.full((T, max_points, 2), np.nan)
    vert = np.full((T, max_points), -1, np.int64)
    cf = np.zeros((T, max_points))
    for t in range(T):
        on = maps[t] >= 0 if maps is not None else np.isfinite(emb[t]).all(-1)
        if masks is not None:
            on &= masks[t] > 0
        rows, cols = np.nonzero(on)
        if len(rows) > max_points:
            pick = np.sort(rng.choice(len(rows), size=max_points, replace=False))
            rows, cols = rows[pick], cols[pick]
        v = maps[t][rows, cols].astype(np.int64) if maps is not None else _nearest_vertex(emb[t][rows, cols], table)
        if len(v) and v.max() >= n_vertices:
            raise AnimreconError(f"{path}: frame {t}: vertex {int(v.max())}, but the template has {n_vertices} vertices")
        n = len(v)
        xy[t, :n] = np.stack([cols, rows], 1)
        vert[t, :n] = v
        cf[t, :n] = 1.0 if conf is None else np.clip(np.asarray(conf[t], np.float64)[rows, cols], 0, 1)
    return Correspondences(xy, vert, cf)
