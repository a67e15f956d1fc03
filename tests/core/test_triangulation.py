import cv2
import numpy as np
import pytest
import torch

from animrecon.core import triangulation as tri
from animrecon.core.cameras import project
from tests.core.test_metrics import ring_cameras


def setup(n_points=50, T=None, seed=0, dist=True):
    cams = ring_cameras(5, radius=2.0)
    g = np.random.default_rng(seed)
    if dist:
        cams["dist"] = np.tile([0.05, -0.02, 0.001, 0.0005, 0.0], (5, 1))
    if T is None:
        X = g.uniform(-0.3, 0.3, (n_points, 3))
    else:  # smooth trajectories (T, K, 3)
        t = np.arange(T)[:, None, None] / 50
        X = 0.2 * np.sin(2 * np.pi * (0.5 + g.uniform(0, 1, (1, n_points, 3))) * t + g.uniform(0, 6, (1, n_points, 3)))
    f = lambda a: torch.as_tensor(a, dtype=torch.float64)  # noqa: E731
    K, d, R, t_ = (f(cams[k]) for k in ("K", "dist", "R", "t"))
    Rt = torch.cat([R, t_[..., None]], -1)
    return cams, f(X), project_all(f(X), K, d, Rt), K, d, Rt, K[:, 0, 0]


def project_all(X, K, d, Rt):
    """(..., 3) -> (C, ..., 2), camera by camera."""
    return torch.stack([project(X, K[c], d[c], Rt[c, :, :3], Rt[c, :, 3]) for c in range(len(K))])


def normalized(uv, K, d):
    return tri.normalized_observations(uv, K, d).movedim(0, -2)  # (..., C, 2)


def test_dlt_exact_on_clean_data_and_matches_opencv():
    cams, X, uv, K, d, Rt, f = setup()
    xn = normalized(uv, K, d)
    Xd = tri.dlt(Rt, xn, torch.ones(xn.shape[:-1], dtype=torch.float64))
    np.testing.assert_allclose(Xd.numpy(), X.numpy(), atol=1e-9)
    # OpenCV's two-view triangulation on the same undistorted points
    P0, P1 = Rt[0].numpy(), Rt[1].numpy()
    Xh = cv2.triangulatePoints(P0, P1, xn[:, 0].numpy().T, xn[:, 1].numpy().T)
    w = torch.zeros(xn.shape[:-1], dtype=torch.float64)
    w[:, :2] = 1
    np.testing.assert_allclose(tri.dlt(Rt, xn, w).numpy(), (Xh[:3] / Xh[3]).T, atol=1e-9)


def test_dlt_needs_two_views():
    cams, X, uv, K, d, Rt, f = setup(3)
    w = torch.zeros(3, 5, dtype=torch.float64)
    w[0, :2] = 1
    w[1, 0] = 1
    Xd = tri.dlt(Rt, normalized(uv, K, d), w)
    assert torch.isfinite(Xd[0]).all() and torch.isnan(Xd[1:]).all()


def test_ransac_and_robust_reject_a_gross_outlier():
    cams, X, uv, K, d, Rt, f = setup(40)
    bad = uv.clone()
    bad[2, :, 0] += 80  # camera 3 is off by 80 px everywhere
    xn = normalized(bad, K, d)
    conf = torch.ones(xn.shape[:-1], dtype=torch.float64)
    assert (tri.dlt(Rt, xn, conf) - X).norm(dim=-1).max() > 0.01
    Xr, inl = tri.ransac_dlt(Rt, f, xn, conf)
    np.testing.assert_allclose(Xr.numpy(), X.numpy(), atol=1e-8)
    assert not inl[:, 2].any() and inl[:, [0, 1, 3, 4]].all()
    # an M-estimator keeps a tiny weight on the outlier (Cauchy: 1 / (1 + (80/3)^2))
    np.testing.assert_allclose(tri.robust_dlt(Rt, f, xn, conf).numpy(), X.numpy(), atol=1e-3)


@pytest.mark.parametrize("kernel", ["l2", "huber", "cauchy", "soft_l1"])
def test_kernels_match_their_weights(kernel):
    e = torch.linspace(0.01, 20, 50, dtype=torch.float64, requires_grad=True)
    rho = tri.robust_loss(e, 3.0, kernel)
    (grad,) = torch.autograd.grad(rho.sum(), e)
    # IRLS weight = rho'(r) / (2 r)
    np.testing.assert_allclose((grad / (2 * e)).detach().numpy(), tri.robust_weights(e.detach(), 3.0, kernel).numpy(), rtol=1e-6)
    assert float(tri.robust_loss(torch.tensor(0.5, dtype=torch.float64), 3.0, kernel)) == pytest.approx(0.25, rel=0.02)


