"""A closed surface mesh from a scan volume (BioMTBee Sec. 3.1), and mesh clean-up.

Volume ``[z, y, x]`` -> Gaussian denoising -> threshold (Otsu, or a given iso-level; values
above ``max_level``, such as a metal mounting pin, count as outside) -> morphological closing
-> the largest connected component, holes filled -> marching cubes (scikit-image) on the
lightly smoothed component, so that the surface lies between voxels rather than on their
faces -> clean-up (merged vertices, degenerate faces, small islands, consistent outward
winding) -> quadric decimation to a target vertex count (fast-simplification) -> isotropic remeshing
(gpytoolbox) so that triangles are well shaped -> checked closed and manifold.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from animrecon.errors import AnimreconError


@dataclass
class Segmentation:
    mask: np.ndarray      # (Z, Y, X) bool, the animal
    level: float          # the threshold used
    method: str           # "otsu" or "given"
    smoothed: np.ndarray  # the denoised volume the threshold applied to


MIN_SEPARATION = 4.0  # Otsu's two classes, in pooled standard deviations: noise alone gives about 2.7


def segment(data: np.ndarray, level: float = 0.0, max_level: float = 0.0, denoise_sigma: float = 0.5,
            close_voxels: int = 1) -> Segmentation:
    """The animal's voxels: threshold, closing, largest component, holes filled."""
    from scipy import ndimage
    from skimage.filters import threshold_otsu

    smooth = ndimage.gaussian_filter(data.astype(np.float32), denoise_sigma) if denoise_sigma > 0 else data.astype(np.float32)
    method = "given"
    if level <= 0:
        sample = smooth[::2, ::2, ::2] if smooth.size > 8_000_000 else smooth
        sample = sample[sample < max_level] if max_level > 0 else sample
        if sample.size == 0 or float(np.ptp(sample)) <= 1e-6 * max(1.0, float(np.abs(sample).max())):
            value = f"{float(sample.flat[0]):g}" if sample.size else "none"
            raise AnimreconError(f"no contrast: every voxel is about {value} (a blank or saturated scan?)")
        level, method = float(threshold_otsu(sample)), "otsu"
        below, above = sample[sample <= level], sample[sample > level]
        separation = (above.mean() - below.mean()) / np.sqrt((above.var() + below.var()) / 2 + 1e-30)
        if separation < MIN_SEPARATION:
            raise AnimreconError(f"no contrast: the voxels above and below Otsu's threshold {level:g} differ by only "
                                 f"{separation:.1f} standard deviations (a body against its background: over "
                                 f"{MIN_SEPARATION:g}); a blank scan or the wrong file? set build_template.iso_level "
                                 "to segment it anyway")
    fg = smooth > level
    if max_level > 0:  # metal and its blurred rim: everything within 2 voxels of a value above max_level
        fg &= ~ndimage.binary_dilation(smooth >= max_level, iterations=2)
    if close_voxels > 0:
        fg = ndimage.binary_closing(np.pad(fg, close_voxels), iterations=close_voxels)[
            close_voxels:-close_voxels, close_voxels:-close_voxels, close_voxels:-close_voxels]
    lab, n = ndimage.label(fg)
    if n == 0:
        raise AnimreconError(f"nothing in the volume is above the threshold {level:g} (set build_template.iso_level)")
    sizes = np.bincount(lab.ravel())
    sizes[0] = 0
    mask = ndimage.binary_fill_holes(lab == sizes.argmax())
    return Segmentation(mask, float(level), method, smooth)


