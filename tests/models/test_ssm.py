"""The shape-model pieces against independent references: GPA undoes known similarities, PCA
reconstructs, leave-one-out generalization equals a naive refit, the pose prior is the sample
covariance, and SSDR (py-dem-bones) recovers the weights that made a skinned animation."""

import numpy as np
import torch

from animrecon.core.rotations import random_rotvec, rotvec_to_matrix
from animrecon.models import ssm as S


def population(M=8, N=60, seed=0):
    rng = np.random.default_rng(seed)
    base = rng.normal(size=(N, 3)) * [3.0, 1.0, 1.0]
    modes = rng.normal(size=(2, N, 3))
    coef = rng.normal(size=(M, 2)) * [0.3, 0.1]
    return base, base + np.einsum("mc,cnk->mnk", coef, modes), rng


def test_gpa_undoes_similarities_and_keeps_the_reference_frame():
    base, shapes, rng = population()
    R = rotvec_to_matrix(random_rotvec(len(shapes), generator=torch.Generator().manual_seed(1))).numpy()
    s = rng.uniform(0.8, 1.2, len(shapes))
    t = rng.normal(size=(len(shapes), 3))
    moved = s[:, None, None] * shapes @ R.transpose(0, 2, 1) + t[:, None]
    size = lambda x: np.linalg.norm(x - x.mean(-2, keepdims=True), axis=(-1, -2))  # noqa: E731
    a = S.gpa(moved, base, scale=True)
    b = S.gpa(shapes, base, scale=True)
    # the same alignment whatever the shapes' poses (sizes return to the inputs' mean size)
    unit = lambda x: (x - x.mean(-2, keepdims=True)) / size(x).mean()  # noqa: E731
    np.testing.assert_allclose(unit(a), unit(b), atol=1e-6)
    assert abs(size(a.mean(0)) / size(moved).mean() - 1) < 0.01  # world units kept
    assert np.linalg.norm(a.mean(0) - base) < np.linalg.norm(moved.mean(0) - base)
    rigid = S.gpa(moved, base, scale=False)
    np.testing.assert_allclose(size(rigid), size(moved), rtol=1e-9)  # without scale, sizes stay


def test_pca_reconstructs_and_generalization_matches_a_naive_refit():
    base, shapes, _ = population(M=7)
    mean, comps, lam, share = S.pca(shapes, n_components=23)
    assert len(lam) == 2  # two modes made the population
    flat = comps.reshape(len(lam), -1)
    rec = mean + ((shapes - mean).reshape(len(shapes), -1) @ flat.T @ flat).reshape(shapes.shape)
    np.testing.assert_allclose(rec, shapes, atol=1e-9)
    assert len(S.pca(shapes, variance=0.5)[2]) == 1 and share[0] > 0.5
    q = S.quality(shapes, 2, samples=10)
    j = 3  # leave shape 3 out, refit, project with one component
    rest = np.delete(shapes, j, 0)
    m = rest.mean(0)
    _, _, vt = np.linalg.svd((rest - m).reshape(len(rest), -1), full_matrices=False)
    d = (shapes[j] - m).reshape(-1)
    r = m + (vt[0] * (vt[0] @ d)).reshape(m.shape)
    naive = np.linalg.norm(r - shapes[j], axis=1).mean()
    loo = []
    for k in range(len(shapes)):
        rest = np.delete(shapes, k, 0)
        m = rest.mean(0)
        _, _, vt = np.linalg.svd((rest - m).reshape(len(rest), -1), full_matrices=False)
        d = (shapes[k] - m).reshape(-1)
        loo.append(np.linalg.norm(m + (vt[0] * (vt[0] @ d)).reshape(m.shape) - shapes[k], axis=1).mean())
    assert naive == loo[j]
    np.testing.assert_allclose(q["generalization"][0], np.mean(loo), rtol=1e-9)
    assert q["compactness"][-1] == 1.0 and q["specificity"].shape == (2,)


def test_pose_prior_is_the_sample_covariance():
    rng = np.random.default_rng(0)
    theta = rng.normal(size=(50, 2, 3))
    free = np.array([[False] * 3, [True, True, False]])
    mean, cov = S.pose_prior(theta, free, ridge=0.0)
    X = theta.reshape(50, 6)[:, [3, 4]]
    np.testing.assert_allclose(cov[np.ix_([3, 4], [3, 4])], np.cov(X.T), atol=1e-12)
    np.testing.assert_allclose(mean[1, :2], X.mean(0))
    assert cov[0, 0] == 1 and cov[0, 3] == 0 and mean[0].tolist() == [0, 0, 0]


def test_ssdr_recovers_the_weights_of_a_bending_bar():
    n = 120
    x = np.linspace(0, 2, n)
    rest = np.stack([x, 0.1 * np.cos(9 * x), 0.1 * np.sin(9 * x)], 1)
    w1 = np.clip((x - 0.8) / 0.4, 0, 1)  # a soft joint between the two halves
    W = np.stack([1 - w1, w1], 1)
    motions, posed = [], []
    for f in range(8):
        a = 0.15 * (f + 1)
        M = np.tile(np.eye(4), (2, 1, 1))
        c, s = np.cos(a), np.sin(a)
        M[1, :3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
        M[1, :3, 3] = [1, 0, 0] - M[1, :3, :3] @ [1, 0, 0]
        h = np.concatenate([rest, np.ones((n, 1))], 1)
        posed.append(np.einsum("nb,bij,nj->ni", W, M, h)[:, :3])
        motions.append(M)
    faces = np.array([[i, i + 1, i + 2] for i in range(n - 2)])
    got, rmse = S.ssdr_weights(rest[None], np.stack(posed), np.zeros(8, int), np.stack(motions), faces, nnz=2)
    assert rmse < 1e-3 and np.abs(got - W).max() < 0.05
