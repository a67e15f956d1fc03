"""Typed, layered configuration.

Every stage owns one section, declared here as a dataclass whose fields carry a default and
a one-line help text. The resolved configuration is built in three layers:

    package defaults  <  the project's ``animrecon.yaml`` (or ``--config FILE``)  <  CLI flags

and validated against these dataclasses: an unknown key is rejected with a did-you-mean, a
value of the wrong type names the file, the key and the expected type. ``animrecon init``
writes every section with its defaults and help as a commented YAML file.
"""

from __future__ import annotations

import dataclasses
import difflib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import yaml

from animrecon.errors import ConfigError
from animrecon.io.keypoints2d import DEFAULT_CAM_REGEX

SECTIONS: dict[str, type] = {}


def section(name: str):
    """Register a dataclass as the config section ``name``."""

    def register(cls):
        SECTIONS[name] = cls
        return cls

    return register


def option(default, help: str, *, min: float | None = None):  # noqa: A002 - mirrors typer/argparse naming
    """A config field with a default, a help line (shown in ``animrecon.yaml``) and, for a
    number, the least value it may take."""
    meta = {"help": help, "min": min}
    if isinstance(default, (list, dict)):
        return field(default_factory=lambda: type(default)(default), metadata=meta)
    return field(default=default, metadata=meta)


@section("project")
@dataclass
class ProjectConfig:
    """Settings shared by every stage."""

    device: Literal["auto", "cpu", "cuda"] = option("auto", "torch device: auto picks cuda when present")
    seed: int = option(0, "seed for every random choice, so runs are reproducible")
    units: str = option("", "length unit of a calibration file read as it is (--cameras FILE.toml) that does not "
                        "record one: m, cm or mm (Pose2Sim writes metres)")
    lock_wait_s: float = option(3600.0, "how long a stage waits for another one writing the same project "
                                "(seconds; 0: fail at once)", min=0)


@section("synth")
@dataclass
class SynthConfig:
    """`animrecon synth`: noise of the synthetic observations."""

    keypoint_sigma_px: float = option(1.5, "Gaussian noise of visible 2D keypoints (pixels)")
    outlier_rate: float = option(0.02, "fraction of 2D keypoints replaced by gross outliers")
    swap_rate: float = option(0.02, "fraction of left/right keypoint pairs swapped")
    image_noise: float = option(0.01, "std. dev. of RGB sensor noise (0..1 intensity)")
    pig_model: str = option("pig", "the PIG model for the pig and cattle presets: pig (the one shipped with "
                            "animrecon) or a folder of its files (or pass --model)")
    ssm: str = option("", "pig: draw the scene animal's shape from this shape model (build-ssm) instead of bone scales")


@section("import_keypoints")
@dataclass
class ImportKeypointsConfig:
    """`animrecon import-keypoints`: 2D keypoints from detectors into keypoints2d.h5."""

    format: str = option("auto", "input format: auto, dlc-h5, dlc-csv, sleap-h5, openpose-json, anipose-csv")
    cam_regex: str = option(DEFAULT_CAM_REGEX, "regex whose group 'cam' (or first group) names a file's camera")
    individual: str = option("", "which animal of a multi-animal file (empty: the first)")
    skeleton: str = option("", "layout of files of bare keypoint lists (OpenPose JSON): body25, body25b, coco18, "
                           "coco17, halpe26; empty: from the keypoint count, where only one layout has it")
    fps: float = option(0.0, "the recording's frame rate, recorded in keypoints2d.h5 for the stages after it (TRC, "
                             "C3D, glTF times); DeepLabCut and SLEAP files do not hold it (0: unknown)", min=0)


@section("calibrate")
@dataclass
class CalibrateConfig:
    """`animrecon calibrate`: extrinsics from the 2D keypoints alone (SfM + bundle adjustment)."""

    intrinsics: str = option("raw/calibration.toml", "anipose/Pose2Sim calibration.toml giving each camera's K and distortion")
    boards: str = option("", "folder with board images per camera (<cam>/ image folders or <cam>.mp4); overrides intrinsics")
    board_kind: Literal["charuco", "checkerboard"] = option("charuco", "calibration board type")
    board_squares: list[int] = option([7, 5], "board squares across and down")
    board_square_length: float = option(1.0, "side of one square, in `units`")
    board_marker_length: float = option(0.75, "side of one ArUco marker (ChArUco), in `units`")
    board_dictionary: str = option("DICT_4X4_50", "ArUco dictionary of a ChArUco board")
    board_max_frames: int = option(60, "board images used per camera (evenly spaced)", min=1)
    focal_px: float = option(0.0, "focal-length guess (pixels) when there is no intrinsics file")
    image_size: list[int] = option([], "image [width, height] for the focal-length guess")
    init: str = option("", "a calibration.toml whose extrinsics to refine instead of starting from scratch")
    min_confidence: float = option(0.5, "detections below this confidence are not used")
    max_frames: int = option(300, "frames (evenly spaced) whose detections calibrate", min=1)
    min_matches: int = option(12, "2D-3D matches a camera needs to be registered", min=6)
    threshold_px: Literal["auto"] | float = option("auto", "RANSAC inlier threshold of the relative pose and PnP "
                                                   "(pixels); auto: twice the detection noise (its tracks' jitter), "
                                                   "at least 1", min=0)
    starts: int = option(6, "initial camera pairs tried; the solution of lowest robust cost wins", min=1)
    kernel: Literal["cauchy", "huber", "soft_l1", "l2"] = option("cauchy", "robust kernel of the bundle adjustment")
    ba_threshold_px: Literal["auto"] | float = option("auto", "scale of the bundle adjustment's robust kernel "
                                                      "(pixels); auto: twice the detection noise, at least 2", min=0)
    ba_iterations: int = option(30, "Levenberg-Marquardt iterations", min=0)
    refine_focal: bool = option(False, "also refine each camera's focal length in the final bundle adjustment")
    scale_keypoints: list[str] = option([], "two keypoints whose true distance sets the scale")
    scale_length: float = option(0.0, "their distance, in `units`")
    units: str = option("mm", "length unit of scale_length (and so of the calibrated world)")
    quality_gate: Literal["fail", "warn"] = option("fail", "a camera whose detections reproject far beyond their "
                                                   "noise: fail (write nothing), or write and warn")
    gate_frames: int = option(2000, "frames (evenly spaced) whose detections the quality gate triangulates", min=1)
    gate_noise_factor: float = option(3.0, "a detection is consistent within this many noise levels of its "
                                      "camera; a camera whose median is beyond it fails the gate", min=1)
    max_segment_spread: float = option(0.3, "the gate fails when rigid segments (triangulate.skeleton, .segments or "
                                       "the template's) triangulated with the calibration vary in length by more "
                                       "than this share (robust CV, median over segments)", min=0)


