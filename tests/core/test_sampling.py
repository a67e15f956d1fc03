"""core.sampling: frames evenly spaced, points spread over the space they take."""

import numpy as np

from animrecon.core.sampling import evenly_spaced, spread_points


def test_evenly_spaced_keeps_ends_without_repeats():
    assert evenly_spaced(11, 3).tolist() == [0, 5, 10]
    assert evenly_spaced(3, 10).tolist() == [0, 1, 2]


def test_spread_points_covers_a_dense_and_a_sparse_region_alike():
    """A cluster of 9,000 points and 1,000 spread far: an index-even subsample would take 90%
    of the cluster; the spread one covers the sparse region as densely as the cluster."""
    rng = np.random.default_rng(0)
    dense = rng.uniform(0, 0.1, (9000, 3))
    sparse = rng.uniform(0.1, 1.0, (1000, 3))
    pts = np.concatenate([dense, sparse])
    idx = spread_points(pts, 500)
    assert 400 <= len(idx) <= 500 and np.all(np.diff(idx) > 0)
    share_dense = np.mean(idx < 9000)
    assert share_dense < 0.2  # the cluster is 0.1% of the volume; evenly by index it would hold 90%
    assert spread_points(pts, 0).tolist() == list(range(len(pts)))
    assert len(spread_points(pts, 20000)) == len(pts)


def test_frame_batches_split_at_gaps_and_at_the_batch_size():
    from animrecon.core.sampling import frame_batches

    numbers = [0, 1, 2, 3, 7, 8, 9]  # a gap of 4 between indices 3 and 4
    assert frame_batches(numbers, range(7), 3, 1) == [[0, 1, 2], [3], [4, 5, 6]]
    assert frame_batches(numbers, range(7), 10, 4) == [[0, 1, 2, 3, 4, 5, 6]]
    assert frame_batches(numbers, range(6, -1, -1), 2, 1) == [[6, 5], [4], [3, 2], [1, 0]]
    assert frame_batches(numbers, range(2, 7), 0, 1) == [[2], [3], [4], [5], [6]]  # batch < 1 counts as 1
