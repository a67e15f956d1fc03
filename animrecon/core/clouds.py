"""Point-cloud clean-up steps on open3d clouds: statistical outliers, oriented normals,
multi-view ICP registration, merging (``animrecon clean-cloud`` chains them)."""

from __future__ import annotations

import numpy as np


def refine_plane(points: np.ndarray, plane: np.ndarray, distance: float, iterations: int = 20
                 ) -> tuple[np.ndarray, np.ndarray]:
    """A RANSAC plane (a, b, c, d) made exact: least squares on its inliers (points within
    ``distance``), the inliers again, until they stop changing. Planes that RANSAC's random
    samples left slightly apart come out the same (open3d's parallel RANSAC is not repeatable
    even when seeded). Returns the plane (unit normal) and the inliers' indices."""
    P = np.asarray(points, np.float64)
    plane = np.asarray(plane, np.float64) / np.linalg.norm(plane[:3])
    idx = np.flatnonzero(np.abs(P @ plane[:3] + plane[3]) <= distance)
    for _ in range(iterations):
        if len(idx) < 3:
            break
        centre = P[idx].mean(0)
        normal = np.linalg.svd(P[idx] - centre, full_matrices=False)[2][-1]
        normal = normal if normal @ plane[:3] >= 0 else -normal
        plane = np.append(normal, -normal @ centre)
        new = np.flatnonzero(np.abs(P @ plane[:3] + plane[3]) <= distance)
        if np.array_equal(new, idx):
            break
        idx = new
    return plane, idx


def denoise(cloud, neighbors: int, std: float):
    """The cloud without its statistical outliers (open3d: the mean distance to ``neighbors``
    neighbours more than ``std`` standard deviations above the cloud's)."""
    if len(cloud.points) < max(neighbors, 3):
        return cloud  # (nothing left in the crop box: the stage says so once the views are merged)
    return cloud.remove_statistical_outlier(neighbors, std)[0]


def with_normals(cloud, camera_centre: np.ndarray):
    """The view with normals, oriented towards its camera (once the floor is gone: a third
    of the points)."""
    if len(cloud.points) >= 3:
        cloud.estimate_normals()
        cloud.orient_normals_towards_camera_location(camera_centre)
    return cloud


def register(views: dict, icp_distance: float) -> dict:
    """Each view's refinement (4x4, applied on top of its given pose, and to the view in
    place) by point-to-plane ICP against the union of the other views, with correspondences
    up to ``icp_distance`` (0: the poses are trusted)."""
    import open3d as o3d

    fixes = {k: np.eye(4) for k in views}
    if icp_distance <= 0 or len(views) < 2:
        return fixes
    reg = o3d.pipelines.registration
    for k, c in views.items():
        # on clouds thinned to a quarter of the correspondence distance: as exact, and fast
        others = merge(o for j, o in views.items() if j != k).voxel_down_sample(icp_distance / 4)
        if len(c.points) < 10 or len(others.points) < 10:
            continue
        loss = reg.TukeyLoss(k=icp_distance / 2)
        # stopped once an iteration changes fitness and RMSE by under 1e-4 (with open3d's default
        # 1e-6, on synth cattle's exact poses, the views drifted 6.0, 2.7 and 2.2 mm, against 4.7,
        # 0.6 and 0.6 mm, in six times the time)
        r = reg.registration_icp(c.voxel_down_sample(icp_distance / 4), others, icp_distance, np.eye(4),
                                 reg.TransformationEstimationPointToPlane(loss),
                                 reg.ICPConvergenceCriteria(relative_fitness=1e-4, relative_rmse=1e-4, max_iteration=30))
        if r.fitness > 0.05:
            fixes[k] = r.transformation
            c.transform(r.transformation)
    return fixes


def merge(clouds):
    """One open3d cloud of all of ``clouds`` (points, and normals where they have them)."""
    import open3d as o3d

    out = o3d.geometry.PointCloud()
    for c in clouds:
        out += c
    return out
