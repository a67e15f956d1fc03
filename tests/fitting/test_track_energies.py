"""track-gs' energy terms on tiny images: values by hand and gradients (gradcheck)."""

import math
from types import SimpleNamespace

import torch
from torch.autograd import gradcheck

from animrecon.fitting.track import Views, normal_consistency, part_cross_entropy, photometric
from tests.helpers import pinhole

f64 = dict(dtype=torch.float64)


def views(images, masks, K=None):
    C = len(images)
    K = torch.eye(3, **f64).expand(C, 3, 3) if K is None else K
    cams = pinhole(K, torch.eye(3, **f64).expand(C, 3, 3), torch.zeros(C, 3, **f64), (images.shape[2], images.shape[1]))
    return Views(cams, images, masks, torch.ones(3, **f64))


def test_photometric_by_hand():
    # one 2x2 view: colour off by 0.1 everywhere, alpha off by 0.5 on one pixel
    img, mask = torch.zeros(1, 2, 2, 3, **f64), torch.zeros(1, 2, 2, **f64)
    alpha = mask.clone()
    alpha[0, 0, 0] = 0.5
    render = SimpleNamespace(rgb=img + 0.1, alpha=alpha)
    # mean over 4 channels x 4 pixels of |diff| x (1, 1, 1, 3 w_mask), times 4/3
    w_mask = 0.5
    expected = (3 * 4 * 0.1 + 3 * w_mask * 0.5) / 16 * 4 / 3
    assert math.isclose(float(photometric(render, views(img, mask), w_mask)), expected, rel_tol=1e-12)
    # a pyramid of two levels averages the 8x8 level and its 2x2-pooled 4x4 level; a uniform
    # offset is the same at both
    img8, mask8 = torch.zeros(1, 8, 8, 3, **f64), torch.ones(1, 8, 8, **f64)
    render8 = SimpleNamespace(rgb=img8 + 0.2, alpha=mask8.clone())
    one = float(photometric(render8, views(img8, mask8), 1.0))
    assert math.isclose(one, 3 * 0.2 / 4 * 4 / 3, rel_tol=1e-12)
    assert math.isclose(float(photometric(render8, views(img8, mask8), 1.0, levels=2)), one, rel_tol=1e-12)


def test_photometric_gradcheck():
    img, mask = torch.rand(2, 4, 4, 3, **f64), (torch.rand(2, 4, 4, **f64) > 0.5).to(torch.float64)
    v = views(img, mask)

    def f(rgb, alpha):
        return photometric(SimpleNamespace(rgb=rgb, alpha=alpha), v, 0.7, levels=2)

    # away from the L1 kink: renders offset from the targets
    assert gradcheck(f, ((img + 0.3).requires_grad_(), (mask * 0.5 + 0.2).requires_grad_()))


def test_normal_consistency_of_a_plane():
    """A plane z = 2 + 0.5 x in the camera frame: its depth's normals are (0.5, 0, -1)/|.|
    (towards the camera); rendered normals that agree score 0, normals along the optical axis
    score 1 - cos of the tilt."""
    H = W = 6
    K = torch.tensor([[[4.0, 0, 2.5], [0, 4.0, 2.5], [0, 0, 1]]], **f64)
    ys, xs = torch.meshgrid(torch.arange(H, **f64), torch.arange(W, **f64), indexing="ij")
    # depth of the plane along each pixel's ray: z = 2 + 0.5 x with x = (u - cx) / f z
    u = (xs - 2.5) / 4.0
    depth = (2.0 / (1 - 0.5 * u))[None]
    n_true = torch.tensor([0.5, 0.0, -1.0], **f64) / math.sqrt(1.25)
    alpha = torch.ones(1, H, W, **f64)
    v = views(torch.zeros(1, H, W, 3, **f64), torch.ones(1, H, W, **f64), K)
    agree = SimpleNamespace(depth=depth, normal=n_true.expand(1, H, W, 3), alpha=alpha)
    assert float(normal_consistency(agree, v)) < 1e-9
    axis = SimpleNamespace(depth=depth, normal=torch.tensor([0.0, 0.0, -1.0], **f64).expand(1, H, W, 3), alpha=alpha)
    assert math.isclose(float(normal_consistency(axis, v)), 1 - 1 / math.sqrt(1.25), rel_tol=1e-9)
    # pixels the splats do not cover (alpha <= 0.5) do not count
    empty = SimpleNamespace(depth=depth, normal=axis.normal, alpha=alpha * 0.2)
    assert float(normal_consistency(empty, v)) == 0.0


def test_part_cross_entropy_by_hand_and_gradcheck():
    probs = torch.tensor([[[[0.7, 0.2, 0.1], [0.1, 0.1, 0.8]]]], **f64)  # (1, 1, 2, 3)
    labels = torch.tensor([[[0, 2]]])
    assert math.isclose(float(part_cross_entropy(probs, labels)), -(math.log(0.7) + math.log(0.8)) / 2)
    unknown = torch.tensor([[[0, -1]]])  # -1: no label, not counted
    assert math.isclose(float(part_cross_entropy(probs, unknown)), -math.log(0.7))
    assert gradcheck(lambda p: part_cross_entropy(p, labels), (probs.clone().requires_grad_(),))
