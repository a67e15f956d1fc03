"""Named shape checks (instead of bare asserts, which vanish under ``python -O``)."""

from __future__ import annotations

from animrecon.errors import ShapeError


def check_shape(name: str, x, spec: str) -> dict[str, int]:
    """Check ``x.shape`` against ``spec`` such as ``"... N 3"`` and return the named sizes.

    ``...`` (first only) admits any leading batch dims, a digit is a fixed size, a name binds
    a size. Raises ShapeError naming the argument, the expected and the actual shape.
    """
    dims = spec.split()
    shape = tuple(x.shape)
    batch = dims[0] == "..."
    tail = dims[1:] if batch else dims
    ok = len(shape) >= len(tail) if batch else len(shape) == len(tail)
    sizes: dict[str, int] = {}
    if ok:
        for dim, n in zip(tail, shape[len(shape) - len(tail):]):
            if dim.isdigit():
                ok = ok and n == int(dim)
            elif sizes.setdefault(dim, n) != n:
                ok = False
    if not ok:
        raise ShapeError(f"{name}: expected shape ({', '.join(dims)}), got {shape}")
    return sizes


def check_cameras(names, image_size, K, dist, R, t) -> None:
    """Check a camera set (numpy arrays, OpenCV convention): finite values, positive image
    size and focal lengths, an invertible upper-triangular K, rotations that are rotations.
    Raises ShapeError naming the first bad camera and field."""
    import numpy as np

    for i, name in enumerate(names):
        k, r = np.asarray(K[i], dtype=np.float64), np.asarray(R[i], dtype=np.float64)
        fields = {"image_size": image_size[i], "K": k, "dist": dist[i], "R": r, "t": t[i]}
        for field, value in fields.items():
            if not np.isfinite(np.asarray(value, dtype=np.float64)).all():
                raise ShapeError(f"camera {name}: {field} holds NaN or infinite values")
        if (np.asarray(image_size[i]) <= 0).any():
            raise ShapeError(f"camera {name}: image_size {list(np.asarray(image_size[i]).tolist())} must be positive")
        if not (k[0, 0] > 0 and k[1, 1] > 0):
            raise ShapeError(f"camera {name}: K has focal lengths fx = {k[0, 0]:g}, fy = {k[1, 1]:g}; "
                             "both must be positive (pixels)")
        if abs(k[1, 0]) + abs(k[2, 0]) + abs(k[2, 1]) > 1e-9 or abs(k[2, 2] - 1) > 1e-9:
            raise ShapeError(f"camera {name}: K is not an intrinsic matrix [[fx, s, cx], [0, fy, cy], [0, 0, 1]]")
        if abs(np.linalg.det(k)) < 1e-12 * max(abs(k[0, 0] * k[1, 1]), 1e-300):
            raise ShapeError(f"camera {name}: K is singular")
        if np.abs(r.T @ r - np.eye(3)).max() > 1e-5 or np.linalg.det(r) < 0:
            raise ShapeError(f"camera {name}: R is not a rotation matrix (R^T R = I, det R = 1)")


def check_baseline(names, R, t, rel: float = 1e-6) -> None:
    """Raise ShapeError when all cameras share one centre (numpy R (C, 3, 3), t (C, 3)):
    without a baseline no point can be triangulated. ``rel``: a distance below this share of
    the centres' magnitude counts as the same place."""
    import numpy as np

    centres = -np.einsum("cji,cj->ci", np.asarray(R, dtype=np.float64), np.asarray(t, dtype=np.float64))
    spread = np.linalg.norm(centres - centres[0], axis=-1).max() if len(centres) else 0.0
    if len(centres) > 1 and spread <= rel * max(np.linalg.norm(centres, axis=-1).max(), 1e-12):
        raise ShapeError(f"cameras {', '.join(names)} all sit at one centre: there is no baseline between them "
                         "to triangulate from (were they copied from one camera?)")
