"""A micro-CT-like scan of a template: dense cuticle shell, softer interior, a mounting pin,
blur and noise. Volumes are indexed ``[z, y, x]`` (TIFF slices along z)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# densities in scan units (x INTENSITY -> uint16)
AIR, TISSUE, CUTICLE, PIN = 0.05, 0.35, 1.0, 1.6
INTENSITY = 20000.0
ISO_LEVEL = 0.2 * INTENSITY  # between air and tissue: the outer surface
# what `build-template` is told for these scans: a threshold nearer air than tissue, so that
# antennae thinner than two voxels survive their partial-volume blur, and a metal level above
# the cuticle and below the mounting pin
BUILD_ISO_LEVEL, BUILD_MAX_LEVEL = 0.15 * INTENSITY, 1.05 * INTENSITY


@dataclass
class CTScan:
    volume: np.ndarray       # (Z, Y, X) uint16
    origin: np.ndarray       # (3,) world x, y, z of voxel [0, 0, 0]'s centre
    voxel_size: float        # same unit as the template
    pin: dict                # axis point (x, y), radius, z range of the mounting pin


def occupancy(vertices: np.ndarray, faces: np.ndarray, origin: np.ndarray, voxel: float,
              shape: tuple[int, int, int]) -> np.ndarray:
    """Inside test of a mesh made of closed (possibly overlapping) components: each component
    is tested on its own bounding box by ray parity (open3d) and the results are OR-ed."""
    import open3d as o3d
    import trimesh

    occ = np.zeros(shape, dtype=bool)
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    for comp in mesh.split(only_watertight=False):
        lo = np.floor((comp.bounds[0] - origin) / voxel).astype(int).clip(0)
        hi = np.ceil((comp.bounds[1] - origin) / voxel).astype(int) + 1
        hi = np.minimum(hi, np.array(shape)[::-1])
        xs, ys, zs = (origin[a] + voxel * np.arange(lo[a], hi[a]) for a in range(3))
        Z, Y, X = np.meshgrid(zs, ys, xs, indexing="ij")
        pts = np.stack([X, Y, Z], -1).reshape(-1, 3).astype(np.float32)
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(o3d.core.Tensor(comp.vertices.astype(np.float32)),
                            o3d.core.Tensor(comp.faces.astype(np.uint32)))
        inside = scene.compute_occupancy(o3d.core.Tensor(pts), nsamples=3).numpy() > 0.5
        occ[lo[2]:hi[2], lo[1]:hi[1], lo[0]:hi[0]] |= inside.reshape(Z.shape)
    return occ


def ct_scan(vertices: np.ndarray, faces: np.ndarray, voxel: float, rng: np.random.Generator,
            pin_at: tuple[float, float] = (1.5, 0.0), shell: float = 0.12, margin: float = 1.0) -> CTScan:
    """Voxelise a rest-pose template like a micro-CT scan.

    The mounting pin is a vertical metal rod entering the body from above at ``pin_at``
    (x, y) and reaching the top of the volume."""
    from scipy.ndimage import binary_erosion, gaussian_filter

    lo = vertices.min(0) - margin
    hi = vertices.max(0) + margin
    hi[2] += 2.0  # room for the pin above the animal
    shape = tuple(int(np.ceil(s / voxel)) + 1 for s in (hi - lo)[::-1])  # (Z, Y, X)
    occ = occupancy(vertices, faces, lo, voxel, shape)
    depth = max(1, int(round(shell / voxel)))
    cuticle = occ & ~binary_erosion(occ, iterations=depth)
    density = np.full(shape, AIR, dtype=np.float32)
    density[occ] = TISSUE
    density[cuticle] = CUTICLE
    # the pin: from 1 unit inside the body's top surface at pin_at up to the volume's top
    zs = lo[2] + voxel * np.arange(shape[0])
    ys = lo[1] + voxel * np.arange(shape[1])
    xs = lo[0] + voxel * np.arange(shape[2])
    column = occ[:, np.argmin(abs(ys - pin_at[1])), np.argmin(abs(xs - pin_at[0]))]
    top = zs[np.nonzero(column)[0].max()] if column.any() else vertices[:, 2].max()
    radius = max(0.2, 1.2 * voxel)
    z0 = top - 1.0
    r2 = (xs[None, :] - pin_at[0]) ** 2 + (ys[:, None] - pin_at[1]) ** 2
    density[(zs >= z0)[:, None, None] & (r2 <= radius ** 2)[None]] = PIN
    density = gaussian_filter(density, 0.6) + 0.02 * rng.standard_normal(shape).astype(np.float32)
    volume = np.clip(density * INTENSITY, 0, 65535).astype(np.uint16)
    return CTScan(volume, lo, voxel, {"x": pin_at[0], "y": pin_at[1], "radius": radius, "z_from": float(z0)})
