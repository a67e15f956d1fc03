"""animrecon: calibrated cameras, 3D keypoints, articulated meshes, joint angles and
body measurements from recordings of animals."""

__version__ = "0.1.0"