@section("triangulate")
@dataclass
class TriangulateConfig:
    """`animrecon triangulate-bpst`: robust reprojection + temporal + segment-length terms."""

    kernel: Literal["cauchy", "huber", "soft_l1", "l2"] = option("cauchy", "robust kernel of the reprojection term")
    threshold_px: Literal["auto"] | float = option("auto", "scale of the robust kernel (pixels); auto: twice the "
                                                   "detection noise, measured from the first pass's residuals", min=0)
    ransac_threshold_px: Literal["auto"] | float = option("auto", "inlier threshold of the RANSAC-DLT "
                                                          "initialisation (pixels); auto: four times the noise", min=0)
    min_confidence: float = option(0.0, "ignore detections below this confidence")
    lambda_t: Literal["auto"] | float = option("auto", "weight of temporal smoothness; auto: cross-validated on "
                                               "held-out detections (fast motion gets less, slow motion more)", min=0)
    max_gap_frames: int = option(1, "the temporal term joins rows at most this many frames apart (evenly spaced); "
                                 "labelled frames further apart are triangulated on their own", min=1)
    temporal_order: int = option(2, "derivative penalised over time: 1 velocity, 2 acceleration, 3 jerk", min=1)
    lambda_s: float = option(1.0, "weight of segment-length consistency")
    segments: list[list[str]] = option([], "keypoint pairs with a fixed length; empty: the skeleton's, else the "
                                       "rigid pairs of template.h5")
    skeleton: str = option("", "a built-in layout whose limbs are the segments (body25, body25b, coco18, coco17, "
                           "halpe26: upper arms, forearms, thighs, shanks, feet, across the head), or a DeepLabCut "
                           "config.yaml / SLEAP analysis .h5 whose skeleton edges (those in `rigid`) are")
    rigid: list[list[str]] | list[Literal["all"]] = option([], "with a DeepLabCut / SLEAP skeleton: its edges that keep their length, [[a, b], ...], "
                         "or [all]")
    max_iter: int = option(50, "L-BFGS iterations per chunk", min=1)
    chunk_frames: int = option(1000, "frames optimised together (long recordings run in chunks)", min=2)
    chunk_overlap: int = option(20, "frames shared by consecutive chunks", min=0)
    fps: float = option(100.0, "frame rate for the TRC export when the keypoints do not record one")


@section("segment_import")
@dataclass
class SegmentImportConfig:
    """`animrecon segment-import`: masks (and RGB frames) per camera into masks.h5 / frames.h5."""

    format: str = option("auto", "input format: auto, image-folder, coco-rle, numpy, hdf5, video")
    cam_regex: str = option(DEFAULT_CAM_REGEX, "regex whose group 'cam' (or first group) names a source's camera")
    labels: bool = option(False, "keep label values (part masks) instead of thresholding to 0/1")
    threshold: int = option(127, "binary masks: pixels above this are inside")
    part_map: list[str] = option([], "label value (or COCO category name) to template part, as 'value:part' (e.g. "
                                 "'1:head', 'torso:body'); empty: COCO categories named as template parts map to them")
    min_score: float = option(0.0, "COCO annotations whose score (a segmenter's confidence) is below this are left out",
                              min=0)
    largest_component: bool = option(False, "keep only the largest connected region of each mask")
    fill_holes: bool = option(False, "fill holes inside each mask")
    open_px: int = option(0, "morphological opening radius (pixels), removes specks", min=0)
    close_px: int = option(0, "morphological closing radius (pixels), closes gaps", min=0)
    sam_model: str = option("auto", "--sam: model type (vit_h, vit_l, vit_b); auto reads it from the checkpoint name")
    sam_min_confidence: float = option(0.5, "--sam: 2D keypoints at least this confident prompt SAM")
    sam_box_margin: float = option(0.1, "--sam: the keypoints' box grown by this share of its size per side")


@section("import_template")
@dataclass
class ImportTemplateConfig:
    """`animrecon import-template`: bring a skinned model from a foreign format."""

    format: str = option("auto", "input format: auto, pig-txt, gltf (.glb / .gltf with one skinned mesh)")
    max_influences: int = option(16, "keep at most this many bone weights per vertex (renormalised)", min=1)
    min_weight: float = option(1e-4, "drop skinning weights below this before renormalising")
    joint_limit_deg: float = option(60.0, "symmetric joint limit per axis when the source has none (degrees)")
    color: list[float] = option([0.85, 0.62, 0.58], "vertex colour (RGB in 0..1) when the source has none")


