"""The 2DGS rasterizer against a direct per-pixel evaluation of every splat (no culling),
its gradients (gradcheck), and a splat seen edge-on."""

import importlib.util
import math

import numpy as np
import pytest
import torch
from torch.autograd import gradcheck

from animrecon.core.rotations import quat_wxyz_to_matrix
from animrecon.render.splats import ALPHA_MAX, ALPHA_MIN, LOWPASS_SIGMA, Splats, render_splats
from tests.helpers import pinhole

f64 = dict(dtype=torch.float64)


def scene(G=25, seed=0):
    g = torch.Generator().manual_seed(seed)
    means = torch.randn(G, 3, generator=g, **f64) * 0.25
    quats = torch.randn(G, 4, generator=g, **f64)
    scales = torch.rand(G, 2, generator=g, **f64) * 0.08 + 0.02
    op = torch.rand(G, generator=g, **f64) * 0.7 + 0.2
    col = torch.rand(G, 3, generator=g, **f64)
    K = torch.tensor([[[40.0, 0, 15.5], [0, 40.0, 11.5], [0, 0, 1]]], **f64)
    R = torch.eye(3, **f64)[None]
    t = torch.tensor([[0.0, 0.0, 2.0]], **f64)
    return Splats(means, quats, scales, op, col), K, R, t, (32, 24)


def direct(splats, K, R, t, size, bg):
    """Every splat at every pixel, in a Python loop: the definition in the module doc."""
    W, H = size
    Rs = quat_wxyz_to_matrix(splats.quats / splats.quats.norm(dim=-1, keepdim=True))
    pc = splats.means @ R[0].T + t[0]
    Rc = R[0] @ Rs
    order = torch.argsort(pc[:, 2])
    rgb = torch.zeros(H, W, 3, **f64)
    alpha = torch.zeros(H, W, **f64)
    for y in range(H):
        for x in range(W):
            d = torch.tensor([(x - K[0, 0, 2]) / K[0, 0, 0], (y - K[0, 1, 2]) / K[0, 1, 1], 1.0], **f64)
            T, c = 1.0, torch.zeros(3, **f64)
            for k in order.tolist():
                n = Rc[k, :, 2]
                tau = (pc[k] @ n) / (d @ n)
                xk = tau * d - pc[k]
                u = (xk @ Rc[k, :, 0]) / splats.scales[k, 0]
                v = (xk @ Rc[k, :, 1]) / splats.scales[k, 1]
                g3 = math.exp(-0.5 * float(u * u + v * v))
                cx = K[0, 0, 0] * pc[k, 0] / pc[k, 2] + K[0, 0, 2]
                cy = K[0, 1, 1] * pc[k, 1] / pc[k, 2] + K[0, 1, 2]
                g2 = math.exp(-float((x - cx) ** 2 + (y - cy) ** 2) / (2 * LOWPASS_SIGMA ** 2))
                a = min(ALPHA_MAX, float(splats.opacities[k]) * max(g3, g2))
                z = float(tau) if g3 >= g2 else float(pc[k, 2])
                if a < ALPHA_MIN or z <= 1e-3:
                    continue
                c = c + T * a * splats.colors[k]
                T *= 1 - a
            rgb[y, x] = c + T * torch.as_tensor(bg, **f64)
            alpha[y, x] = 1 - T
    return rgb, alpha


def test_alpha_and_colour_match_a_direct_evaluation():
    splats, K, R, t, size = scene()
    out = render_splats(splats, pinhole(K, R, t, size), background=(0.2, 0.3, 0.4))
    rgb, alpha = direct(splats, K, R, t, size, (0.2, 0.3, 0.4))
    assert out.pairs > 0
    # culling drops only pairs below 1/255 (their compositing changes a pixel by less than that)
    np.testing.assert_allclose(out.alpha[0].numpy(), alpha.numpy(), atol=2e-3)
    np.testing.assert_allclose(out.rgb[0].numpy(), rgb.numpy(), atol=2e-3)
    assert (out.alpha > 0.5).any() and out.depth is not None and torch.isfinite(out.distortion).all()


