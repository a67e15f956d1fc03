"""``animrecon clean-cloud``: depth views -> one clean point cloud of the animal (open3d).

Input: one PLY/PCD cloud (camera frame) or PNG depth image per view and each view's pose
(``camera_to_world.json`` or ``.toml``, or text matrices; PNGs also ``intrinsics.json``, see
:mod:`animrecon.io.depth`), as ``animrecon synth pig`` writes them, in ``raw/depth/`` by
default. Steps, each counted in the report:

1. each view to the world by its camera-to-world transform; the crop box (the passage);
2. statistical outlier removal; an optional empty-scene background;
3. the floor: the largest RANSAC plane of all views within ``floor_max_tilt_deg`` of ``up``;
   its points and everything below ``keep_above`` are removed; normals, oriented towards
   each view's camera;
4. registration: each view refined by point-to-plane ICP against the others, on what is left
   of them (the animal: floor and walls would pull the views along themselves), thinned to a
   quarter of ``icp_distance``, from the given transforms (``icp_distance`` 0 trusts them);
5. radius outlier removal; the largest DBSCAN cluster (the animal); voxel down-sampling.

Writes ``cloud.ply`` (points, normals), ``reports/clean_cloud.json`` (the floor plane, the
refined transforms, points per step) and ``reports/clean_cloud.png`` (before and after, side
and top).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from animrecon.console import warn, wrote
from animrecon.core.clouds import denoise, merge, refine_plane, register, with_normals
from animrecon.errors import AnimreconError
from animrecon.io.artifact import atomic_path
from animrecon.io.depth import read_depth_views
from animrecon.io.mesh import write_point_cloud
from animrecon.project import Project, writes
from animrecon.reports.clean_cloud import report_png

DEFAULT_DEPTH = Path("raw") / "depth"


def crop(cloud, box: list[float], source: str):
    import open3d as o3d

    if not box:
        return cloud
    if len(box) != 6:
        raise AnimreconError(f"{source}: clean_cloud.crop: expected [x0, x1, y0, y1, z0, z1], got {box}")
    lo, hi = np.array(box[0::2], float), np.array(box[1::2], float)
    return cloud.crop(o3d.geometry.AxisAlignedBoundingBox(lo, hi))


def left_axis(cfg, floor: np.ndarray, where: str) -> list[float] | None:
    """``clean_cloud.left`` as a unit vector in the floor plane, or None when not given; an
    error when it is not across the floor's normal (within 20 degrees of perpendicular)."""
    if not cfg.left:
        return None
    left = np.asarray(cfg.left, float)
    if left.shape != (3,) or not np.isfinite(left).all() or np.linalg.norm(left) == 0:
        raise AnimreconError(f"{where}: clean_cloud.left: expected a non-zero [x, y, z], got {cfg.left}")
    left /= np.linalg.norm(left)
    off = float(np.degrees(np.arcsin(min(1.0, abs(left @ floor[:3])))))
    if off > 20:
        raise AnimreconError(f"{where}: clean_cloud.left {list(cfg.left)} is {off:.0f} deg out of the floor plane "
                             f"(floor normal ({', '.join(f'{v:.2f}' for v in floor[:3])})): the animal's left lies "
                             "across up; check clean_cloud.up and left")
    left -= (left @ floor[:3]) * floor[:3]
    return (left / np.linalg.norm(left)).tolist()


FLOOR_SAMPLE = 50_000  # points the floor's RANSAC runs on