@section("build_template")
@dataclass
class BuildTemplateConfig:
    """`animrecon build-template`: an articulated template from a CT scan or a mesh (BioMTBee 3.1)."""

    format: str = option("auto", "volume format: auto, tiff, dicom, nrrd, nifti, npy")
    voxel_size: float = option(0.0, "voxel size (isotropic) when the file records none; 0: from the file")
    crop: list[int] = option([], "crop box in voxels: [z0, z1, y0, y1, x0, x1]; empty: the whole volume")
    downsample: int = option(1, "keep every n-th voxel along each axis (after the crop)", min=1)
    denoise_sigma: float = option(0.5, "Gaussian denoising before the threshold (voxels)")
    iso_level: float = option(0.0, "threshold between air and the animal; 0: Otsu's")
    max_level: float = option(0.0, "values above this count as outside (a metal mounting pin); 0: none")
    close_voxels: int = option(1, "morphological closing before the largest component (voxels)", min=0)
    smooth_voxels: float = option(1.0, "smoothing of the component before marching cubes (voxels)")
    target_vertices: int = option(4070, "decimate the surface to about this many vertices (BioMTBee: 4,070)", min=4)
    remesh_iterations: int = option(10, "isotropic remeshing iterations after the decimation (0: none)", min=0)
    simplify_meshes: bool = option(False, "--from-mesh: decimate (and remesh) a given mesh too")
    fill_holes: bool = option(False, "--from-mesh: close every hole of a given mesh before the checks (holes of under "
                              "1% of its edges are closed regardless, with a note)")
    max_influences: int = option(4, "at most this many bone weights per vertex", min=1)
    heat: float = option(1.0, "heat diffusion's bone attraction c (Baran & Popovic)")
    keypoint_max_distance: float = option(0.05, "a keypoint outside the surface by more than this share of the body length is an error")
    bone_tolerance: float = option(0.02, "a bone head this share of the body length outside the surface is an error")
    color: list[float] = option([0.8, 0.7, 0.5], "vertex colour (RGB in 0..1) of the built template")
    units: str = option("", "length unit of the scan coordinates; empty: the skeleton spec's")


@section("build_ssm")
@dataclass
class BuildSSMConfig:
    """`animrecon build-ssm`: a statistical shape model from registered meshes (cattle SSM pipeline)."""

    components: int = option(23, "principal components kept (at most one fewer than the shapes)", min=1)
    variance: float = option(0.0, "keep the fewest components explaining this share instead (0: use components)")
    gpa_scale: bool = option(True, "generalized Procrustes removes size too (the fit's global scale restores it)")
    quality_samples: int = option(100, "random shapes drawn per component count for the specificity", min=1)
    pose_ridge: float = option(1e-4, "added to the pose covariance's diagonal (rad^2), so few poses stay invertible")
    ssdr: bool = option(True, "SSDR skinning weights when a poses artifact holds its meshes")
    ssdr_nnz: int = option(8, "SSDR: bones per vertex at most", min=1)
    ssdr_smooth: float = option(1e-4, "SSDR: weight smoothness over the mesh")
    ssdr_iters: int = option(3, "SSDR: weight-solve iterations (bone motions held fixed)", min=0)


@section("clean_cloud")
@dataclass
class CleanCloudConfig:
    """`animrecon clean-cloud`: depth views to one clean point cloud of the animal (open3d)."""

    crop: list[float] = option([], "world crop box [x0, x1, y0, y1, z0, z1] (the passage); empty: none")
    up: list[float] = option([0.0, 0.0, 1.0], "world up, for the floor plane and heights")
    left: list[float] = option([], "the animal's left in the world (the passage side its left flank faces; "
                               "across `up`), checked against the fit; empty: not known")
    floor_distance: float = option(0.01, "RANSAC: points this close to the floor plane are floor (world units)")
    floor_min_share: float = option(0.05, "the floor must hold at least this share of the points")
    floor_max_tilt_deg: float = option(20.0, "the floor plane's normal is within this of `up`")
    keep_above: float = option(0.01, "keep only points at least this far above the floor")
    statistical_neighbors: int = option(20, "statistical outlier removal: neighbours", min=1)
    statistical_std: float = option(2.0, "statistical outlier removal: std. ratio")
    radius: float = option(0.02, "radius outlier removal: radius (world units; 0: off)")
    radius_min_points: int = option(6, "radius outlier removal: neighbours within the radius", min=1)
    icp_distance: float = option(0.02, "point-to-plane ICP: correspondence distance (0: trust the given poses)")
    cluster_eps: float = option(0.03, "DBSCAN: the animal is the largest cluster at this spacing (0: off)")
    voxel: float = option(0.005, "voxel down-sampling of the result (0: off)")
    background: str = option("", "an empty-scene cloud (PLY/PCD, world frame) whose points are removed")
    background_distance: float = option(0.02, "points this close to the background cloud are removed")


@section("scan_keypoints")
@dataclass
class ScanKeypointsConfig:
    """`animrecon scan-keypoints`: 2D keypoints on depth views lifted to 3D scan keypoints."""

    min_likelihood: float = option(0.6, "keypoints the detector is less sure of are not lifted")
    window: int = option(2, "depth is read from the pixels within this radius (px)", min=0)
    near: float = option(0.03, "... that lie this close to the nearest of them (world units)")
    frame: int = option(0, "the frame of the keypoint files that the depth images show")


