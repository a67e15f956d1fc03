"""Mesh and point-cloud files (PLY, OBJ, STL, and PCD for clouds) through trimesh/open3d."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from animrecon.errors import ArtifactError
from animrecon.io.artifact import atomic_path

MESH_SUFFIXES = {".ply", ".obj", ".stl", ".off", ".glb"}
CLOUD_SUFFIXES = {".ply", ".pcd", ".xyz", ".pts"}


def write_mesh(path: Path, vertices: np.ndarray, faces: np.ndarray,
               vertex_colors: np.ndarray | None = None) -> Path:
    """Write a triangle mesh atomically; format from the suffix. Colours in 0..1."""
    import trimesh

    path = Path(path)
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise ArtifactError(f"{path}: unsupported mesh format; use one of {sorted(MESH_SUFFIXES)}")
    colors = None if vertex_colors is None else (np.clip(vertex_colors, 0, 1) * 255).astype(np.uint8)
    mesh = trimesh.Trimesh(np.asarray(vertices, dtype=np.float64), np.asarray(faces), process=False,
                           vertex_colors=colors)
    with atomic_path(path) as tmp:
        mesh.export(tmp, file_type=path.suffix.lower().lstrip("."))
    return path


def read_mesh(path: Path):
    """Read a triangle mesh as a ``trimesh.Trimesh`` (vertex order kept)."""
    import trimesh

    path = Path(path)
    if not path.exists():
        raise ArtifactError(f"{path}: file not found")
    try:
        mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types for bad files
        raise ArtifactError(f"{path}: cannot read mesh: {exc}") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.vertices) == 0:
        raise ArtifactError(f"{path}: no triangle mesh found")
    if path.suffix.lower() == ".stl":  # STL stores a triangle soup: weld shared corners
        mesh.merge_vertices()
    return mesh


def write_point_cloud(path: Path, points: np.ndarray, colors: np.ndarray | None = None,
                      normals: np.ndarray | None = None) -> Path:
    """Write a point cloud atomically with open3d (PLY or PCD)."""
    import open3d as o3d

    path = Path(path)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, dtype=np.float64)))
    if colors is not None:
        cloud.colors = o3d.utility.Vector3dVector(np.asarray(colors, dtype=np.float64))
    if normals is not None:
        cloud.normals = o3d.utility.Vector3dVector(np.asarray(normals, dtype=np.float64))
    with atomic_path(path) as tmp:
        tmp_named = tmp.with_suffix(path.suffix)
        if not o3d.io.write_point_cloud(str(tmp_named), cloud):
            raise ArtifactError(f"{path}: open3d could not write the point cloud")
        tmp_named.replace(tmp)
    return path


def read_point_cloud(path: Path):
    """Read a point cloud with open3d; raises ArtifactError when missing or empty."""
    import open3d as o3d

    path = Path(path)
    if not path.exists():
        raise ArtifactError(f"{path}: file not found")
    cloud = o3d.io.read_point_cloud(str(path))
    if len(cloud.points) == 0:
        raise ArtifactError(f"{path}: no points read (unsupported or corrupt file?)")
    return cloud


_PLY_SIZES = {"char": 1, "uchar": 1, "int8": 1, "uint8": 1, "short": 2, "ushort": 2, "int16": 2, "uint16": 2,
              "int": 4, "uint": 4, "int32": 4, "uint32": 4, "float": 4, "float32": 4, "double": 8, "float64": 8}


def _ply_shortfall(fmt: str, elements: list[dict], payload: bytes) -> str:
    """'' when the data after a PLY header can hold what the header declares, else what is
    missing. List properties (faces) count as their length byte plus three entries at least."""
    if fmt == "ascii":
        rows = sum(1 for line in payload.splitlines() if line.strip())
        need = sum(e["count"] for e in elements)
        return f"the file holds {rows} of their {need} rows" if rows < need else ""
    need = 0
    for e in elements:
        size = 0
        for prop in e["properties"]:
            words = prop.split()
            if words[0] == "list" and len(words) >= 3:
                size += _PLY_SIZES.get(words[1], 1) + 3 * _PLY_SIZES.get(words[2], 4)
            else:
                size += _PLY_SIZES.get(words[0], 4)
        need += e["count"] * size
    return f"the file holds {len(payload):,} of at least {need:,} data bytes" if len(payload) < need else ""


def describe_ply(path: Path) -> dict:
    """Elements and properties of a PLY header plus bounds, for ``animrecon inspect``."""
    path = Path(path)
    if not path.exists():
        raise ArtifactError(f"{path}: file not found")
    elements: list[dict] = []
    fmt = ""
    with open(path, "rb") as f:
        if f.readline().strip() != b"ply":
            raise ArtifactError(f"{path}: not a PLY file (no 'ply' magic line)")
        for raw in f:
            line = raw.decode("ascii", "replace").strip()
            if line.startswith("format"):
                fmt = line.split()[1]
            elif line.startswith("element"):
                _, name, count = line.split()
                elements.append({"name": name, "count": int(count), "properties": []})
            elif line.startswith("property") and elements:
                elements[-1]["properties"].append(" ".join(line.split()[1:]))
            elif line == "end_header":
                break
        else:
            raise ArtifactError(f"{path}: PLY header has no end_header (truncated?)")
        payload = f.read()
    short = _ply_shortfall(fmt, elements, payload)
    if short:
        raise ArtifactError(f"{path}: truncated PLY: the header declares "
                            + ", ".join(f"{e['count']} {e['name']}" for e in elements) + f", and {short}")
    info = {"format": fmt, "elements": elements}
    mesh = read_mesh(path) if any(e["name"] == "face" and e["count"] for e in elements) else None
    if mesh is not None:
        info.update(bounds=mesh.bounds.tolist(), watertight=bool(mesh.is_watertight),
                    area=float(mesh.area))
    else:
        cloud = read_point_cloud(path)
        pts = np.asarray(cloud.points)
        info.update(bounds=[pts.min(0).tolist(), pts.max(0).tolist()])
    return info
