"""The report pictures' mesh raster (plots.raster_faces) against matplotlib's point-in-polygon
test and a hand-made depth order."""

import numpy as np
from matplotlib.path import Path as MplPath

from animrecon.plots import raster_faces


def pixel_centres(image, lo, hi, px):
    cell = float((hi - lo).max()) / px
    H, W = image.shape[:2]
    x, y = np.meshgrid(np.arange(W), np.arange(H))
    return lo + (np.stack([x, y], -1) + 0.5) * cell, cell


def edge_distance(points, t):
    """Distance (P,) of points (P, 2) to the nearest edge of triangle t (3, 2)."""
    out = np.full(len(points), np.inf)
    for a, b in ((t[0], t[1]), (t[1], t[2]), (t[2], t[0])):
        u = np.clip(((points - a) @ (b - a)) / max((b - a) @ (b - a), 1e-12), 0, 1)
        out = np.minimum(out, np.linalg.norm(points - (a + u[:, None] * (b - a)), axis=1))
    return out


def test_coverage_matches_point_in_polygon():
    """Random triangles, ten of them slivers: every pixel whose centre lies 1.5 pixels inside a
    (fat) triangle is covered, and none further than 1.5 pixels from every triangle is."""
    rng = np.random.default_rng(3)
    tri = rng.uniform(0, 10, (40, 3, 2))
    tri[:10, 2] = tri[:10, 0] + 0.02 * (tri[:10, 1] - tri[:10, 0])  # slivers
    lo, hi = np.zeros(2), np.full(2, 10.0)
    image = raster_faces(tri, rng.uniform(0, 1, (40, 3)), rng.uniform(0, 1, (40, 3)), lo, hi, 120)
    centres, cell = pixel_centres(image, lo, hi, 120)
    flat = centres.reshape(-1, 2)
    covered = image[..., 3].reshape(-1) > 0
    margin = 1.5 * cell
    # matplotlib's radius grows a counter-clockwise polygon: orient each one so
    strict = np.zeros(len(flat), bool)
    loose = np.zeros(len(flat), bool)
    for k, t in enumerate(tri):
        ccw = (t[1, 0] - t[0, 0]) * (t[2, 1] - t[0, 1]) - (t[1, 1] - t[0, 1]) * (t[2, 0] - t[0, 0]) > 0
        path = MplPath(t if ccw else t[::-1])
        if k >= 10:  # (a sliver, shrunk, is no polygon to matplotlib)
            strict |= path.contains_points(flat, radius=-margin)
        loose |= path.contains_points(flat) | (edge_distance(flat, t) < margin)
    assert strict.sum() > 1000
    assert covered[strict].all()
    assert not covered[~loose].any()


def test_nearest_face_wins_and_colours_are_kept():
    """Two overlapping squares (two triangles each): the nearer one's colour where they
    overlap, whichever comes first in the list, and transparency outside both."""
    def square(x0, y0, x1, y1):
        return np.array([[[x0, y0], [x1, y0], [x1, y1]], [[x0, y0], [x1, y1], [x0, y1]]], float)

    tri = np.concatenate([square(0, 0, 6, 6), square(4, 4, 10, 10)])
    colors = np.array([[1, 0, 0], [1, 0, 0], [0, 0, 1], [0, 0, 1]], float)
    lo, hi = np.zeros(2), np.full(2, 10.0)
    for near_first in (True, False):
        depth = np.repeat([[1.0], [1.0], [2.0], [2.0]], 3, 1) if near_first else \
            np.repeat([[2.0], [2.0], [1.0], [1.0]], 3, 1)
        image = raster_faces(tri, depth, colors, lo, hi, 100)
        centres, _ = pixel_centres(image, lo, hi, 100)
        overlap = (centres[..., 0] > 4.2) & (centres[..., 0] < 5.8) & (centres[..., 1] > 4.2) & (centres[..., 1] < 5.8)
        want = [1, 0, 0] if near_first else [0, 0, 1]
        np.testing.assert_allclose(image[overlap][:, :3], np.tile(want, (overlap.sum(), 1)))
        outside = (centres[..., 0] > 6.2) & (centres[..., 1] < 3.8)
        assert (image[outside][:, 3] == 0).all()