@section("measure")
@dataclass
class MeasureConfig:
    """`animrecon measure`: body measurements read off a posed template's neutral-pose mesh."""

    specs: list[dict] = option([], "measurements: {name, kind, points, parts, at} each (see core/measurements); "
                                    "points name bones or landmarks; empty: the template's built-in set (the PIG's nine)")
    slab: float = option(0.01, "half-thickness of limb sections (limb_girth; world units); body sections are exact "
                                 "plane cuts of the surface")
    max_residual_share: float = option(0.05, "flag a fit whose 95th-percentile cloud-to-mesh distance exceeds this "
                                       "share of the body size (its box diagonal)", min=0)
    max_floor_gap_share: float = option(0.02, "flag a fit whose lowest point is further than this share of the body "
                                        "size above (or below) the floor clean-cloud found", min=0)
    max_pose_change: float = option(0.6, "flag a measurement whose pose-normalised and raw-pose values differ by more "
                                    "than this share of the larger (a section collapsed by the re-posing; a walking "
                                    "pose alone moves a chest section by up to half)", min=0)
    on_flag: Literal["warn", "fail"] = option("warn", "a flagged measurement: write it with its flags and warn, or "
                                              "write nothing")


@section("landmarks")
@dataclass
class LandmarksConfig:
    """Named surface points of the template, for `fit --points` keypoints and `measure`."""

    vertices: dict = option({}, "name: [vertex indices] of the template mesh (their mean); "
                                "empty: the template's built-in set (the PIG's)")
    map: dict = option({}, "keypoint name of your detector project: the template landmark it is (null: none), "
                           "e.g. {withers_h: withers, girth_1: null}; with a map, every name must be covered")


@section("pose")
@dataclass
class PoseConfig:
    """`animrecon pose`: pose a template with given or random joint angles."""

    frames: int = option(1, "frames to write when angles are random or interpolated", min=1)
    random_deg: float = option(0.0, "std. dev. of random joint angles added to the given ones (degrees)")
    write_meshes: bool = option(True, "also write one PLY mesh per frame under meshes/")


@section("fit")
@dataclass
class FitConfig:
    """`animrecon fit`: the template fitted to 3D keypoints, silhouettes and colours (BioMTBee)."""

    w_kp: float = option(1.0, "weight of E_kp, the visibility-weighted L1 keypoint term (per body length)")
    w_mask: float = option(1.0, "weight of E_mask, the L2 silhouette term")
    w_rgb: float = option(0.2, "weight of E_rgb, the silhouette-weighted L1 colour term")
    w_sym: float = option(1.0, "weight of E_sym, bilateral symmetry of the bone scales")
    w_kine: float = option(1.0, "weight of E_kine, the squared hinge on joint limits")
    w_temp: float = option(0.1, "weight of E_temp, smoothness of consecutive joint angles")
    w_rest: float = option(0.03, "weight of E_rest, the squared joint angles (rad^2): settles those the data cannot "
                           "tell (a segment's twist), so that a fit started at any frame (a part) finds the same")
    ablate: list[str] = option([], "terms switched off (ablations: sym, kine, mask, rgb, temp, rest), as the --no-* "
                            "flags do")
    stage1_frames: int = option(4, "Stage I (shape, scale, colours): this many evenly spaced frames", min=1)
    stage1_kp_iters: int = option(200, "Stage I iterations on the keypoints alone (no rendering)", min=0)
    stage1_iters: int = option(60, "Stage I iterations on all terms", min=0)
    stage2_kp_iters: int = option(60, "Stage II iterations per frame on the keypoints alone", min=0)
    stage2_iters: int = option(30, "Stage II iterations per frame on all terms", min=0)
    batch_frames: int = option(1, "Stage II: consecutive frames optimised together (more on a GPU)", min=1)
    max_gap_frames: int = option(1, "Stage II: the temporal term joins frames at most this many frame numbers apart; "
                                 "after a longer gap a frame starts afresh", min=1)
    lr: float = option(0.02, "Adam learning rate of the rotations (rad); the others scale from it")
    patience: int = option(15, "stop a stage after this many iterations without improvement", min=1)
    tol: float = option(1e-4, "relative loss improvement that counts as one")
    render_px: int = option(160, "longest image side (px) at which silhouettes and colours are compared", min=8)
    sigma: float = option(0.1, "soft silhouette sharpness at the render size (px^2); small keeps thin legs sharp")
    gamma: float = option(1e-4, "soft z-buffer temperature of the silhouette and colour renders")
    filled_weight: float = option(0.3, "E_kp weight of keypoints BPST filled from fewer than 2 views")
    overlay_frames: int = option(3, "frames drawn in overlay PNGs (evenly spaced)", min=0)
    write_meshes: bool = option(True, "also write one PLY mesh per frame under meshes/fit/")


