"""synth's CSE model: the errors that do not average out over a frame's pixels."""

import numpy as np

from animrecon.synth.observe import observe_correspondences


def _scene(T=400):
    # 6 vertices: parts 0 (vertices 0, 1) and 1 (2, 3), each the other's twin (a left and a right leg), and
    # part 2 (4, 5), its own (the body)
    mirror = np.array([2, 3, 0, 1, 5, 4])
    part_of = np.array([0, 0, 1, 1, 2, 2])
    neighbours = np.array([[1], [0], [3], [2], [5], [4]])
    vertex = np.tile(np.array([[0, 2, 4, -1]]), (T, 1, 1))  # (T, 1, 4): a pixel on each part and one off
    return vertex, mirror, part_of, neighbours


def test_whole_parts_are_seen_as_their_mirror_image_as_confidently_as_the_right_ones():
    vertex, mirror, part_of, neighbours = _scene()
    out, conf = observe_correspondences(vertex, mirror, neighbours, np.random.default_rng(0), part_of, wrong_rate=0,
                                        mirror_rate=0, drop_rate=0, part_swap_rate=0.2, blur_rate=0)
    twin = out[:, 0, :2] == mirror[vertex[:, 0, :2]]
    assert np.all((out[:, 0, :2] == vertex[:, 0, :2]) | twin) and np.all(out[:, 0, 3] == -1)
    assert 0.15 < twin.mean() < 0.25  # a fifth of the paired parts, each frame drawn anew
    assert twin.any(0).all() and not twin.all(0).any()
    assert np.all(out[:, 0, 2] == 4)  # a part that is its own twin is never swapped
    assert conf[:, 0, :2][twin].min() >= 0.5 and conf[:, 0, 3].max() == 0  # confidently wrong; none off the animal


def test_blurred_frames_are_unsure_everywhere():
    vertex, mirror, part_of, neighbours = _scene()
    out, conf = observe_correspondences(vertex, mirror, neighbours, np.random.default_rng(1), part_of, wrong_rate=0,
                                        mirror_rate=0, drop_rate=0, part_swap_rate=0, blur_rate=0.1)
    unsure = (conf[:, 0, :3] < 0.5).all(1)
    assert np.all(out[:, 0, :3] == vertex[:, 0, :3]) and 0.05 < unsure.mean() < 0.15
    assert conf[~unsure, 0, :3].min() >= 0.5 and conf[unsure, 0, :3].max() <= 0.5


def test_without_parts_no_part_is_swapped():
    vertex, mirror, _, neighbours = _scene(50)
    out, _ = observe_correspondences(vertex, mirror, neighbours, np.random.default_rng(2), None, wrong_rate=0,
                                     mirror_rate=0, drop_rate=0, part_swap_rate=0.5)
    assert np.all(out == np.where(vertex >= 0, vertex, -1))
