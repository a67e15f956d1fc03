"""core.masks against masks drawn by hand."""

from types import SimpleNamespace

import numpy as np

from animrecon.core.masks import clean, to_masks


def cfg(**kw):
    base = dict(open_px=0, close_px=0, fill_holes=False, largest_component=False, labels=False, threshold=127)
    return SimpleNamespace(**(base | kw))


def blob_with_hole_and_speck():
    m = np.zeros((20, 20), bool)
    m[4:14, 4:14] = True
    m[8, 8] = False  # a one-pixel hole
    m[17, 17] = True  # a one-pixel speck
    return m


def test_clean_fills_the_hole_and_keeps_the_largest_component():
    out = clean(blob_with_hole_and_speck(), cfg(fill_holes=True, largest_component=True))
    want = np.zeros((20, 20), bool)
    want[4:14, 4:14] = True
    np.testing.assert_array_equal(out, want)


def test_clean_with_nothing_asked_changes_nothing():
    m = blob_with_hole_and_speck()
    np.testing.assert_array_equal(clean(m, cfg()), m)


def test_opening_removes_the_speck_but_not_the_blob():
    out = clean(blob_with_hole_and_speck(), cfg(open_px=1))
    assert not out[17, 17] and out[6:12, 6:12].sum() >= 30


def test_to_masks_thresholds_grey_levels_and_takes_the_max_channel():
    stack = np.zeros((2, 4, 4, 3), np.uint8)
    stack[0, 1, 1, 2] = 200  # over the threshold in one channel
    stack[1, 2, 2, 0] = 100  # under it
    out = to_masks(stack, cfg(), None)
    assert out.dtype == np.uint8 and out.shape == (2, 4, 4)
    assert out.sum() == 1 and out[0, 1, 1] == 1


def test_to_masks_maps_labels_through_the_table_and_keeps_0_and_1_masks():
    table = np.zeros(256, np.uint8)
    table[7], table[9] = 2, 3
    labels = np.array([[[0, 7, 9, 5]]], np.uint8)
    np.testing.assert_array_equal(to_masks(labels, cfg(labels=True), table), [[[0, 2, 3, 0]]])
    binary = np.array([[[0, 1, 1, 0]]], np.uint8)  # max 1: any non-zero is inside
    np.testing.assert_array_equal(to_masks(binary, cfg(), None), binary)


def test_mask_points_are_column_row_and_in_proportion_to_the_part_areas():
    from animrecon.core.masks import mask_points

    labels = np.zeros((10, 20), np.uint8)
    labels[0:2, 0:10] = 1  # 20 pixels
    labels[5:10, 5:17] = 2  # 60 pixels
    pts, lab = mask_points(labels, None, np.random.default_rng(0))
    assert len(pts) == 80 and (labels[pts[:, 1].astype(int), pts[:, 0].astype(int)] == lab).all()
    pts, lab = mask_points(labels, 40, np.random.default_rng(0))
    assert len(pts) == 40 and len(np.unique(pts, axis=0)) == 40  # drawn without replacement
    assert 5 <= (lab == 1).sum() <= 15  # a quarter of the area, about a quarter of the points
    assert len(mask_points(np.zeros((4, 4), np.uint8), 10, np.random.default_rng(0))[0]) == 0