@section("fit_monocular")
@dataclass
class FitMonocularConfig:
    """`animrecon fit --monocular`: the template fitted to one camera's dense cues (4D-Animal)."""

    w_obj: float = option(100.0, "weight of L_obj, the two-way Chamfer of mask pixels and projected vertices "
                          "(squared, in half image sides), at the end of the staged schedule")
    w_pix: float = option(1.0, "weight of L_pix, correspondences' pixels against their vertices' projections "
                          "(in image sides)")
    w_time: float = option(1.0, "weight of L_time, point tracks against the vertices they start on (in image sides)")
    w_part: float = option(1.0, "weight of L_part, per part the Chamfer of the part mask's pixels and the projected "
                           "vertices of its template region, until the first milestone (then 1e-4 of it)")
    w_mask: float = option(1.0, "weight of the L2 silhouette term through the soft renderer (in the staged schedule "
                           "it rises with L_obj's)")
    w_rgb: float = option(0.2, "weight of the silhouette-weighted L1 colour term (with frames.h5)")
    w_sym: float = option(1.0, "weight of bilateral symmetry of the bone scales")
    w_kine: float = option(1.0, "weight of the squared hinge on joint limits")
    w_temp: float = option(0.1, "weight of smoothness of consecutive joint angles (in the staged schedule a tenth of "
                           "it until the last milestone)")
    w_root: float = option(10.0, "weight of L_root, the root translation's squared acceleration in body lengths a "
                           "frame^2 (one camera sees depth least: without it a free frame's depth wobbles)")
    w_lap: float = option(1000.0, "weight of L_lap, the Laplacian of the vertex offsets (in body lengths)")
    w_offset: float = option(10.0, "weight of L_offset, the offsets' mean squared length (in body lengths)")
    w_floor: float = option(10.0, "weight of L_floor, the lowest vertex's height above ``floor`` squared (in body "
                            "lengths), in every frame; the PIG fly-around at 1000: held-out IoU 0.897, joints 3.35% of "
                            "the body (at 10: 0.922, 1.87%; without a floor 0.922, 3.23%)")
    floor: list[float] = option([], "the floor the animal walks on, [a, b, c, d]: the plane a x + b y + c z + d = 0 "
                                "in cameras.h5's world frame, (a, b, c) pointing up (a calibration board laid on "
                                "the arena's floor: [0, 0, 1, 0]); its lowest point rests on it in every frame. "
                                "One camera sees depth by size alone; the floor fixes it along the camera's ray. "
                                "[]: no floor (an animal that climbs, jumps or flies)")
    offsets: bool = option(False, "fit per-vertex offsets of the rest surface (the schedule's last phase); off by "
                           "default until a bench shows them helping (synth tiny's short fit: not yet)")
    ablate: list[str] = option([], "terms switched off (obj, pix, time, part, mask, rgb, sym, kine, temp, root, "
                               "lap, offset, floor)")
    regions: dict = option({}, "part-mask regions of several template parts, e.g. {leg: [L_F_LEG, R_F_LEG, L_B_LEG, "
                           "R_B_LEG]}: a part mask labelled with any of them is matched to all their vertices; "
                           "the other template parts are regions of their own")
    part_points: int = option(200, "part-mask pixels sampled per frame for L_part, in proportion to each part's area",
                              min=1)
    schedule: Literal["staged", "one-step"] = option("staged", "staged: global poses first, then joint angles and "
                                                     "shape, then colours, L_obj rising (and L_pix falling to "
                                                     "pix_final) at the paper's milestones; one-step: everything "
                                                     "from the start")
    pix_final: float = option(1.0, "L_pix's share of w_pix at the staged schedule's end: it falls tenfold at the "
                              "second and third milestones to this (the paper's 0.002); 1: it stays. The PIG "
                              "fly-around, 200 frames: MPJPE 3.23% and 3.48% (two scenes) against 3.49% and 3.62% "
                              "at 0.002 (the silhouette alone prefers poses the correspondences disagree with)",
                              min=0)
    iters: int = option(0, "Adam steps over the whole sequence (the milestones scale with it); 0: enough for each "
                           "frame to be in 32 windows, and at least 400", min=0)
    batch_frames: int = option(8, "frames per step (a mini-batch of the sequence)", min=1)
    lr: float = option(0.02, "Adam learning rate of the rotations (rad); the others scale from it")
    patience: int = option(1000, "stop after this many steps without improvement", min=1)
    tol: float = option(1e-4, "relative loss improvement that counts as one")
    render_px: int = option(128, "longest image side (px) at which the cues are compared; thin limbs want more "
                            "(synth small's bee at its full 320 px, fitted from above: its other cameras' IoU 0.79-0.82 "
                            "against 0.77-0.80 at 128, where a tarsus is under a pixel wide)", min=8)
    sigma: float = option(0.5, "soft silhouette sharpness at the render size (px^2)")
    gamma: float = option(1e-4, "soft z-buffer temperature of the silhouette and colour renders")
    per_frame: Literal["free", "network"] = option("free", "each frame's pose: free (its own parameters), or from "
                                                   "the feature network (4D-Animal: the frame's image features, "
                                                   "--features, and a positional encoding of its index, through "
                                                   "a small MLP, so neighbouring frames are tied)")
    fit_scale: bool = option(False, "fit the global scale too: one camera cannot tell a larger animal from a nearer "
                             "one, so by default the template keeps its own size and the depth follows from it; "
                             "with a floor the depth is known and the outline gives the size (synth small's bee, "
                             "its other cameras' IoU 0.71 against 0.54 with its measured length)")
    light: Literal["camera", "world", "none"] = option("camera", "the fitted colours' light: ambient and one "
                                                       "directional light, fixed to the camera (a lamp on it, light "
                                                       "from behind the camera) or to the world (the sun), its "
                                                       "direction and share fitted with the colours; none: unlit")
    fit_proportions: bool = option(False, "fit per-bone proportions too: one camera constrains them little, and "
                                   "fitted they drifted (the PIG fly-around: 3% small, held-out IoU 0.849 against "
                                   "0.878 with the template's); where the legs' lengths set how high the body "
                                   "stands over the floor they pay (synth small's bee from above, with fit_scale: "
                                   "its other cameras' IoU 0.77-0.80 against 0.74-0.76)")
    scale_keypoints: list[str] = option([], "two template keypoints whose distance was measured on the animal "
                                        "(a rigid pair: it is taken in the rest pose): sets its size, so one camera's "
                                        "depths follow from it (calibrate's setting of the same name, for the animal)")
    scale_length: float = option(0.0, "their distance, in the template's units", min=0)
    focal_px: float = option(0.0, "with no cameras.h5: the assumed camera's focal length (px); 0: 1.2 times the "
                             "longer image side (COLMAP's guess for an unknown lens)", min=0)
    hidden_weight: float = option(0.05, "L_obj weight of a vertex the face buffer says is hidden (4D-Animal's)", min=0)
    confidence: float = option(0.5, "correspondences at or below this confidence are left out of L_pix", min=0)
    mask_points: int = option(2000, "mask pixels sampled per frame for L_obj", min=10)
    obj_vertices: int = option(3000, "template vertices (a fixed random draw; all when it has fewer) whose "
                               "projections L_obj and L_part compare with the masks: the PIG's 11,239 cost four "
                               "times as much for the same fit", min=10)
    overlay_frames: int = option(3, "frames drawn in overlay PNGs (evenly spaced)", min=0)
    held_out: list[int] = option([], "4D-Animal's protocol, e.g. [15, 5]: blocks of 15 fitted frames, then 5 held "
                                 "out (their poses interpolated; evaluate scores them apart); []: fit every frame")