def find_floor(cloud, cfg, source: str, cameras: np.ndarray | None = None) -> np.ndarray:
    """The floor plane (a, b, c, d) with (a, b, c) the unit normal pointing up; with the
    camera centres (C, 3), an error when they are below it (``up`` points into the floor)."""
    up = np.asarray(cfg.up, float)
    up /= np.linalg.norm(up)
    # RANSAC on every k-th point, at most FLOOR_SAMPLE of them: as exact for a plane of
    # thousands of points, and an uncropped room of half a million took 2 s per plane tried
    rest = cloud.uniform_down_sample(max(1, -(-len(cloud.points) // FLOOR_SAMPLE)))
    total, largest = len(rest.points), None
    for _ in range(4):  # the largest near-horizontal plane among the first few
        if len(rest.points) < 3:
            break
        plane, idx = rest.segment_plane(cfg.floor_distance, 3, 1000)
        plane, idx = refine_plane(np.asarray(rest.points), np.asarray(plane), cfg.floor_distance)
        n = np.asarray(plane[:3]) / np.linalg.norm(plane[:3])
        largest = n if largest is None else largest
        if len(idx) >= cfg.floor_min_share * total and abs(n @ up) >= np.cos(np.deg2rad(cfg.floor_max_tilt_deg)):
            plane = np.asarray(plane) / np.linalg.norm(plane[:3])
            plane = plane if plane[:3] @ up > 0 else -plane
            if cameras is not None and np.median(cameras @ plane[:3] + plane[3]) < 0:
                raise AnimreconError(f"{source}: the cameras are below the floor plane for clean_cloud.up {list(cfg.up)}: "
                                     f"the world's up is the opposite, {[(-v or 0.0) for v in cfg.up]} (a Kinect camera frame "
                                     "is y-down; as the world, the top camera's frame has up along -z)")
            tilt = float(np.degrees(np.arccos(min(1.0, plane[:3] @ up))))
            if tilt > 5:
                warn(f"{source}: the floor plane is {tilt:.0f} deg from clean_cloud.up {list(cfg.up)} (a sloping "
                     "floor, or up is off): heights are measured from the floor plane found")
            return plane
        rest = rest.select_by_index(idx.tolist(), invert=True)
    hint = ""
    if largest is not None:  # the world's up is often another axis (a Kinect's frame is y-down)
        axis = int(np.argmax(np.abs(largest)))
        guess = [0, 0, 0]
        guess[axis] = 1 if largest[axis] > 0 else -1
        tilt = np.degrees(np.arccos(min(1.0, abs(float(largest @ up)))))
        hint = (f"; the largest plane's normal is ({', '.join(f'{v:.2f}' for v in largest)}), {tilt:.0f} deg from "
                f"clean_cloud.up {list(cfg.up)}: if it is the floor, the world's up is about {guess} or its "
                "opposite (a Kinect camera frame is y-down)")
    raise AnimreconError(f"{source}: no floor plane found (no plane within {cfg.floor_max_tilt_deg:g} deg of up "
                         f"{cfg.up} holding {100 * cfg.floor_min_share:g}% of the points); check clean_cloud.up, "
                         f"floor_distance and the crop box{hint}")


@writes
def run(project: Project, depth: Path | None = None, out: Path = Path("cloud.ply")) -> Path | None:
    """Reads the depth views in ``depth`` (PLY/PCD or 16-bit PNG + intrinsics, with their
    poses); writes one clean cloud ``out`` (points and normals), ``reports/clean_cloud.json``
    (floor plane, left, points per step) and ``reports/clean_cloud.png``. None when up to
    date."""
    import open3d as o3d

    cfg = project.config("clean_cloud")
    # open3d's RANSAC draws from its own generator: seeded, the floor (and every step after it)
    # is the same from run to run
    o3d.utility.random.seed(project.config("project").seed)
    folder = project.path(depth or DEFAULT_DEPTH)
    if not folder.is_dir():
        raise AnimreconError(f"{folder}: not found (a folder of depth views: one PLY/PCD per view and "
                             "camera_to_world.json)")
    out = project.path(out)
    inputs = {"depth": folder} | ({"background": project.path(cfg.background)} if cfg.background else {})
    text = project.config_text(cfg)
    key = project.start_stage("clean-cloud", text, inputs, [out], shown=out)
    if key is None:
        return None
    raw, poses = read_depth_views(folder)
    steps = [("read", sum(len(c.points) for c in raw.values()))]
    world = {k: c.transform(poses[k]) for k, c in raw.items()}
    before = np.concatenate([np.array(c.points) for c in world.values()])
    # the crop first: the statistics and normals of half a million points outside the passage
    # would take most of the stage's time
    views = {k: crop(c, cfg.crop, str(project.config_file)) for k, c in world.items()}
    steps.append(("crop box", sum(len(c.points) for c in views.values())))
    views = {k: denoise(c, cfg.statistical_neighbors, cfg.statistical_std) for k, c in views.items()}
    steps.append(("statistical outliers", sum(len(c.points) for c in views.values())))
    if cfg.background:
        bg = o3d.io.read_point_cloud(str(project.path(cfg.background)))
        if len(bg.points) == 0:
            raise AnimreconError(f"{project.path(cfg.background)}: no points in the background cloud")
        views = {k: c.select_by_index(np.flatnonzero(np.asarray(c.compute_point_cloud_distance(bg))
                                                     > cfg.background_distance)) for k, c in views.items()}
        steps.append(("background", sum(len(c.points) for c in views.values())))
    cloud = merge(views.values())
    if len(cloud.points) < 10:
        raise AnimreconError(f"{folder}: only {len(cloud.points)} points are left inside clean_cloud.crop")
    floor = find_floor(cloud, cfg, str(folder), np.array([T[:3, 3] for T in poses.values()]))
    left = left_axis(cfg, floor, str(project.config_file))
    views = {k: with_normals(c.select_by_index(np.flatnonzero(np.asarray(c.points) @ floor[:3] + floor[3]
                                                             > cfg.keep_above)), poses[k][:3, 3])
             for k, c in views.items()}
    steps.append(("floor", sum(len(c.points) for c in views.values())))
    fixes = register(views, cfg.icp_distance)
    cloud = merge(views.values())
    if cfg.radius > 0 and len(cloud.points):
        cloud, _ = cloud.remove_radius_outlier(cfg.radius_min_points, cfg.radius)
        steps.append(("radius outliers", len(cloud.points)))
    if cfg.cluster_eps > 0 and len(cloud.points):
        labels = np.asarray(cloud.cluster_dbscan(cfg.cluster_eps, 10))
        if (labels >= 0).any():
            cloud = cloud.select_by_index(np.flatnonzero(labels == np.bincount(labels[labels >= 0]).argmax()))
        steps.append(("largest cluster", len(cloud.points)))
    if cfg.voxel > 0 and len(cloud.points):
        cloud = cloud.voxel_down_sample(cfg.voxel)
        steps.append(("voxel down-sampling", len(cloud.points)))
    if len(cloud.points) < 100:
        raise AnimreconError(f"{folder}: the cloud is empty after clean-up ({len(cloud.points)} points left); "
                             "check clean_cloud.crop, floor_distance and cluster_eps")
    pts = np.asarray(cloud.points)
    write_point_cloud(out, pts, normals=np.asarray(cloud.normals))
    reports = project.path("reports")
    shown = out.resolve().relative_to(project.root.resolve()) if out.resolve().is_relative_to(project.root.resolve()) \
        else out  # relative to the project: the report stays true when the folder moves
    report = {"cloud": str(shown), "floor_plane": floor.tolist(), "keep_above": cfg.keep_above, "up": list(cfg.up),
              "left": left, "steps": dict(steps),
              "icp_refinement": {k: v.tolist() for k, v in fixes.items()}, "stage_key": key}
    with atomic_path(reports / "clean_cloud.json") as tmp:
        tmp.write_text(json.dumps(report, indent=2) + "\n")
    report_png(reports / "clean_cloud.png", before, pts, steps)
    wrote(f"{out}: {len(pts):,} points from {len(raw)} views ("
         + ", ".join(f"{n} {c:,}" for n, c in steps) + "); reports/clean_cloud.json, reports/clean_cloud.png")
    return out
