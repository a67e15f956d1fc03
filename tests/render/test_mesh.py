import numpy as np
import torch

from animrecon.render.mesh import soft_silhouette
from tests.core.test_metrics import ring_cameras


def cams(n=3, size=64, f=120.0):
    c = ring_cameras(n, radius=3.0)
    c["K"][:, 0, 0] = c["K"][:, 1, 1] = f
    c["K"][:, 0, 2] = c["K"][:, 1, 2] = (size - 1) / 2
    return {k: torch.as_tensor(v) for k, v in c.items()}


def box(scale=1.0):
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=2, radius=0.5 * scale)
    return torch.as_tensor(m.vertices), torch.as_tensor(m.faces, dtype=torch.long)


def test_small_sigma_matches_the_hard_ray_cast_silhouette():
    from animrecon.synth.bee import build_bee
    from animrecon.synth.render import RayRenderer
    from animrecon.synth.rig import ring_rig

    t = build_bee()
    c = ring_rig(6, (128, 128), np.random.default_rng(0), target=(0.0, 0.0, -2.0))
    hard = RayRenderer(c, t.faces.numpy(), t.vertex_colors.numpy(), t.part_labels.numpy()).render(t.vertices.numpy()).mask
    f = lambda k: torch.as_tensor(c[k])  # noqa: E731
    soft = soft_silhouette(t.vertices, t.faces, f("K"), f("dist"), f("R"), f("t"), (128, 128), sigma=1e-3)
    S = soft.numpy() > 0.5
    assert (S & hard).sum() / (S | hard).sum() >= 0.99


def test_views_batched_equal_single_views():
    V, F = box()
    c = cams(3)
    all_views = soft_silhouette(V, F, c["K"], c["dist"], c["R"], c["t"], (64, 64), sigma=2.0)
    for i in range(3):
        one = soft_silhouette(V, F, c["K"][i:i + 1], c["dist"][i:i + 1], c["R"][i:i + 1], c["t"][i:i + 1], (64, 64), sigma=2.0)
        torch.testing.assert_close(one[0], all_views[i])
    assert all_views.max() > 0.99 and all_views.min() < 1e-3


def test_gradcheck_float64():
    V = torch.tensor([[0.0, 0, 0], [0.4, 0.05, 0], [0.1, 0.45, 0.05], [0.15, 0.1, 0.4]], dtype=torch.float64)
    F = torch.tensor([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    c = cams(1, size=16, f=30.0)

    def f(v):
        return soft_silhouette(v, F, c["K"], c["dist"], c["R"], c["t"], (16, 16), sigma=4.0)

    assert torch.autograd.gradcheck(f, (V.clone().requires_grad_(),), eps=1e-6, atol=1e-5)


def test_gradient_descent_pulls_the_mesh_onto_a_target_mask():
    V, F = box()
    c = cams(3)
    target = soft_silhouette(V + torch.tensor([0.25, -0.15, 0.1], dtype=torch.float64), F, c["K"], c["dist"],
                             c["R"], c["t"], (64, 64), sigma=1e-3).detach() > 0.5
    shift = torch.zeros(3, dtype=torch.float64, requires_grad=True)
    opt = torch.optim.Adam([shift], lr=0.02)

    def iou():
        s = soft_silhouette(V + shift, F, c["K"], c["dist"], c["R"], c["t"], (64, 64), sigma=1e-3) > 0.5
        return float((s & target).sum() / (s | target).sum())

    before = iou()
    for _ in range(60):
        opt.zero_grad()
        s = soft_silhouette(V + shift, F, c["K"], c["dist"], c["R"], c["t"], (64, 64), sigma=2.0)
        ((s - target.double()) ** 2).mean().backward()
        opt.step()
    after = iou()
    assert after > before + 0.1 and after > 0.9


def test_nothing_in_view_is_empty():
    V, F = box()
    c = cams(1)
    far = V + torch.tensor([0.0, 0.0, 100.0], dtype=torch.float64)  # behind camera 0? far away: tiny
    s = soft_silhouette(V * 0 + torch.tensor([50.0, 50.0, 50.0], dtype=torch.float64), F, c["K"], c["dist"], c["R"], c["t"], (64, 64))
    assert s.shape == (1, 64, 64) and float(s.max()) < 1e-3
    assert torch.isfinite(soft_silhouette(far, F, c["K"], c["dist"], c["R"], c["t"], (64, 64))).all()