def marching_cubes(mask: np.ndarray, spacing: np.ndarray, origin: np.ndarray, smooth: float = 1.0
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (N, 3) world x, y, z and faces (F, 3), counter-clockwise seen from outside, of
    the 0.5 level of the mask smoothed by a Gaussian of ``smooth`` voxels."""
    from scipy import ndimage
    from skimage import measure

    field = np.pad(mask.astype(np.float32), 2)
    if smooth > 0:
        field = ndimage.gaussian_filter(field, smooth)
    verts, faces, _, _ = measure.marching_cubes(field, 0.5, spacing=tuple(spacing[::-1]))
    xyz = verts[:, ::-1] - 2 * spacing + origin  # (z, y, x) from the padded corner -> world x, y, z
    return xyz, faces[:, ::-1].astype(np.int64)  # marching cubes winds inward in (z, y, x): flip


def clean(vertices: np.ndarray, faces: np.ndarray, min_island: float = 0.01):
    """A trimesh of the components holding at least ``min_island`` of the faces each (specks
    dropped), degenerate and duplicate faces removed, normals outward."""
    import trimesh

    m = trimesh.Trimesh(vertices, faces, process=True)
    m.update_faces(m.nondegenerate_faces())
    m.update_faces(m.unique_faces())
    m.remove_unreferenced_vertices()
    parts = m.split(only_watertight=False)
    if len(parts) > 1:  # a model made of several closed parts (a bee's antennae, legs) keeps them all
        kept = [p for p in parts if len(p.faces) >= min_island * len(m.faces)]
        m = trimesh.util.concatenate(kept) if len(kept) > 1 else max(parts, key=lambda p: len(p.faces))
    return outward(m)


def outward(m):
    """``m`` consistently wound (each face flipped where open3d's ``orient_triangles`` flips it;
    trimesh's ``fix_winding`` does the same walking the faces in Python, 30 times slower) and
    outward (trimesh's ``fix_inversion``)."""
    import open3d as o3d
    import trimesh

    if not m.is_winding_consistent:
        F = np.asarray(m.faces, np.int64)
        legacy = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(np.asarray(m.vertices, np.float64)),
                                           o3d.utility.Vector3iVector(F.astype(np.int32)))
        if legacy.orient_triangles():
            G = np.asarray(legacy.triangles, np.int64)  # each face, rotated and maybe flipped
            k = (G == F[:, :1]).argmax(1)  # where the face's first vertex went
            same = G[np.arange(len(F)), (k + 1) % 3] == F[:, 1]
            m.faces = np.where(same[:, None], F, F[:, ::-1])
        else:  # not orientable as one manifold: trimesh does what it can, and check_closed says so
            trimesh.repair.fix_winding(m)
    trimesh.repair.fix_inversion(m)
    return m


def simplify(mesh, target_vertices: int):
    """Quadric decimation (fast-simplification) to about ``target_vertices``; cleaned again."""
    import fast_simplification

    if target_vertices <= 0 or len(mesh.vertices) <= target_vertices:
        return mesh
    reduction = 1 - target_vertices / len(mesh.vertices)
    v, f = fast_simplification.simplify(np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64),
                                        target_reduction=reduction)
    return clean(v, f)


def fill_holes(mesh):
    """Holes closed by open3d (its tensor mesh's ``fill_holes``; no vertex is added), then the
    winding made consistent and outward (trimesh)."""
    import open3d as o3d
    import trimesh

    V = np.asarray(mesh.vertices, np.float64)
    faces = np.asarray(mesh.faces, np.int64)
    if open_edges(mesh):  # open3d returns garbage on closed meshes
        t = o3d.t.geometry.TriangleMesh(o3d.core.Tensor(V), o3d.core.Tensor(faces))
        faces = t.fill_holes(hole_size=1e12).triangle.indices.numpy()  # the same vertices, more faces
        if len(faces) == 0 or faces.min() < 0 or faces.max() >= len(V):
            raise AnimreconError("filling the mesh's holes failed (open3d returned invalid triangles); close the "
                                 "holes in a mesh editor (e.g. MeshLab's Close Holes) and build again")
    return outward(trimesh.Trimesh(V, faces, process=False))


def open_edges(mesh) -> int:
    """How many edges border one face only (0: watertight)."""
    import trimesh

    return len(trimesh.grouping.group_rows(mesh.edges_sorted, require_count=1))


def check_closed(mesh, source: str) -> None:
    """Watertight (every edge shared by two faces), consistently wound and outward."""
    edges = open_edges(mesh)
    if edges or not mesh.is_watertight:
        raise AnimreconError(f"{source}: the surface is not watertight ({edges} open edges); raise "
                             "build_template.close_voxels (volumes), set build_template.fill_holes (meshes), "
                             "or repair the mesh")
    if not mesh.is_winding_consistent:
        raise AnimreconError(f"{source}: the surface's faces are not consistently wound (non-manifold)")
    if mesh.volume <= 0:
        raise AnimreconError(f"{source}: the surface is inside out (negative volume)")


def closest_points(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """For points (P, 3): the nearest surface points (P, 3), their distances (P,), triangles
    (P,) and barycentrics (P, 3) in those triangles (open3d's ray-casting scene)."""
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.asarray(vertices, np.float32)), o3d.core.Tensor(np.asarray(faces, np.uint32)))
    q = o3d.core.Tensor(np.asarray(points, np.float32).reshape(-1, 3))
    res = scene.compute_closest_points(q)
    tri = res["primitive_ids"].numpy().astype(np.int64)
    uv = res["primitive_uvs"].numpy().astype(np.float64)
    bary = np.stack([1 - uv[:, 0] - uv[:, 1], uv[:, 0], uv[:, 1]], -1)
    near = np.einsum("pk,pkd->pd", bary, np.asarray(vertices, np.float64)[np.asarray(faces)[tri]])
    return near, np.linalg.norm(near - np.asarray(points, np.float64).reshape(-1, 3), axis=1), tri, bary


def thickness(mesh) -> np.ndarray:
    """Each vertex's distance through the body along its inward normal (open3d rays)."""
    import open3d as o3d

    V = np.asarray(mesh.vertices, np.float64)
    N = np.asarray(mesh.vertex_normals, np.float64)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(V.astype(np.float32)), o3d.core.Tensor(np.asarray(mesh.faces, np.uint32)))
    span = float(np.linalg.norm(V.max(0) - V.min(0)))
    rays = np.hstack([V - 1e-5 * span * N, -N]).astype(np.float32)
    return scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy().astype(np.float64)


def remesh(mesh, iterations: int = 10, target_vertices: int = 0):
    """Isotropic remeshing (Botsch & Kobbelt, gpytoolbox's ``remesh_botsch``), projected back
    onto the mesh, at the edge length that gives about ``target_vertices`` (equilateral
    triangles, two per vertex; 0: as many as now). Vertices where the body is thinner than two
    edge lengths (antennae, claws) are kept as they are, so thin parts survive; cleaned again."""
    import gpytoolbox

    if iterations <= 0:
        return mesh
    n = target_vertices or len(mesh.vertices)
    h = float(np.sqrt(2 * mesh.area / (np.sqrt(3) * n)))
    keep = np.flatnonzero(thickness(mesh) < 2 * h).astype(np.int32)
    v, f = gpytoolbox.remesh_botsch(np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int32),
                                    i=iterations, h=h, project=True, feature=keep)
    return clean(v, f)


def min_angles(mesh) -> np.ndarray:
    """Each triangle's smallest angle (degrees)."""
    return np.degrees(mesh.face_angles.min(1))