def test_any_number_of_channels_composites_like_colour():
    splats, K, R, t, size = scene()
    g = torch.Generator().manual_seed(5)
    extra = torch.rand(len(splats.means), 4, generator=g, **f64)
    wide = Splats(splats.means, splats.quats, splats.scales, splats.opacities, torch.cat([splats.colors, extra], 1))
    bg = torch.tensor([0.2, 0.3, 0.4, 1.0, 0.0, 0.0, 0.5], **f64)
    out = render_splats(wide, pinhole(K, R, t, size), background=bg, extras=False)
    assert out.rgb.shape == (1, size[1], size[0], 7)
    for cols in (slice(0, 3), slice(3, 6), slice(4, 7)):
        one = render_splats(Splats(splats.means, splats.quats, splats.scales, splats.opacities, wide.colors[:, cols]),
                            pinhole(K, R, t, size), background=bg[cols], extras=False)
        torch.testing.assert_close(out.rgb[..., cols], one.rgb)


def test_gradients_of_a_few_splats():
    splats, K, R, t, size = scene(G=4, seed=3)
    size = (16, 12)
    K = K.clone()
    K[0, :2] *= 0.5

    def f(means, scales, op, col):
        out = render_splats(Splats(means, splats.quats, scales, op, col), pinhole(K, R, t, size), extras=False)
        return out.rgb.sum(-1) + out.alpha

    args = tuple(x.clone().requires_grad_() for x in (splats.means, splats.scales, splats.opacities, splats.colors))
    assert gradcheck(f, args, eps=1e-6, atol=1e-5)


def test_a_splat_seen_edge_on_has_finite_gradients():
    means = torch.zeros(1, 3, **f64, requires_grad=True)
    # the disc's normal along x: the camera (looking along +z) sees it edge-on
    quats = torch.tensor([[math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0]], **f64, requires_grad=True)
    scales = torch.tensor([[0.1, 0.1]], **f64, requires_grad=True)
    splats = Splats(means, quats, scales, torch.tensor([0.9], **f64), torch.ones(1, 3, **f64))
    K = torch.tensor([[[40.0, 0, 15.5], [0, 40.0, 15.5], [0, 0, 1]]], **f64)
    out = render_splats(splats, pinhole(K, torch.eye(3, **f64)[None], torch.tensor([[0.0, 0, 2]], **f64), (32, 32)))
    assert out.alpha.max() > 0.5  # the low-pass keeps it visible
    (out.rgb.sum() + out.depth.sum() + out.normal.sum() + out.distortion.sum()).backward()
    for x in (means, quats, scales):
        assert torch.isfinite(x.grad).all()


@pytest.mark.skipif(not torch.cuda.is_available() or importlib.util.find_spec("gsplat") is None,
                    reason="gsplat's 2DGS rasterizer runs on CUDA only")
def test_gsplat_agrees_with_the_torch_path():
    splats, K, R, t, size = scene(G=200, seed=4)
    cuda = Splats(*(x.float().cuda() for x in (splats.means, splats.quats, splats.scales, splats.opacities,
                                                  splats.colors)))
    cams = pinhole(K.float().cuda(), R.float().cuda(), t.float().cuda(), size)
    ours = render_splats(cuda, cams, background=(1.0, 1.0, 1.0), backend="torch")
    theirs = render_splats(cuda, cams, background=(1.0, 1.0, 1.0), backend="gsplat")
    # the two low-pass filters differ a little at splat rims: compare on average, and where solid
    assert float((ours.alpha - theirs.alpha).abs().mean()) < 0.02
    assert float((ours.rgb - theirs.rgb).abs().mean()) < 0.02
    solid = (ours.alpha > 0.9) & (theirs.alpha > 0.9)
    assert float((ours.depth - theirs.depth).abs()[solid].median()) < 0.02
    assert float((ours.normal - theirs.normal).norm(dim=-1)[solid].median()) < 0.05