@section("fit_points")
@dataclass
class FitPointsConfig:
    """`animrecon fit --points`: the template fitted to a clean point cloud (cattle SSM pipeline)."""

    w_kp: float = option(1.0, "weight of E_kp, landmarks against the scan keypoints (L1 per body length)")
    w_data: float = option(1.0, "weight of E_data, robust two-way point-to-surface distances")
    w_pose: float = option(0.2, "weight of E_pose, Mahalanobis distance to the pose prior")
    w_shape: float = option(0.01, "weight of E_shape, Mahalanobis distance to the shape prior")
    w_rotate: float = option(1.0, "weight of E_rotate, rotation about the axes of rotate_axes")
    w_kine: float = option(1.0, "weight of E_kine, the squared hinge on joint limits")
    w_sym: float = option(1.0, "weight of E_sym, bilateral symmetry of the bone scales (no shape model)")
    kp_iters: int = option(60, "iterations on the keypoints and priors alone (pose and similarity)", min=0)
    iters: int = option(150, "iterations on every term", min=0)
    lr: float = option(0.02, "Adam learning rate of the rotations (rad); the others scale from it")
    patience: int = option(30, "stop after this many iterations without improvement", min=1)
    tol: float = option(1e-5, "relative loss improvement that counts as one")
    sigma: float = option(0.01, "E_data: robust kernel scale (world units), about the scan's noise")
    sigma_start: float = option(4.0, "E_data: the kernel (and the gate) starts this many times sigma wide and "
                                     "narrows to sigma over the first half of the iterations, so that parts "
                                     "further off than sigma (a cow's thighs on a pig's proportions) are pulled in too",
                                min=1)
    model_to_scan: float = option(0.5, "E_data: weight of the model -> scan direction")
    gate: float = option(2.0, "E_data: model -> scan pairs count within gate x sigma only")
    normal_min: float = option(0.0, "E_data: pairs whose normals' cosine is below this are dropped")
    refresh: int = option(10, "nearest neighbours are searched again every this many iterations", min=1)
    pose_sd: float = option(0.3, "pose prior without a shape model's: theta ~ N(0, pose_sd^2) (rad)")
    shape_sd: float = option(0.05, "shape prior without a shape model: per-bone scales ~ N(1, shape_sd^2)")
    rotate_axes: dict = option({}, "E_rotate: bone name (or '*': every bone) -> local axes [x, y, z] whose "
                                   "rotation costs, e.g. {'*': [x]}")
    max_points: int = option(10000, "use at most this many scan points (evenly subsampled; 0: all)", min=0)
    max_vertices: int = option(2000, "E_data compares at most this many template vertices, spread evenly over "
                                     "its surface (0: all); measure reads the whole mesh", min=0)
    hooves_from_floor: bool = option(True, "without hoof keypoints, take the hooves from the feet on the floor "
                                           "clean-cloud found (the lowest points' four largest clusters)")


