"""Point-cloud clean-up steps on open3d clouds: statistical outliers, oriented normals,
multi-view ICP registration, merging (``animrecon clean-cloud`` chains them)."""

from __future__ import annotations

import numpy as np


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
