"""Each energy term of the fit: its value by hand on a tiny case, and its gradient (gradcheck)."""

import math

import pytest
import torch
from torch.autograd import gradcheck

from animrecon.core import losses as L

f64 = dict(dtype=torch.float64)


def test_keypoint_l1_value_ignores_missing_and_weights_visibility():
    pred = torch.tensor([[[0.0, 0, 0], [1, 1, 1], [5, 5, 5]]], **f64)
    target = torch.tensor([[[1.0, 0, 0], [1, 2, 4], [math.nan, math.nan, math.nan]]], **f64)
    w = torch.tensor([[1.0, 0.5, 0.0]], **f64)
    # (1 * 1 + 0.5 * (0 + 1 + 3)) / (1 + 0.5) / scale 2
    assert torch.isclose(L.keypoint_l1(pred, target, w, scale=2.0), torch.tensor(3.0 / 1.5 / 2, **f64))
    pred.requires_grad_()
    L.keypoint_l1(pred, target, w).backward()
    assert torch.isfinite(pred.grad).all() and (pred.grad[0, 2] == 0).all()
    assert gradcheck(lambda p: L.keypoint_l1(p, target, w), (torch.rand(1, 3, 3, **f64).requires_grad_(),))


def test_silhouette_l2_value_and_gradient():
    sil = torch.tensor([[[0.5, 1.0], [0.0, 0.25]]], **f64)
    mask = torch.tensor([[[1.0, 1.0], [0.0, 0.0]]], **f64)
    # (0.25 + 0 + 0 + 0.0625) / area 2
    assert torch.isclose(L.silhouette_l2(sil, mask), torch.tensor(0.3125 / 2, **f64))
    two = torch.stack([sil[0], 1 - sil[0]])
    masks = torch.stack([mask[0], mask[0]])
    off = torch.tensor([1.0, 0.0], **f64)[:, None, None]
    assert torch.isclose(L.silhouette_l2(two, masks, off), L.silhouette_l2(sil, mask))  # view 2 switched off
    assert gradcheck(lambda s: L.silhouette_l2(s, mask), (torch.rand(1, 2, 2, **f64).requires_grad_(),))


def test_rgb_l1_weighted_by_the_silhouette():
    rgb = torch.zeros(1, 1, 2, 3, **f64)
    image = torch.tensor([[[[0.3, 0.3, 0.3], [1.0, 1.0, 1.0]]]], **f64)
    sil = torch.tensor([[[1.0, 0.0]]], **f64)
    assert torch.isclose(L.rgb_l1(rgb, image, sil), torch.tensor(0.3, **f64))  # the unseen pixel does not count
    sil2 = torch.tensor([[[1.0, 1.0]]], **f64)
    assert torch.isclose(L.rgb_l1(rgb, image, sil2), torch.tensor(0.65, **f64))
    assert gradcheck(lambda r, s: L.rgb_l1(r, image, s),
                     (torch.rand(1, 1, 2, 3, **f64).requires_grad_(), torch.rand(1, 1, 2, **f64).add(0.1).requires_grad_()))


def test_symmetry_value_and_gradient():
    beta = torch.tensor([[1.0, 1, 1], [1.1, 1, 0.8], [5, 5, 5]], **f64)
    pairs = torch.tensor([[0, 1]])
    assert torch.isclose(L.symmetry(beta, pairs), torch.tensor(0.01 + 0.04, **f64))
    assert L.symmetry(beta, torch.zeros(0, 2, dtype=torch.long)) == 0
    assert gradcheck(lambda b: L.symmetry(b, pairs), (beta.clone().requires_grad_(),))


def test_limit_hinge_by_hand_and_unlimited_coordinates():
    """(0.5 - 0.2)^2 below, (1.4 - 1.0)^2 above, 0 inside and where a limit is infinite."""
    v = torch.tensor([0.2, 0.7, 1.4, 5.0, -3.0], **f64)
    lo = torch.tensor([0.5, 0.5, 0.5, -torch.inf, 0.0], **f64)
    hi = torch.tensor([1.0, 1.0, 1.0, torch.inf, torch.inf], **f64)
    h = L.limit_hinge(v, lo, hi)
    assert torch.allclose(h, torch.tensor([0.09, 0.0, 0.16, 0.0, 0.0], **f64))
    assert gradcheck(lambda x: L.limit_hinge(x, lo, hi).sum(), (v.clone().requires_grad_(),))