def test_bpst_beats_per_frame_triangulation_on_noisy_smooth_data():
    cams, X, uv, K, d, Rt, f = setup(6, T=120, seed=2)
    g = torch.Generator().manual_seed(0)
    noisy = uv + 1.0 * torch.randn(uv.shape, generator=g, dtype=torch.float64)
    xn = normalized(noisy, K, d)  # (T, K, C, 2)
    conf = torch.ones(xn.shape[:-1], dtype=torch.float64)
    conf[10:20, 2, :4] = 0  # keypoint 2 seen by one camera only for 10 frames
    X0, inl = tri.ransac_dlt(Rt, f, xn, conf)
    assert torch.isnan(X0[10:20, 2]).all()
    segs = torch.tensor([[0, 1]])
    # a rigid pair for the segment term
    X = X.clone()
    X[:, 1] = X[:, 0] + torch.tensor([0.05, 0.0, 0.0], dtype=torch.float64)
    uv2 = project_all(X, K, d, Rt)
    xn = normalized(uv2 + 1.0 * torch.randn(uv.shape, generator=g, dtype=torch.float64), K, d)
    X0, inl = tri.ransac_dlt(Rt, f, xn, conf)
    res = tri.bpst(Rt, f, xn, conf * inl, X0, segs, lambda_t=10.0, lambda_s=10.0, max_iter=200)
    err0 = (X0 - X).norm(dim=-1)
    err = (res.points - X).norm(dim=-1)
    assert float(err.mean()) < 0.6 * float(err0.nanmean())
    assert res.filled[10:20, 2].all() and torch.isfinite(res.points[10:20, 2]).all()
    assert float(err[10:20, 2].max()) < 0.02  # filled from the neighbours in time
    L = tri.segment_lengths(res.points, segs)
    assert float(L.std()) < 0.2 * float(tri.segment_lengths(X0, segs).std())
    assert float(res.lengths[0]) == pytest.approx(0.05, rel=0.02)


def test_interpolate_missing():
    X = torch.tensor([[[0.0, 0, 0]], [[np.nan] * 3], [[2.0, 2, 2]]], dtype=torch.float64)
    np.testing.assert_allclose(tri.interpolate_missing(X)[1, 0].numpy(), [1, 1, 1])


def test_smooth_windows_join_only_evenly_spaced_close_frames():
    frames = np.array([0, 1, 2, 3, 5, 6, 27, 72, 73])
    np.testing.assert_array_equal(tri.smooth_windows(frames, 1), [1, 1, 1, 0, 1, 0, 0, 1])
    np.testing.assert_array_equal(tri.smooth_windows(frames, 2), [1, 1, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(tri.smooth_windows(frames, 2, max_gap=2), [1, 1, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(tri.smooth_windows(np.array([0, 2, 4, 6]), 2, max_gap=2), [1, 1])


def test_labelled_frames_with_gaps_triangulate_as_well_as_per_frame_dlt():
    """Labelled frames far apart (27, 72, 168, ...): told their frame numbers, BPST does not tie
    unrelated poses together and is at least as good as linear triangulation frame by frame;
    taken as consecutive (the old behaviour) it smooths them towards each other."""
    cams, X, uv, K, d, Rt, f = setup(12, T=400, seed=3)
    g = np.random.default_rng(1)
    labelled = np.sort(g.choice(np.arange(10, 400), 25, replace=False))
    X, uv = X[labelled], uv[:, labelled]
    noisy = uv + torch.as_tensor(g.normal(0, 1.0, uv.shape))
    xn = normalized(noisy, K, d)
    conf = torch.ones(xn.shape[:-1], dtype=torch.float64)
    X0, _ = tri.ransac_dlt(Rt, f, xn, conf)
    err = lambda P: float((P - X).norm(dim=-1).mean())  # noqa: E731
    told = tri.bpst(Rt, f, xn, conf, X0, lambda_t=1.0, lambda_s=0, frames=labelled).points
    blind = tri.bpst(Rt, f, xn, conf, X0, lambda_t=1.0, lambda_s=0).points
    assert err(told) <= 1.02 * err(X0), (err(told), err(X0))
    assert err(blind) > 1.5 * err(X0), (err(blind), err(X0))  # the test can fail: smoothing across gaps hurts


def test_the_temporal_weight_follows_the_motion():
    """Cross-validated lambda_t: light for fast motion, heavy for slow, and close to the best
    fixed weight of a sweep on each."""
    out = {}
    for name, slow_down in (("fast", 1), ("slow", 40)):
        cams, X, uv, K, d, Rt, f = setup(10, T=80, seed=4)
        X = X.mean(0) + (X - X.mean(0)) / slow_down  # the same paths, 40 times slower and smaller
        uv = project_all(X, K, d, Rt)
        g = np.random.default_rng(0)
        xn = normalized(uv + torch.as_tensor(g.normal(0, 1.0, uv.shape)), K, d)
        conf = torch.ones(xn.shape[:-1], dtype=torch.float64)
        X0, _ = tri.ransac_dlt(Rt, f, xn, conf)
        lam, scores = tri.choose_temporal_weight(Rt, f, xn, conf, X0, 1.0)
        errs = {v: float((tri.bpst(Rt, f, xn, conf, X0, lambda_t=v).points - X).norm(dim=-1).mean())
                for v in (0.0, 0.01, 0.1, 1.0, 10.0, 100.0)}
        chosen = float((tri.bpst(Rt, f, xn, conf, X0, lambda_t=lam).points - X).norm(dim=-1).mean())
        assert chosen <= 1.15 * min(errs.values()), (name, lam, chosen, errs)
        out[name] = lam
    assert out["slow"] > 10 * out["fast"], out
