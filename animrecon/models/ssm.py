"""Statistical shape model of one template's topology (cattle SSM pipeline), no files.

Built from registered meshes of many individuals in the standard pose (same vertices, same
order): generalized Procrustes alignment (:func:`gpa`), then PCA (:func:`pca`). A shape is
``mean + sum_i z_i sqrt(lambda_i) u_i`` with whitened coefficients z (the shape prior is
N(0, I) in z) and the joints follow the vertices through the template's joint regressor
(:func:`joint_regressor`), so a reshaped template (:meth:`Template.reshaped`) poses as the
template does. A pose prior (mean, covariance of theta) comes from fitted poses; skinning
weights from one or several individuals in many poses by SSDR (:func:`ssdr_weights`,
py-dem-bones) with the bones moved as the template's hierarchy moves them. Model quality:
compactness, leave-one-out generalization and specificity (:func:`quality`, the ShapeWorks /
scalismo definitions), all in world units of mean vertex distance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from animrecon.core.procrustes import umeyama


@dataclass
class ShapeModel:
    """mean (N, 3); components (C, N, 3), orthonormal as (C, 3N); variances (C,); joint_mean
    (B, 3) and joint_components (C, B, 3) through the joint regressor; weights (N, B) dense or
    None (the template's); pose_mean (B, 3) and pose_cov (3B, 3B) or None."""

    mean: np.ndarray
    components: np.ndarray
    variances: np.ndarray
    joint_mean: np.ndarray
    joint_components: np.ndarray
    weights: np.ndarray | None = None
    pose_mean: np.ndarray | None = None
    pose_cov: np.ndarray | None = None

    @property
    def num_components(self) -> int:
        return len(self.variances)

    def shape(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Rest vertices (N, 3) and joints (B, 3) of whitened coefficients z (C,); differentiable."""
        like = dict(dtype=z.dtype, device=z.device)
        c = z * torch.as_tensor(np.sqrt(self.variances), **like)
        V = torch.as_tensor(self.mean, **like) + torch.einsum("c,cnk->nk", c, torch.as_tensor(self.components, **like))
        J = torch.as_tensor(self.joint_mean, **like) + torch.einsum(
            "c,cbk->bk", c, torch.as_tensor(self.joint_components, **like))
        return V, J


def joint_regressor(template) -> np.ndarray:
    """(B, N): joints as linear functions of the rest vertices. The template's keypoint map
    where its keypoints are its joints (the PIG's J_regressor); otherwise each bone's skinning
    weights, normalised, move its joint with the vertices it drives (see :func:`regress_joints`)."""
    if list(template.keypoint_names) == list(template.bone_names):
        return template.keypoint_map.to_dense().double().cpu().numpy()
    W = template.weights.to_dense().double().cpu().numpy()
    return (W / np.maximum(W.sum(0, keepdims=True), 1e-12)).T


def regress_joints(template, R: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """Joints (..., B, 3) of rest meshes (..., N, 3): ``R V`` for a true regressor (rows of a
    keypoint map), else the template's joints moved by ``R (V - V_template)``."""
    J0 = template.rest_transforms[:, :3, 3].double().cpu().numpy()
    V0 = template.vertices.double().cpu().numpy()
    if list(template.keypoint_names) == list(template.bone_names):
        return np.einsum("bn,...nk->...bk", R, vertices)
    return J0 + np.einsum("bn,...nk->...bk", R, vertices - V0)


def gpa(shapes: np.ndarray, reference: np.ndarray, scale: bool = True, iters: int = 10,
        tol: float = 1e-10) -> np.ndarray:
    """Generalized Procrustes alignment of shapes (M, N, 3): each is aligned (rotation,
    translation and, with ``scale``, size) to the mean until it settles; the result is then
    moved rigidly onto ``reference`` (N, 3) (the template: the model frame) and, when sizes
    were removed, brought back to the shapes' mean centroid size (so the model stays in world
    units). Returns the aligned shapes (M, N, 3)."""
    X = torch.as_tensor(shapes, dtype=torch.float64)
    size = (X - X.mean(1, keepdim=True)).norm(dim=(1, 2))
    mean = X[0].clone()
    for _ in range(iters):
        sim = umeyama(X, mean.expand_as(X), with_scale=scale)
        Y = sim.apply(X)
        new = Y.mean(0)
        if scale:
            centred = new - new.mean(0)
            new = centred / centred.norm() * size.mean() + new.mean(0)
        done = float((new - mean).norm()) < tol * float(size.mean())
        mean = new
        if done:
            break
    if scale:  # back to world units: the aligned shapes' mean has the inputs' mean size
        m = Y.mean(0)
        c = m.mean(0)
        Y = (Y - c) * (size.mean() / (m - c).norm()) + c
    ref = torch.as_tensor(reference, dtype=torch.float64)
    to_ref = umeyama(Y.mean(0)[None], ref[None], with_scale=False)
    return to_ref.apply(Y).numpy()


def pca(aligned: np.ndarray, n_components: int = 23, variance: float = 0.0):
    """mean (N, 3), components (C, N, 3), variances (C,) and the explained share of each
    (C,) of aligned shapes (M, N, 3). C is ``n_components``, or, when ``variance`` > 0, the
    fewest components explaining that share; never more than M - 1."""
    M, N, _ = aligned.shape
    mean = aligned.mean(0)
    A = (aligned - mean).reshape(M, 3 * N)
    _, s, Vt = np.linalg.svd(A, full_matrices=False)
    lam = s ** 2 / max(M - 1, 1)
    keep = lam > lam.max() * 1e-12 if lam.size and lam.max() > 0 else np.zeros(len(lam), bool)
    lam, Vt = lam[keep], Vt[keep]
    share = lam / lam.sum() if lam.size else lam
    C = len(lam)
    if variance > 0:
        C = min(C, int(np.searchsorted(np.cumsum(share), variance - 1e-12) + 1))
    else:
        C = min(C, n_components)
    return mean, Vt[:C].reshape(C, N, 3), lam[:C], share[:C]


def _vertex_error(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.linalg.norm(a - b, axis=-1).mean(-1)


def quality(aligned: np.ndarray, max_components: int, samples: int = 100, seed: int = 0) -> dict:
    """Compactness (cumulative explained variance share), leave-one-out generalization (mean
    vertex error reconstructing each left-out shape) and specificity (mean vertex distance of
    random model shapes to their nearest training shape), each for 1..C components (C <=
    ``max_components``, <= M - 2 for generalization)."""
    M = len(aligned)
    mean, comps, lam, share = pca(aligned, max_components)
    C = len(lam)
    compactness = np.cumsum(share)
    G = min(C, M - 2)
    gen = np.zeros((M, max(G, 0)))
    for j in range(M):
        rest = np.delete(aligned, j, axis=0)
        m_j, P, _, _ = pca(rest, G)
        d = (aligned[j] - m_j).reshape(-1)
        Pf = P.reshape(len(P), -1)
        coef = Pf @ d
        for k in range(1, len(P) + 1):
            rec = m_j + (coef[:k] @ Pf[:k]).reshape(m_j.shape)
            gen[j, k - 1] = _vertex_error(rec, aligned[j])
    rng = np.random.default_rng(seed)
    spec = np.zeros(C)
    flat = comps.reshape(C, -1)
    for k in range(1, C + 1):
        z = rng.standard_normal((samples, k)) * np.sqrt(lam[:k])
        draws = mean + (z @ flat[:k]).reshape(samples, *mean.shape)
        d = np.stack([_vertex_error(draws, a[None]) for a in aligned], 1)  # (samples, M)
        spec[k - 1] = d.min(1).mean()
    return {"components": np.arange(1, C + 1), "compactness": compactness,
            "generalization": gen.mean(0) if M else gen, "generalization_sd": gen.std(0) if M else gen,
            "specificity": spec}


def pose_prior(theta: np.ndarray, free: np.ndarray, ridge: float = 1e-4) -> tuple[np.ndarray, np.ndarray]:
    """Mean (B, 3) and covariance (3B, 3B) of poses theta (M, B, 3); components that are not
    ``free`` (B, 3) (root, locked axes) get mean 0 and unit variance (their term is then 0:
    the fit holds them at 0), and a ``ridge`` keeps the covariance invertible with few poses."""
    M, B, _ = theta.shape
    mean = np.where(free, theta.mean(0), 0.0)
    X = np.where(free, theta - mean, 0.0).reshape(M, 3 * B)
    cov = X.T @ X / max(M - 1, 1) + ridge * np.eye(3 * B)
    fixed = ~free.reshape(-1)
    cov[fixed] = 0
    cov[:, fixed] = 0
    cov[fixed, fixed] = 1.0
    return mean, cov


def bone_motion(template, theta, beta=None, scale=None, rotation=None, translation=None):
    """For a pose of an individual: its rest vertices (N, 3) (theta 0 with its bone and global
    scales), its posed vertices (N, 3) and each bone's 4x4 motion (B, 4, 4) from the rest to
    the pose, as the template's hierarchy moves it (what SSDR holds fixed)."""
    from animrecon.core.rotations import rotvec_to_matrix
    from animrecon.models.template import PoseParams

    f64 = lambda x: None if x is None else torch.as_tensor(np.asarray(x), dtype=torch.float64)  # noqa: E731
    t = template
    rest = t(PoseParams(theta=torch.zeros_like(f64(theta)), beta=f64(beta), scale=f64(scale)))
    posed = t(PoseParams(theta=f64(theta), beta=f64(beta), scale=f64(scale), rotation=f64(rotation),
                         translation=f64(translation)))
    s = torch.ones(3, dtype=torch.float64) if scale is None else f64(scale).expand(3)
    A = torch.eye(4, dtype=torch.float64)
    R = torch.eye(3, dtype=torch.float64) if rotation is None else rotvec_to_matrix(f64(rotation))
    A[:3, :3] = R @ torch.diag(s)
    if translation is not None:
        A[:3, 3] = f64(translation)
    S_inv = torch.diag(torch.cat([1 / s, torch.ones(1, dtype=torch.float64)]))
    M = A @ posed.bone_transforms @ torch.linalg.inv(rest.bone_transforms) @ S_inv
    return rest.vertices.numpy(), posed.vertices.numpy(), M.numpy()


def ssdr_weights(rest: np.ndarray, posed: np.ndarray, subject: np.ndarray, motions: np.ndarray,
                 faces: np.ndarray, nnz: int = 8, smooth: float = 1e-4, iters: int = 3) -> tuple[np.ndarray, float]:
    """SSDR skinning weights (N, B) by py-dem-bones, bone motions held fixed.

    rest (S, N, 3): each subject's rest mesh; posed (F, N, 3) with ``subject`` (F,) its
    subject (frames grouped by subject, in order); motions (F, B, 4, 4) each bone's motion
    rest -> frame (:func:`bone_motion`); faces (T, 3) for the weights' smoothness. Returns the
    weights (at most ``nnz`` per vertex, convex) and the vertex reconstruction RMSE."""
    import py_dem_bones as pdb

    S, N, _ = rest.shape
    F, B = motions.shape[:2]
    order = np.argsort(subject, kind="stable")
    posed, subject, motions = posed[order], subject[order], motions[order]
    d = pdb.DemBones()
    d.nIters, d.nInitIters, d.nTransIters, d.nWeightsIters = 1, 0, 0, iters
    d.nnz, d.weightsSmooth = int(min(nnz, B)), float(smooth)
    d.nV, d.nB, d.nF, d.nS = N, B, F, S
    d.fStart = np.searchsorted(subject, np.arange(S + 1)).astype(np.int32)
    d.subjectID = subject.astype(np.int32)
    d.set_rest_pose(np.ascontiguousarray(rest.transpose(0, 2, 1).reshape(3 * S, N)))
    d.set_animated_poses(np.ascontiguousarray(posed.transpose(0, 2, 1).reshape(3 * F, N)))
    d.fv = np.asarray(faces).tolist()  # needed: without faces the weight solve does nothing
    d.set_transformations(np.ascontiguousarray(motions.transpose(0, 2, 1, 3).reshape(4 * F, 4 * B)))
    d.lockM = np.ones(B)
    d.compute()
    W = np.asarray(d.get_weights()).T
    return W, float(d.rmse())