def test_joint_limit_hinge_is_zero_inside_and_squared_outside():
    limits = torch.tensor([[[-0.5, 0.5], [0.0, 0.0], [-1.0, 2.0]]], **f64)
    inside = torch.tensor([[[0.2, 0.0, 1.5]]], **f64)
    assert L.joint_limits(inside, limits) == 0
    out = torch.tensor([[[0.7, -0.1, 1.0]], [[0.0, 0.0, 2.5]]], **f64)  # two frames: 0.04 + 0.01, 0.25
    assert torch.isclose(L.joint_limits(out, limits), torch.tensor((0.05 + 0.25) / 2, **f64))
    assert gradcheck(lambda t: L.joint_limits(t, limits), (out.clone().requires_grad_(),))


def test_temporal_value_with_and_without_the_previous_frame():
    theta = torch.tensor([[[0.0, 0, 0]], [[0.1, 0, 0]], [[0.1, 0.2, 0]]], **f64)
    assert torch.isclose(L.temporal(theta), torch.tensor((0.01 + 0.04) / 2, **f64))
    prev = torch.tensor([[0.0, 0, 0.3]], **f64)
    assert torch.isclose(L.temporal(theta[:1], prev), torch.tensor(0.09, **f64))
    assert L.temporal(theta[:1]) == 0
    assert gradcheck(lambda t: L.temporal(t, prev), (theta.clone().requires_grad_(),))


def test_point_to_surface_by_hand():
    pts = torch.tensor([[0.0, 0, 1], [2.0, 0, 0]], **f64)
    near = torch.zeros(2, 3, **f64)
    n = torch.tensor([[0.0, 0, 1], [0.0, 0, 1]], **f64)
    # first: along 1, across 0 -> 1 / (1 + 1); second: along 0, across 4 -> 0.1 * 4 / (0.4 + 1)
    expect = (0.5 + 0.4 / 1.4) / 2
    assert torch.isclose(L.point_to_surface(pts, near, n, sigma=1.0), torch.tensor(expect, **f64))
    w = torch.tensor([1.0, 0.0], **f64)
    assert torch.isclose(L.point_to_surface(pts, near, n, 1.0, weight=w), torch.tensor(0.5, **f64))
    assert L.geman_mcclure(torch.tensor(1e6, **f64), 1.0) < 1  # bounded: far outliers cannot dominate
    assert gradcheck(lambda p: L.point_to_surface(p, near, n, 0.7), (torch.rand(2, 3, **f64).requires_grad_(),))


def test_mahalanobis_and_axis_rotation():
    x = torch.tensor([1.0, 2.0], **f64)
    P = torch.tensor([[2.0, 0.0], [0.0, 0.5]], **f64)
    assert torch.isclose(L.mahalanobis(x, torch.zeros(2, **f64), P), torch.tensor((2 + 2) / 2, **f64))
    draws = torch.randn(20000, 3, **f64) @ torch.diag(torch.tensor([1.0, 2, 3], **f64))
    prec = torch.diag(torch.tensor([1.0, 1 / 4, 1 / 9], **f64))
    assert abs(float(torch.stack([L.mahalanobis(d, torch.zeros(3, **f64), prec) for d in draws[:2000]]).mean()) - 1) < 0.1
    theta = torch.tensor([[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]], **f64)
    axes = torch.tensor([[True, False, False], [False, False, True]])
    assert torch.isclose(L.axis_rotation(theta, axes), torch.tensor(0.01 + 0.36, **f64))
    assert gradcheck(lambda t: L.axis_rotation(t, axes), (theta.clone().requires_grad_(),))


# --- the monocular fit's dense 2D cues (4D-Animal)


def t64(x):
    return torch.tensor(x, **f64)


