"""OpenCV pinhole cameras.

Conventions (the same as ``cv2.projectPoints``):

- world to camera: ``x_cam = R @ X + t``; the camera looks along its +z axis, x right, y down;
- intrinsics ``K = [[fx, s, cx], [0, fy, cy], [0, 0, 1]]`` in pixels; pixel centres at
  integer coordinates; the skew ``s`` is applied (OpenCV ignores it; its calibrations have
  it zero, so the two agree);
- distortion ``dist = [k1, k2, p1, p2, k3]`` applied to normalised coordinates ``x/z, y/z``;
- image size stored as ``(width, height)``.

Every function takes leading batch dims that broadcast between its arguments.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from animrecon.core.checks import check_shape
from animrecon.core.rotations import matrix_to_rotvec, rotvec_to_matrix


def world_to_camera(X: torch.Tensor, R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """X (..., N, 3), R (..., 3, 3), t (..., 3) -> camera coordinates (..., N, 3)."""
    return X @ R.transpose(-1, -2) + t[..., None, :]


def distort(xy: torch.Tensor, dist: torch.Tensor) -> torch.Tensor:
    """Apply OpenCV distortion to normalised coordinates: xy (..., N, 2), dist (..., 5)."""
    check_shape("dist", dist, "... 5")
    k1, k2, p1, p2, k3 = (dist[..., i, None] for i in range(5))
    x, y = xy[..., 0], xy[..., 1]
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return torch.stack([xd, yd], dim=-1)


def undistort_normalized(xy_d: torch.Tensor, dist: torch.Tensor, iterations: int = 20) -> torch.Tensor:
    """Invert :func:`distort` by fixed-point iteration (OpenCV's method, more iterations).

    xy_d (..., N, 2) distorted normalised coordinates -> (..., N, 2) undistorted.
    """
    k1, k2, p1, p2, k3 = (dist[..., i, None] for i in range(5))
    x, y = xy_d[..., 0], xy_d[..., 1]
    for _ in range(iterations):
        r2 = x * x + y * y
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        dx = 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        dy = p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        x = (xy_d[..., 0] - dx) / radial
        y = (xy_d[..., 1] - dy) / radial
    return torch.stack([x, y], dim=-1)


def normalized_to_pixels(xy: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    """xy (..., N, 2), K (..., 3, 3) -> pixels (..., N, 2)."""
    u = K[..., None, 0, 0] * xy[..., 0] + K[..., None, 0, 1] * xy[..., 1] + K[..., None, 0, 2]
    v = K[..., None, 1, 1] * xy[..., 1] + K[..., None, 1, 2]
    return torch.stack([u, v], dim=-1)


def pixels_to_normalized(uv: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`normalized_to_pixels`: uv (..., N, 2) -> (..., N, 2)."""
    y = (uv[..., 1] - K[..., None, 1, 2]) / K[..., None, 1, 1]
    x = (uv[..., 0] - K[..., None, 0, 2] - K[..., None, 0, 1] * y) / K[..., None, 0, 0]
    return torch.stack([x, y], dim=-1)


def project(X: torch.Tensor, K: torch.Tensor, dist: torch.Tensor, R: torch.Tensor,
            t: torch.Tensor, eps: float = 1e-12) -> torch.Tensor:
    """World points X (..., N, 3) -> pixels (..., N, 2), as ``cv2.projectPoints``.

    Points at or behind the camera plane give non-finite or meaningless pixels; use
    :func:`world_to_camera` to test depth where that matters.
    """
    check_shape("X", X, "... N 3")
    check_shape("K", K, "... 3 3")
    xc = world_to_camera(X, R, t)
    z = xc[..., 2:3]
    z = torch.where(z.abs() < eps, torch.full_like(z, eps), z)
    return normalized_to_pixels(distort(xc[..., :2] / z, dist), K)


def undistort_points(uv: torch.Tensor, K: torch.Tensor, dist: torch.Tensor,
                     iterations: int = 20) -> torch.Tensor:
    """Pixels (..., N, 2) -> undistorted normalised coordinates (..., N, 2).

    The same as ``cv2.undistortPoints(uv, K, dist)`` with no R and P (converged further).
    """
    return undistort_normalized(pixels_to_normalized(uv, K), dist, iterations)


def camera_centers(R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """R (..., 3, 3), t (..., 3) -> camera centre in world coordinates, ``-R^T t`` (..., 3)."""
    return -(R.transpose(-1, -2) @ t[..., None])[..., 0]


def pixel_rays(uv: torch.Tensor, K: torch.Tensor, dist: torch.Tensor, R: torch.Tensor,
               t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Rays through pixels: (origins (..., N, 3), unit directions (..., N, 3)) in world."""
    xy = undistort_points(uv, K, dist)
    d_cam = torch.cat([xy, torch.ones_like(xy[..., :1])], dim=-1)
    d = d_cam @ R  # R^T applied to each row
    d = d / d.norm(dim=-1, keepdim=True)
    origins = camera_centers(R, t)[..., None, :].expand_as(d)
    return origins, d


def opencv_to_extrinsics(rvec: torch.Tensor, tvec: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """OpenCV ``rvec, tvec`` (..., 3) -> (R (..., 3, 3), t (..., 3))."""
    return rotvec_to_matrix(rvec), tvec


def extrinsics_to_opencv(R: torch.Tensor, t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(R (..., 3, 3), t (..., 3)) -> OpenCV ``rvec, tvec`` (..., 3)."""
    return matrix_to_rotvec(R), t


@dataclass
class Cameras:
    """C OpenCV cameras (the module's conventions): K (C, 3, 3), dist (C, 5), R (C, 3, 3),
    t (C, 3), image_size (C, 2) as (width, height) in pixels, names (C). What io reads
    (:func:`animrecon.io.cameras.cameras_of`) and what the renderers and fitters take; the
    cameras of resized, cropped or undistorted images come from :meth:`resized`,
    :meth:`cropped` and :meth:`undistorted`."""

    K: torch.Tensor
    dist: torch.Tensor
    R: torch.Tensor
    t: torch.Tensor
    image_size: torch.Tensor
    names: list[str]

    def __len__(self) -> int:
        return len(self.names)

    @property
    def size(self) -> tuple[int, int]:
        """The image size (W, H) every camera shares (a renderer draws one size); ValueError
        when they differ."""
        sizes = {(int(w), int(h)) for w, h in self.image_size.tolist()}
        if len(sizes) != 1:
            raise ValueError(f"the cameras' image sizes differ ({', '.join(f'{w}x{h}' for w, h in sorted(sizes))})")
        return sizes.pop()

    @property
    def centers(self) -> torch.Tensor:
        """(C, 3) camera centres in world coordinates."""
        return camera_centers(self.R, self.t)

    def project(self, X: torch.Tensor) -> torch.Tensor:
        """World points X (..., N, 3) -> pixels in every camera (C, ..., N, 2)."""
        extra = X.dim() - 2
        def per_cam(a: torch.Tensor) -> torch.Tensor:
            return a.reshape(a.shape[:1] + (1,) * extra + a.shape[1:])
        return project(X, per_cam(self.K), per_cam(self.dist), per_cam(self.R), per_cam(self.t))

    def to(self, device=None, dtype=None) -> "Cameras":
        conv = lambda a: a.to(device=device, dtype=dtype)  # noqa: E731
        return Cameras(conv(self.K), conv(self.dist), conv(self.R), conv(self.t),
                       self.image_size.to(device=device), list(self.names))

    def select(self, index) -> "Cameras":
        """The cameras ``index`` (a list of positions), in that order."""
        i = torch.as_tensor(index, dtype=torch.long, device=self.K.device)
        return Cameras(self.K[i], self.dist[i], self.R[i], self.t[i], self.image_size[i.to(self.image_size.device)],
                       [self.names[j] for j in i.tolist()])

    def at_frame(self, f: int) -> "Cameras":
        """The one camera that saw frame ``f`` of a monocular sequence: a single (static)
        camera sees every frame; a batch of T is one moving camera's pose per frame."""
        return self if len(self) == 1 else self.select([f])

    def at_frames(self, frames) -> "Cameras":
        """:meth:`at_frame` of each of ``frames``, as one batch (a static camera repeated)."""
        frames = list(frames)
        return self.select([0] * len(frames) if len(self) == 1 else frames)

    def cropped(self, boxes, size: tuple[int, int]) -> "Cameras":
        """The cameras of the pixels ``boxes`` (one (x0, y0, w, h) per camera; a box may leave
        the image) resized to ``size`` (W, H): :func:`crop_intrinsics`."""
        K = np.stack([crop_intrinsics(k, box, size) for k, box in zip(self.K.detach().cpu().numpy(), boxes)])
        return Cameras(torch.as_tensor(K, dtype=self.K.dtype, device=self.K.device), self.dist, self.R, self.t,
                       torch.tensor([list(size)] * len(self), device=self.image_size.device), list(self.names))

    def resized(self, px: int) -> "Cameras":
        """The cameras of their whole images resized to at most ``px`` pixels along the longer
        side (never enlarged), the aspect kept."""
        W, H = self.size
        f = min(1.0, px / max(W, H))
        return self.cropped([(0, 0, W, H)] * len(self), (max(1, round(W * f)), max(1, round(H * f))))

    def undistorted(self) -> "Cameras":
        """The cameras of images remapped by :meth:`undistort_maps`: the same K, no distortion."""
        return Cameras(self.K, torch.zeros_like(self.dist), self.R, self.t, self.image_size, list(self.names))

    def undistort_maps(self) -> list:
        """Per camera, OpenCV's fixed-point maps (``cv2.remap``) that undistort its images
        onto the same K (what ``cv2.undistort`` applies, made once per camera)."""
        import cv2

        K, dist = self.K.detach().cpu().double().numpy(), self.dist.detach().cpu().double().numpy()
        return [cv2.initUndistortRectifyMap(K[c], dist[c], None, K[c], tuple(int(v) for v in self.image_size[c]),
                                            cv2.CV_16SC2) for c in range(len(self))]


def crop_box(mask: np.ndarray, aspect: float, margin: float, min_side: int = 16) -> tuple[int, int, int, int] | None:
    """An integer box (x0, y0, w, h) of width / height ~ ``aspect`` around a mask's nonzero
    pixels, grown by ``margin`` times its larger side on every side; None for an empty mask.
    The box may leave the image (the caller pads)."""
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return None
    x0, x1, y0, y1 = xs.min(), xs.max() + 1, ys.min(), ys.max() + 1
    w, h = x1 - x0, y1 - y0
    w, h = max(w, h * aspect), max(h, w / aspect)
    pad = margin * max(w, h)
    w, h = max(min_side, w + 2 * pad), max(min_side / aspect, h + 2 * pad)
    w = max(w, h * aspect)
    h = w / aspect
    cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
    W, H = int(np.ceil(w)), int(np.ceil(h))
    return int(np.floor(cx - W / 2)), int(np.floor(cy - H / 2)), W, H


def crop_intrinsics(K: np.ndarray, box: tuple[int, int, int, int], size: tuple[int, int]) -> np.ndarray:
    """K of the pixels ``box`` (x0, y0, w, h) resized to ``size`` (W, H), pixel centres at
    integers: x' = (x - x0 + 0.5) W / w - 0.5."""
    x0, y0, w, h = box
    sx, sy = size[0] / w, size[1] / h
    out = np.asarray(K, dtype=np.float64).copy()
    out[0] *= sx
    out[1] *= sy
    out[0, 2] = (K[0, 2] - x0 + 0.5) * sx - 0.5
    out[1, 2] = (K[1, 2] - y0 + 0.5) * sy - 0.5
    return out