@section("track_gs")
@dataclass
class TrackGSConfig:
    """`animrecon track-gs`: joint angles from pixels by Gaussian splats rigged to the model (GHOST)."""

    gaussians: int = option(3000, "splats, initialised on the model's surface at the reference pose", min=1)
    ref_frame: int = option(0, "the reference frame: its pose comes from --init, its views fit the splats", min=0)
    ref_iters: int = option(300, "reference fit iterations", min=0)
    ref_lr: float = option(0.01, "reference fit learning rate (orientations, log scales, colours)")
    ref_move: float = option(0.05, "reference fit: the splat means' step, as this share of ref_lr body lengths "
                                   "(0: they stay on the model's surface)")
    w_mask: float = option(0.5, "weight of the L1 alpha-to-mask term (reference and tracking)")
    w_normal: float = option(0.05, "reference: 2DGS normal consistency with the rendered depth")
    w_distortion: float = option(0.0, "reference: 2DGS depth distortion (per body length)")
    w_parts: float = option(0.1, "reference, with --parts: cross-entropy of the splats' composited part "
                                 "probabilities against the part labels")
    relocate_every: int = option(50, "reference: relocate dead splats (MCMC) every this many iterations", min=1)
    dead_opacity: float = option(0.005, "reference: splats below this opacity are dead")
    rigging: Literal["template", "distance"] = option("template", "blend weights: the template's skinning "
                                                                  "weights at each splat, or GHOST's softmax of bone distances")
    tau: float = option(0.02, "rigging 'distance': softmax temperature, as a share of the body length")
    bones_per_splat: int = option(4, "each splat follows its this many most weighted bones", min=1)
    dofs: list[str] = option([], "coordinates to track (root_rx .. root_tz, BONE_x/y/z, or patterns such as "
                                   "'*_coxa_?'); empty: every free one")
    couple: dict = option({}, "MJCF models: joint couplings {joint: [source_joint, c0, c1, ...]} (source null: "
                              "held at qpos0 + c0), beside the model's own equalities")
    track_iters: int = option(60, "iterations per frame", min=0)
    lr: float = option(0.012, "Adam step of the joint angles (rad); root rotation half, translation x body / 4")
    w_limits: float = option(0.01, "weight of the joint-limit hinge (GHOST eq. 4, lambda_b)")
    pyramid: int = option(3, "tracking compares images at this many scales (each half the one before; 1: GHOST's "
                             "one scale)")
    w_anchor: float = option(0.01, "weight of an anchor to the previous frame's angles, across a batch smoothness "
                                   "(0: off; beyond GHOST)")
    batch_frames: int = option(1, "consecutive frames optimised together (beyond GHOST; more on a GPU)", min=1)
    extrapolate: bool = option(True, "start each frame at constant velocity from the two before (else: the previous)")
    max_gap_frames: int = option(1, "a frame follows the one before when their frame numbers are at most this far "
                                 "apart; after a longer gap it starts from --init's pose, tied to nothing before", min=1)
    patience: int = option(15, "stop a frame after this many iterations without improvement", min=1)
    tol: float = option(1e-4, "relative loss improvement that counts as one")
    render_px: int = option(128, "longest side (px) of the views as compared", min=8)
    crop: float = option(0.15, "compare the box around each view's mask, grown by this share of its side "
                               "(0: the whole frame)")
    fps: float = option(100.0, "frame rate for the .mot file's time column when --init does not record one")
    overlay_frames: int = option(3, "frames drawn in overlay PNGs (evenly spaced)", min=0)


@section("export")
@dataclass
class ExportConfig:
    """`animrecon export`: results into glTF (Blender, three.js), C3D, anipose CSV and MP4 (docs/export.md)."""

    format: str = option("auto", "output format: auto (from --to's extension), glb, gltf, c3d, anipose-csv, mp4")
    up: Literal["z", "y", "x", "-z", "-y", "-x"] = option("z", "glTF: the world axis that is up (glTF is y-up; every "
                                                           "synth scene and shipped model is z-up)")
    max_influences: int = option(0, "glTF: bone weights kept per vertex, the strongest, renormalised "
                                    "(0: all, in sets of four: JOINTS_0/WEIGHTS_0, JOINTS_1/WEIGHTS_1 ...)", min=0)
    fps: float = option(0.0, "frame rate when neither the result nor the inputs it was made from record one "
                             "(0: refuse, and say so)", min=0)
    video_camera: str = option("", "mp4: the camera to draw (empty: a grid of every camera)")
    video_width: int = option(1280, "mp4: the widest the video may be (px); larger footage is scaled down", min=16)


@section("evaluate")
@dataclass
class EvaluateConfig:
    """`animrecon evaluate`: score a result against ground truth."""

    pck_threshold: float = option(0.35, "3D-PCK distance threshold, in the data's units (BioMTBee: 0.35 mm)")
    violation_deg: list[float] = option([0.0, 10.0, 20.0, 30.0], "joint-limit violation margins (degrees); 0: any violation")
    reprojection_points: int = option(512, "3D points used to compare camera projections when none are given", min=1)


# values ``animrecon init`` wrote into every project before they became "auto" (0.9): a project
# made then still sets them, so it is told the default changed
FORMER_DEFAULTS = {("calibrate", "threshold_px"): 1.0, ("calibrate", "ba_threshold_px"): 2.0,
                   ("triangulate", "threshold_px"): 3.0, ("triangulate", "ransac_threshold_px"): 5.0,
                   ("triangulate", "lambda_t"): 1.0}


def former_defaults(section: str, mapping: dict | None) -> list[str]:
    """The keys of a config file's ``section`` that hold a value that used to be the default
    and no longer is (``FORMER_DEFAULTS``), as ``key: value`` with the new default."""
    out = []
    for key, value in (mapping or {}).items():
        old = FORMER_DEFAULTS.get((section, key))
        if old is not None and value == old:
            new = next(f.default for f in dataclasses.fields(SECTIONS[section]) if f.name == key)
            out.append(f"{section}.{key}: {value} (the default is now {new})")
    return out


def _type_name(tp) -> str:
    origin = typing.get_origin(tp)
    if origin is Literal:
        return " | ".join(repr(a) for a in typing.get_args(tp))
    if origin in (list, tuple):
        return f"list of {_type_name(typing.get_args(tp)[0])}"
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_type_name(a) for a in typing.get_args(tp))
    return getattr(tp, "__name__", str(tp))


def _coerce(value: Any, tp, where: str) -> Any:
    """Check ``value`` against the annotation ``tp``; return it (ints widen to float)."""
    origin = typing.get_origin(tp)
    if tp is type(None) and value is None:
        return None
    if origin in (typing.Union, types.UnionType):
        for arg in typing.get_args(tp):
            try:
                return _coerce(value, arg, where)
            except ConfigError:
                pass
    elif origin is Literal:
        if value in typing.get_args(tp):
            return value
    elif origin in (list, tuple):
        if isinstance(value, (list, tuple)):
            (item,) = typing.get_args(tp)[:1]
            return [_coerce(v, item, f"{where}[{i}]") for i, v in enumerate(value)]
    elif tp is bool:
        if isinstance(value, bool):
            return value
    elif tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif tp is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
    elif tp is str:
        if isinstance(value, str):
            return value
    elif tp is dict:  # a free-form mapping, checked by the stage that reads it
        if isinstance(value, dict):
            return value
    raise ConfigError(f"{where}: expected {_type_name(tp)}, got {value!r}")