def test_chamfer_2d_by_hand_with_a_hidden_point_down_weighted():
    pts, mask = t64([[0.0, 0], [2, 0]]), t64([[0.0, 1]])
    # points -> mask: 1 and 5; mask -> points: 1
    assert torch.isclose(L.chamfer_2d(pts, mask), t64(3.0 + 1.0))
    w = t64([1.0, 0.05])  # the second point hidden
    assert torch.isclose(L.chamfer_2d(pts, mask, w), t64((1 + 0.05 * 5) / 1.05 + 1))
    assert torch.isclose(L.chamfer_2d(pts, mask, scale=2.0), t64(4.0 / 4))
    padded = torch.cat([mask, t64([[100.0, 100]])])  # padding is not a mask pixel
    assert torch.isclose(L.chamfer_2d(pts, padded, target_valid=torch.tensor([True, False])), t64(4.0))
    assert L.chamfer_2d(pts, mask[:0]) == 0
    g = torch.rand(5, 2, **f64).requires_grad_()
    target, w = torch.rand(7, 2, **f64) * 3, torch.rand(5, **f64)
    assert gradcheck(lambda p: L.chamfer_2d(p, target, w, scale=1.5), (g,))
    # a margin of half a pixel: distances 1 and sqrt(5) less 0.5; under the margin, nothing
    m = 0.5
    assert torch.isclose(L.chamfer_2d(pts, mask, margin=m), t64(((1 - m) ** 2 + (5 ** 0.5 - m) ** 2) / 2 + (1 - m) ** 2))
    assert L.chamfer_2d(t64([[0.3, 0.2]]), t64([[0.0, 0]]), margin=m) == 0
    assert torch.isclose(L.chamfer_2d(pts, mask, scale=2.0, margin=m), L.chamfer_2d(pts, mask, margin=m) / 4)
    assert gradcheck(lambda p: L.chamfer_2d(p, target, w, scale=1.5, margin=0.2), (g,))


def test_part_chamfer_averages_the_parts_the_masks_show():
    pts = t64([[0.0, 0], [2, 0], [10, 0]])
    part = torch.tensor([1, 1, 2])
    target = t64([[0.0, 1], [10, 2], [5, 5], [50, 50]])
    labels = torch.tensor([1, 2, 0, 3])  # background, and a part the template lacks: ignored
    # part 1: 3 + 1 (as above); part 2: 4 + 4
    assert torch.isclose(L.part_chamfer(pts, part, target, labels), t64((4.0 + 8.0) / 2))
    assert L.part_chamfer(pts, part, target[2:], labels[2:]) == 0
    g = torch.rand(6, 2, **f64).requires_grad_()
    tgt, lab = torch.rand(8, 2, **f64), torch.tensor([1, 2, 1, 2, 1, 2, 0, 1])
    assert gradcheck(lambda p: L.part_chamfer(p, torch.tensor([1, 1, 1, 2, 2, 2]), tgt, lab), (g,))


def test_correspondence_l2_keeps_the_confident_ones():
    pts, target = t64([[0.0, 0], [0, 0], [5, 5]]), t64([[3.0, 4], [6, 8], [0, 0]])
    conf = t64([0.9, 0.4, 0.6])
    assert torch.isclose(L.correspondence_l2(pts, target, conf), t64((5 + math.sqrt(50)) / 2))
    assert torch.isclose(L.correspondence_l2(pts, target, conf, weight=t64([1.0, 1, 0]), scale=5.0), t64(1.0))
    assert L.correspondence_l2(pts, target, conf * 0) == 0
    g = torch.rand(4, 2, **f64).requires_grad_()
    target = torch.rand(4, 2, **f64) + 2
    assert gradcheck(lambda p: L.correspondence_l2(p, target, t64([0.9, 0.8, 0.7, 0.1])), (g,))


