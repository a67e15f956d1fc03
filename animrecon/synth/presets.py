"""Synthetic dataset presets (``animrecon synth --list``)."""

from __future__ import annotations

import datetime as _dt
import os
from dataclasses import dataclass, replace

DLC_SCORER = "DLC_resnet50_animreconsynthshuffle1_100000"  # the scorer synthetic DeepLabCut files name


def created_stamp() -> str:
    """A fixed creation time for reproducible files (SOURCE_DATE_EPOCH, else the epoch)."""
    epoch = int(os.environ.get("SOURCE_DATE_EPOCH", "0"))
    return _dt.datetime.fromtimestamp(epoch, _dt.timezone.utc).isoformat(timespec="seconds")


@dataclass(frozen=True)
class Preset:
    name: str
    description: str
    creature: str            # "bee", "human" or "pig"
    cameras: int = 3
    frames: int = 10
    size: tuple[int, int] = (128, 96)
    fps: float = 100.0
    ct_voxel: float = 0.2    # mm; 0 = no CT volume
    population: int = 0      # individuals (and poses) of the shape population; 0 = none
    depth: bool = False      # depth point clouds
    species: str = ""        # pig presets: "cattle" re-proportions the PIG and films it as a Kinect rig gives it
    cues: bool = False       # filmed presets: dense CSE maps and point tracks per camera (raw/cse, raw/tracks)
    orbit: float = 0.0       # filmed presets: degrees a frame the rig flies round the animal (moving cameras)

    @property
    def filmed(self) -> bool:
        """A video scene (:mod:`animrecon.synth.video_scene`): the bee, or a PIG on a fly-around."""
        return self.creature == "bee" or (self.creature == "pig" and self.orbit > 0)

    def with_overrides(self, cameras=None, frames=None, size=None, population=None, fps=None, orbit=None) -> "Preset":
        changes = {k: v for k, v in (("cameras", cameras), ("frames", frames), ("size", size),
                                     ("population", population), ("fps", fps), ("orbit", orbit)) if v is not None}
        return replace(self, **changes)


PRESETS = {p.name: p for p in (
    Preset("tiny", "CI smoke data: a bee, 3 cameras, 10 frames at 128x96, coarse CT; under 10 s",
           "bee", cameras=3, frames=10, size=(128, 96), fps=100.0, ct_voxel=0.25, cues=True),
    Preset("small", "demo data: a bee, 4 cameras, 30 frames at 320x240, CT at 0.1 mm; under 60 s",
           "bee", cameras=4, frames=30, size=(320, 240), fps=100.0, ct_voxel=0.1, cues=True),
    Preset("fly-around", "one video round a bee: 3 cameras on one rig flying round it, 3 degrees a frame (fit one, "
           "score the others as novel views), 60 frames at 128x96, dense cues, a pose per frame in raw/cameras/",
           "bee", cameras=3, frames=60, size=(128, 96), fps=100.0, ct_voxel=0.0, cues=True, orbit=3.0),
    Preset("pig-fly-around", "one video round a walking pig (the PIG model in a spotted coat the template lacks): "
           "3 cameras on one rig flying round it, 1.8 degrees a frame, 200 frames at 128x96 and 30 FPS, dense cues, "
           "a pose per frame in raw/cameras/; metres",
           "pig", cameras=3, frames=200, size=(128, 96), fps=30.0, ct_voxel=0.0, cues=True, orbit=1.8),
    Preset("bee-dbs", "BioMTBee-like: a bee, 6 cameras, 200 frames at 1000x800 and 200 FPS, CT at 0.05 mm",
           "bee", cameras=6, frames=200, size=(1000, 800), fps=200.0, ct_voxel=0.05),
    Preset("human", "real-recording conditions: a walking person with fast kicks and punches and a bystander, "
           "4 portrait cameras at 1088x1920 3-5 m away, OpenPose BODY_25B detections with heavy-tailed 5-20 px noise, "
           "limb swaps, wrong-person detections and long occlusions; keypoints only, metres",
           "human", cameras=4, frames=600, size=(1088, 1920), fps=60.0, ct_voxel=0.0),
    Preset("pig", "quadruped (the PIG model): 3 Kinect-like depth views with floor, clutter and noise, "
           "body measurements, and a shape/pose population of registered meshes",
           "pig", cameras=0, frames=1, size=(512, 424), ct_voxel=0.0, population=12, depth=True),
    Preset("cattle", "a cow (the PIG re-proportioned: long legs, long deep body, 2.6 times the size) as a Kinect v2 rig "
           "records it: 512x424 depth PNGs, DeepLabCut keypoints on the 1920x1080 colour images under a cattle "
           "project's names, side-to-top poses as text matrices; body measurements",
           "pig", cameras=0, frames=1, size=(512, 424), ct_voxel=0.0, population=12, depth=True, species="cattle"),
)}
