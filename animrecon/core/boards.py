"""Camera intrinsics from images of a calibration board (OpenCV): checkerboard or ChArUco.

A board is described by :class:`BoardSpec` (squares across and down, square length in the
project's units, marker length and ArUco dictionary for ChArUco). Detections give matched
object points (board frame, z = 0) and image points per view; ``cv2.calibrateCamera``
estimates K and the distortion ``[k1, k2, p1, p2, k3]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class BoardSpec:
    kind: str                 # "checkerboard" or "charuco"
    squares: tuple[int, int]  # squares across (x) and down (y)
    square_length: float
    marker_length: float = 0.0
    dictionary: str = "DICT_4X4_50"

    def charuco(self):
        if not hasattr(cv2.aruco, self.dictionary):
            raise ValueError(f"unknown ArUco dictionary {self.dictionary!r}")
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard(self.squares, self.square_length, self.marker_length, d)

    def inner_corners(self) -> np.ndarray:
        """Checkerboard inner corners (N, 3) in the board frame, row by row."""
        nx, ny = self.squares[0] - 1, self.squares[1] - 1
        g = np.mgrid[0:nx, 0:ny].T.reshape(-1, 2) * self.square_length
        return np.hstack([g, np.zeros((len(g), 1))]).astype(np.float32)


def detect(gray: np.ndarray, spec: BoardSpec) -> tuple[np.ndarray, np.ndarray] | None:
    """(object points (N, 3), image points (N, 2)) of the board in a grey image, or None."""
    if spec.kind == "checkerboard":
        size = (spec.squares[0] - 1, spec.squares[1] - 1)
        ok, corners = cv2.findChessboardCorners(gray, size, cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
        if not ok:
            return None
        corners = cv2.cornerSubPix(gray, corners, (5, 5), (-1, -1),
                                   (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4))
        return spec.inner_corners(), corners.reshape(-1, 2)
    if spec.kind == "charuco":
        board = spec.charuco()
        corners, ids, _, _ = cv2.aruco.CharucoDetector(board).detectBoard(gray)
        if ids is None or len(ids) < 6:
            return None
        obj, img = board.matchImagePoints(corners, ids)
        return obj.reshape(-1, 3).astype(np.float32), img.reshape(-1, 2).astype(np.float32)
    raise ValueError(f"unknown board kind {spec.kind!r} (checkerboard or charuco)")


def calibrate_intrinsics(views: list[tuple[np.ndarray, np.ndarray]], image_size: tuple[int, int]) -> dict:
    """K (3, 3), dist (5,), RMS reprojection error (px) and views used, from board detections."""
    if len(views) < 3:
        raise ValueError(f"{len(views)} board views detected; intrinsics need at least 3")
    obj = [v[0] for v in views]
    img = [v[1] for v in views]
    rms, K, dist, _, _ = cv2.calibrateCamera(obj, img, tuple(int(x) for x in image_size), None, None)
    return {"K": K, "dist": np.asarray(dist, dtype=float).ravel()[:5], "rms_px": float(rms), "views": len(views)}