def test_track_l2_follows_the_nearest_visible_vertex():
    proj_a = t64([[0.0, 0], [10, 0], [1, 0]])
    visible = torch.tensor([True, True, False])  # vertex 2 is nearer the first track but hidden
    proj_b = t64([[1.0, 1], [10, 5], [100, 100]])
    track_a, track_b = t64([[0.9, 0], [9, 0], [1, 0]]), t64([[1.0, 2], [13, 9], [0, 0]])
    valid = torch.tensor([True, True, False])
    assert torch.isclose(L.track_l2(proj_a, proj_b, visible, track_a, track_b, valid), t64((1 + 5) / 2))
    assert torch.isclose(L.track_l2(proj_a, proj_b, visible, track_a, track_b, valid, scale=2.0), t64(1.5))
    assert L.track_l2(proj_a, proj_b, visible, track_a, track_b, valid & False) == 0
    g = (torch.rand(6, 2, **f64) * 10).requires_grad_()
    pa, ta, tb = torch.rand(6, 2, **f64) * 10, torch.rand(4, 2, **f64) * 10, torch.rand(4, 2, **f64) * 10
    assert gradcheck(lambda pb: L.track_l2(pa, pb, torch.ones(6, dtype=torch.bool), ta, tb,
                                           torch.ones(4, dtype=torch.bool)), (g,))


def test_laplacian_is_zero_for_a_shift_and_one_for_a_bump_on_a_path():
    edges = torch.tensor([[0, 1], [1, 2]])
    bump = t64([[0.0, 0, 0], [1, 0, 0], [0, 0, 0]])
    # vertex 0: |0 - 1|^2, vertex 1: |1 - 0|^2, vertex 2: |0 - 1|^2
    assert torch.isclose(L.laplacian(bump, edges), t64(1.0))
    assert torch.isclose(L.laplacian(t64([[0.3, -1, 2]]).expand(3, 3), edges), t64(0.0))
    lonely = torch.cat([bump, t64([[5.0, 5, 5]])])  # a vertex without edges is not counted
    assert torch.isclose(L.laplacian(lonely, edges), t64(1.0))
    g = torch.rand(4, 3, **f64).requires_grad_()
    assert gradcheck(lambda d: L.laplacian(d, torch.tensor([[0, 1], [1, 2], [2, 3], [3, 0], [0, 2]])), (g,))


def test_acceleration_by_hand_and_zero_for_uniform_motion():
    x = t64([[0.0, 0], [1, 0], [3, 1], [6, 1]])  # second differences (1, 1) and (1, -1)
    assert torch.isclose(L.acceleration(x), t64(2.0))
    assert L.acceleration(t64([[0.0, 1], [2, 3], [4, 5]])) == 0  # uniform: no acceleration
    assert L.acceleration(x[:2]) == 0
    g = torch.rand(5, 3, **f64).requires_grad_()
    assert gradcheck(L.acceleration, (g,))


def test_rest_pose_by_hand_and_gradcheck():
    theta = torch.zeros(2, 3, 3, **f64)
    theta[0, 1, 2], theta[1, 0, 0], theta[1, 2, 1] = 0.5, -1.0, 2.0
    assert float(L.rest_pose(theta)) == pytest.approx((0.25 + (1.0 + 4.0)) / 2)  # per frame summed, frames averaged
    assert float(L.rest_pose(torch.zeros(4, 2, 3, **f64))) == 0.0
    assert gradcheck(L.rest_pose, (torch.randn(2, 3, 3, **f64).requires_grad_(),))


def test_floor_contact_by_hand_and_gradcheck():
    # the lowest of each frame: 0 (touching), 0.5 (floating), -0.2 (sunk); far vertices do not count
    h = torch.tensor([[0.0, 3, 4], [0.5, 2, 9], [-0.2, 1, 1]], **f64)
    assert float(L.floor_contact(h, tau=1e-4)) == pytest.approx((0 + 0.25 + 0.04) / 3, abs=1e-6)
    # two vertices tied at 0.5: the soft minimum is 0.5 - tau log 2
    assert float(L.floor_contact(torch.tensor([[0.5, 0.5]], **f64), tau=0.1)) == pytest.approx((0.5 - 0.1 * math.log(2)) ** 2)
    assert gradcheck(lambda x: L.floor_contact(x, tau=0.3), (torch.randn(2, 5, **f64).requires_grad_(),))
