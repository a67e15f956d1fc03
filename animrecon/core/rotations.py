"""Rotations, through roma.

Conventions: axis-angle (rotation vectors, radians) for parameters, 3x3 matrices inside,
unit quaternions in **wxyz** order where quaternions are stored (roma uses xyzw internally;
the conversion happens only here). All functions take leading batch dims.

roma is imported inside each function: importing it pulls in ``torch._dynamo`` (over a
second, more on a cold disk), which a command that never rotates anything should not pay.
"""

from __future__ import annotations

import torch


def rotvec_to_matrix(rotvec: torch.Tensor) -> torch.Tensor:
    """(..., 3) axis-angle -> (..., 3, 3). Finite gradients at zero."""
    import roma

    return roma.rotvec_to_rotmat(rotvec)


def matrix_to_rotvec(matrix: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) rotation matrix -> (..., 3) axis-angle with angle in [0, pi]."""
    import roma

    return roma.rotmat_to_rotvec(matrix)


def quat_wxyz_to_matrix(quat: torch.Tensor) -> torch.Tensor:
    """(..., 4) unit quaternion (w, x, y, z) -> (..., 3, 3)."""
    import roma

    return roma.unitquat_to_rotmat(roma.quat_wxyz_to_xyzw(quat))


def matrix_to_quat_wxyz(matrix: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) -> (..., 4) unit quaternion (w, x, y, z) with w >= 0."""
    import roma

    q = roma.quat_xyzw_to_wxyz(roma.rotmat_to_unitquat(matrix))
    return torch.where(q[..., :1] < 0, -q, q)


def rotvec_to_quat_wxyz(rotvec: torch.Tensor) -> torch.Tensor:
    """(..., 3) axis-angle -> (..., 4) unit quaternion (w, x, y, z)."""
    import roma

    return roma.quat_xyzw_to_wxyz(roma.rotvec_to_unitquat(rotvec))


def quat_wxyz_to_rotvec(quat: torch.Tensor) -> torch.Tensor:
    """(..., 4) unit quaternion (w, x, y, z) -> (..., 3) axis-angle."""
    import roma

    return roma.unitquat_to_rotvec(roma.quat_wxyz_to_xyzw(quat))


def rotation_angle_between(R1: torch.Tensor, R2: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3), (..., 3, 3) -> (...,) geodesic angle between two rotations (radians)."""
    rel = R1.transpose(-1, -2) @ R2
    cos = ((rel.diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2).clamp(-1, 1)
    return torch.arccos(cos)


def random_rotvec(*shape: int, max_angle: float = torch.pi, generator=None, dtype=torch.float64) -> torch.Tensor:
    """Random axis-angle vectors with uniform axis and angle uniform in [0, max_angle]."""
    axis = torch.randn(*shape, 3, generator=generator, dtype=dtype)
    axis = axis / axis.norm(dim=-1, keepdim=True)
    return axis * torch.rand(*shape, 1, generator=generator, dtype=dtype) * max_angle