def _unknown_key(key: str, known, where: str) -> ConfigError:
    close = difflib.get_close_matches(key, list(known), n=1)
    hint = f" (did you mean '{close[0]}'?)" if close else ""
    return ConfigError(f"{where}: unknown key '{key}'{hint}")


def build_section(name: str, *layers: tuple[str, dict | None]):
    """Resolve section ``name`` from ``(source, mapping)`` layers, lowest priority first.

    ``source`` names where a layer came from (a file path or "command line") for messages;
    ``None`` values in a layer mean "not given" and are skipped.
    """
    cls = SECTIONS[name]
    hints = typing.get_type_hints(cls)
    least = {f.name: f.metadata.get("min") for f in dataclasses.fields(cls)}
    values: dict[str, Any] = {}
    for source, mapping in layers:
        for key, value in (mapping or {}).items():
            if value is None:
                continue
            if key not in hints:
                raise _unknown_key(key, hints, f"{source}: {name}")
            where = f"{source}: {name}.{key}"
            values[key] = _coerce(value, hints[key], where)
            if least[key] is not None and isinstance(values[key], (int, float)) and not values[key] >= least[key]:
                raise ConfigError(f"{where}: expected a value >= {least[key]:g}, got {value!r}")
    return cls(**values)


def read_config_file(path: Path) -> dict[str, dict]:
    """Read a project YAML file; check its top-level keys are known sections."""
    from animrecon.io.yamlfile import read_yaml

    data = read_yaml(path, "config file", ConfigError)
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping of sections, got {type(data).__name__}")
    for key, value in data.items():
        if key not in SECTIONS:
            raise _unknown_key(str(key), SECTIONS, str(path))
        if value is not None and not isinstance(value, dict):
            raise ConfigError(f"{path}: section '{key}' must be a mapping, got {value!r}")
        # validate eagerly so a typo anywhere in the file is reported, not only in the stage run
        build_section(key, (str(path), value))
    return {k: (v or {}) for k, v in data.items()}


def switched_off(cfg, section: str, given, allowed, where) -> set[str]:
    """The terms a fitter leaves out: ``given`` (its --no-* flags) and ``cfg.ablate`` (the
    section's list); a one-line error, naming ``where`` (the config file), for a term that is
    not one of ``allowed``."""
    off = set(given) | set(cfg.ablate)
    unknown = off - set(allowed)
    if unknown:
        raise ConfigError(f"{where or section}: {section}.ablate: cannot switch off '{sorted(unknown)[0]}' "
                          f"(one of {', '.join(allowed)})")
    return off


def settings_for(cls, cfg, terms: tuple[str, ...] = (), **given):
    """A fitter's settings dataclass (which has no defaults of its own) filled from its config
    section by field name, so the config is the one source of defaults; a ``weights`` field
    gets ``{term: cfg.w_<term>}`` for ``terms``; ``given`` sets fields outright."""
    values = {}
    for f in dataclasses.fields(cls):
        if f.name in given:
            values[f.name] = given[f.name]
        elif f.name == "weights":
            values["weights"] = {k: float(getattr(cfg, f"w_{k}")) for k in terms}
        else:
            values[f.name] = getattr(cfg, f.name)  # AttributeError: a setting the config lacks (a bug)
    return cls(**values)


def parse_settings(settings: list[str], where: str = "--set") -> dict[str, dict]:
    """``SECTION.KEY=VALUE`` strings (VALUE in YAML: ``25``, ``[0, 1, 0]``, ``warn``) as
    {section: {key: value}}, each checked as a config file's keys are."""
    out: dict[str, dict] = {}
    for text in settings:
        name, sep, value = text.partition("=")
        section, dot, key = name.strip().partition(".")
        if not sep or not dot or not key:
            raise ConfigError(f"{where} {text!r}: expected SECTION.KEY=VALUE (e.g. fit.stage1_iters=25)")
        if section not in SECTIONS:
            raise _unknown_key(section, SECTIONS, where)
        try:
            parsed = yaml.safe_load(value) if value.strip() else ""
        except yaml.YAMLError as exc:
            raise ConfigError(f"{where} {text!r}: the value is not YAML ({exc})") from None
        out.setdefault(section, {})[key] = parsed
        build_section(section, (where, out[section]))
    return out


def section_to_dict(obj) -> dict:
    return dataclasses.asdict(obj)


def default_config_yaml(values: dict[str, dict] | None = None) -> str:
    """Every section with its defaults, each key preceded by its help line; ``values``
    ({section: {key: value}}) replace defaults (validated)."""
    values = values or {}
    for name, overrides in values.items():
        build_section(name, ("values", overrides))
    lines = [
        "# animrecon project configuration.",
        "# Every key is optional: a missing key takes the default shown here, and a flag on the",
        "# command line overrides both. Unknown keys are rejected.",
    ]
    for name, cls in SECTIONS.items():
        lines += ["", f"# {(cls.__doc__ or '').strip()}", f"{name}:"]
        for f in dataclasses.fields(cls):
            default = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
            default = values.get(name, {}).get(f.name, default)
            dumped = yaml.safe_dump(default, default_flow_style=True).strip()
            dumped = dumped.removesuffix("\n...").removesuffix(" ...").strip()
            lines += [f"  # {f.metadata.get('help', '')}", f"  {f.name}: {dumped}"]
    return "\n".join(lines) + "\n"
