"""Artifact schemas: what each HDF5 artifact holds, with dims and units.

A schema has a name (``animrecon.<kind>``), a version ``major.minor`` (a reader accepts any
minor version of its major and refuses a newer major), and datasets, each with its ``dims``
(axis names; a digit is a fixed size, a name must agree across the file's datasets) and its
unit: ``"world"`` means the artifact's length unit (its ``units`` attribute), ``""`` unitless.

``docs/artifacts.md`` is generated from this module (``python -m animrecon.io.schemas``) and a
test keeps the two in step.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class DatasetSpec:
    dims: tuple[str, ...]
    doc: str
    unit: str = ""
    required: bool = True


@dataclass(frozen=True)
class Schema:
    name: str
    version: tuple[int, int]
    doc: str
    datasets: dict[str, DatasetSpec] = field(default_factory=dict)

    @property
    def version_str(self) -> str:
        return f"{self.version[0]}.{self.version[1]}"


SCHEMAS: dict[str, Schema] = {}


def register(schema: Schema) -> Schema:
    SCHEMAS[schema.name] = schema
    return schema


def D(dims: str, doc: str, unit: str = "", required: bool = True) -> DatasetSpec:
    """Shorthand: ``D("T K 3", "...", "world")``."""
    return DatasetSpec(tuple(dims.split()), doc, unit, required)


TEMPLATE = register(Schema(
    "animrecon.template", (1, 0),
    "A skinned, articulated surface model (rest pose) with keypoints, limits and symmetry.",
    {
        "vertices": D("N 3", "rest-pose vertex positions", "world"),
        "faces": D("F 3", "triangles, vertex indices, counter-clockwise seen from outside"),
        "bone_names": D("B", "bone names, in topological order (root first)"),
        "parents": D("B", "parent bone index, -1 for the root; parent < child"),
        "rest_transforms": D("B 4 4", "bind transform A_b: bone frame to world in the rest pose", "world"),
        "skin/vertex": D("S", "sparse LBS weights W (N, B): vertex index of each entry"),
        "skin/bone": D("S", "sparse LBS weights: bone index of each entry"),
        "skin/weight": D("S", "sparse LBS weights: value; rows sum to 1"),
        "keypoint_names": D("K", "keypoint names"),
        "keypoint_map/keypoint": D("Q", "sparse mapping matrix M (K, N): keypoint index"),
        "keypoint_map/vertex": D("Q", "sparse mapping matrix M: vertex index"),
        "keypoint_map/weight": D("Q", "sparse mapping matrix M: value; rows sum to 1"),
        "joint_limits": D("B 3 2", "lower/upper limit of each axis-angle component of theta", "rad"),
        "locked_axes": D("B 3", "true where an axis may not rotate"),
        "bone_pairs": D("P 2", "bilateral bone pairs (left, right)"),
        "mirror": D("N", "index of each vertex's mirror image"),
        "part_labels": D("N", "part index of each vertex"),
        "part_names": D("L", "part names"),
        "vertex_colors": D("N 3", "per-vertex RGB in 0..1"),
    },
))

POSE = register(Schema(
    "animrecon.pose", (1, 2),
    "A template posed over T frames: parameters and the resulting geometry.",
    {
        "theta": D("T B 3", "per-frame relative bone rotations, axis-angle", "rad"),
        "beta": D("B 3", "per-bone anisotropic scale along the bone's local axes"),
        "scale": D("3", "global scale along the model's axes"),
        "rotation": D("T 3", "global rotation phi, axis-angle", "rad"),
        "translation": D("T 3", "global translation gamma", "world"),
        "vertices": D("T N 3", "posed vertices", "world"),
        "joints": D("T B 3", "posed joint (bone origin) positions", "world"),
        "keypoints": D("T K 3", "posed keypoints M V", "world"),
        "bone_names": D("B", "bone names"),
        "keypoint_names": D("K", "keypoint names"),
        "rest_vertices": D("N 3", "with a shape model: the individual's rest mesh (the template's otherwise)", "world",
                           required=False),
        "rest_joints": D("B 3", "with a shape model: the individual's rest joints", "world", required=False),
        "frames": D("T", "frame numbers of the rows (from the keypoints fitted); absent: 0 .. T-1", required=False),
    },
))

FIT = register(Schema(
    "animrecon.fit", (1, 3),
    "A template fitted to a recording (`animrecon fit`, `fit --monocular`) or to a point cloud (`fit --points`): the pose "
    "datasets plus losses; each mode adds its own.",
    {
        **POSE.datasets,
        "loss": D("T", "weighted total energy of each frame at the end of the fit"),
        "terms": D("T E", "each energy term (unweighted) of each frame at the end of the fit"),
        "term_names": D("E", "names of the energy terms (multi-view: kp, mask, rgb, sym, kine, temp, rest; "
                             "points: kp, data, pose, shape, rotate, kine, sym; monocular: obj, pix, time, part, mask, rgb, sym, kine, "
                             "temp, lap, offset)"),
        "weights": D("E", "the weight of each term (monocular: at the schedule's last step)"),
        "colors": D("N 3", "multi-view: fitted per-vertex RGB f in 0..1", required=False),
        "stage1_frames": D("S", "multi-view: frames Stage I fitted the shape on", required=False),
        "stage1_history": D("I", "multi-view: Stage I total loss per iteration", required=False),
        "stage2_history": D("T J", "multi-view: Stage II total loss per iteration of each frame (NaN after it "
                                   "stopped)", required=False),
        "stage2_seconds": D("T", "multi-view: Stage II wall-clock time of each frame", "s", required=False),
        "history": D("I", "points and monocular: total loss per iteration (points: attribute data_from, where E_data joined)",
                     required=False),
        "shape_coeffs": D("C", "points with a shape model: whitened PCA coefficients z", required=False),
        "landmarks": D("T L 3", "points: the template's landmarks on the fitted mesh", "world", required=False),
        "landmark_names": D("L", "points: landmark names", required=False),
        "offsets": D("N 3", "monocular: the fitted per-vertex offsets of the template's rest surface", "world",
                     required=False),
        "camera_K": D("T 3 3", "monocular: the fitted camera's intrinsics at each frame (its full-size images)", "px",
                      required=False),
        "camera_R": D("T 3 3", "monocular: the fitted camera's rotation at each frame (world to camera, OpenCV; "
                               "the same each frame for a static camera)", required=False),
        "camera_t": D("T 3", "monocular: the fitted camera's translation at each frame (world to camera)", "world",
                      required=False),
        "light": D("4", "monocular: the colours' light, the unit direction towards it (in the camera's frame or "
                        "the world's: attribute light) and its directional share; colors are the albedo in full light",
                   required=False),
    },
))

KEYPOINTS2D = register(Schema(
    "animrecon.keypoints2d", (1, 1),
    "2D keypoints per camera and frame; missing = NaN. Attribute `fps` where the source records it.",
    {
        "frames": D("T", "frame number of each row as recorded (a video's frame index); absent: 0 .. T-1",
                    required=False),
        "keypoints": D("C T K 2", "pixel coordinates (x right, y down; pixel centres at integers)", "px"),
        "confidence": D("C T K", "detector confidence in 0..1 (ground truth: 1 visible, 0 occluded)"),
        "camera_names": D("C", "camera names, in natural order"),
        "keypoint_names": D("K", "keypoint names"),
    },
))

KEYPOINTS3D = register(Schema(
    "animrecon.keypoints3d", (1, 1),
    "3D keypoints over time; missing = NaN.",
    {
        "keypoints": D("T K 3", "3D keypoint positions, NaN where missing", "world"),
        "keypoint_names": D("K", "keypoint names"),
        "confidence": D("T K", "confidence in 0..1", required=False),
        "frames": D("T", "frame numbers of the rows; absent: 0 .. T-1", required=False),
    },
))

POINTS3D = register(Schema(
    "animrecon.points3d", (1, 1),
    "Triangulated 3D keypoints with their quality; missing = NaN. Attribute `fps` where keypoints2d.h5 records it.",
    {
        "frames": D("T", "frame numbers (from keypoints2d.h5); absent: 0 .. T-1", required=False),
        "keypoints": D("T K 3", "3D keypoint positions", "world"),
        "reprojection_error": D("T K", "median reprojection error over the inlier views", "px"),
        "views": D("T K", "number of inlier views"),
        "flags": D("T K", "bit 1: fewer than 2 inlier views (filled by the temporal and segment terms); "
                          "bit 2: never seen (NaN)"),
        "keypoint_names": D("K", "keypoint names"),
        "segments": D("S 2", "keypoint index pairs whose lengths are shared across frames"),
        "segment_lengths": D("S", "their estimated lengths", "world"),
    },
))

CAMERAS = register(Schema(
    "animrecon.cameras", (1, 1),
    "Calibrated OpenCV pinhole cameras: x_cam = R X + t, distortion [k1, k2, p1, p2, k3]. File "
    "attributes: `method` (how they were made) and `world`: `keypoints` when calibrated from keypoints "
    "alone (an arbitrary world frame: evaluate leads with similarity-aligned figures), `given` when "
    "imported or refined from a calibration file. Moving cameras (a phone walking round the animal, "
    "structure from motion per frame) add a time axis: `frame_numbers` with `frame_R` and `frame_t` "
    "(NaN where a camera has no pose at a frame), and `frame_K` when the intrinsics change too; "
    "`K`, `R` and `t` then hold each camera's first posed frame.",
    {
        "names": D("C", "camera names, in natural order"),
        "image_size": D("C 2", "image (width, height)", "px"),
        "K": D("C 3 3", "intrinsic matrix", "px"),
        "dist": D("C 5", "distortion coefficients k1, k2, p1, p2, k3"),
        "R": D("C 3 3", "world-to-camera rotation"),
        "t": D("C 3", "world-to-camera translation", "world"),
        "frame_numbers": D("T", "moving cameras: the frame number of each pose below", required=False),
        "frame_R": D("T C 3 3", "moving cameras: world-to-camera rotation at each frame", required=False),
        "frame_t": D("T C 3", "moving cameras: world-to-camera translation at each frame", "world", required=False),
        "frame_K": D("T C 3 3", "zooming cameras: the intrinsic matrix at each frame", "px", required=False),
    },
))

MASKS = register(Schema(
    "animrecon.masks", (1, 0),
    "Silhouette masks per camera and frame.",
    {
        "masks": D("C T H W", "1 inside the animal, 0 outside (or part label, 0 = background)"),
        "camera_names": D("C", "camera names"),
        "frames": D("T", "frame index of each mask"),
    },
))

TRACKS = register(Schema(
    "animrecon.tracks", (1, 0),
    "2D point tracks of one camera (CoTracker, TAPIR / BootsTAP), in the camera's pixels.",
    {
        "tracks": D("N T 2", "position of each point in each frame (x right, y down), NaN where unknown", "px"),
        "visible": D("N T", "whether the tracker saw the point in the frame"),
        "frames": D("T", "frame number of each column (those of masks.h5 when present)"),
        "camera_names": D("1", "the camera the tracks were made in"),
    },
))

CORRESPONDENCES = register(Schema(
    "animrecon.correspondences", (1, 0),
    "Pixel-to-template-vertex correspondences of one camera (CSE-style), up to P per frame.",
    {
        "pixels": D("T P 2", "the pixel (x, y), NaN in padding", "px"),
        "vertex": D("T P", "the template vertex it shows, -1 in padding"),
        "confidence": D("T P", "the model's confidence in 0..1 (1 when it gave none; 0 in padding)"),
        "frames": D("T", "frame number of each row (those of masks.h5)"),
        "camera_names": D("1", "the camera the maps were made in"),
    },
))

MESHES = register(Schema(
    "animrecon.meshes", (1, 0),
    "Registered meshes with one topology (a shape or pose population) and their parameters.",
    {
        "vertices": D("M N 3", "vertices of each mesh", "world"),
        "faces": D("F 3", "triangles shared by all meshes"),
        "names": D("M", "mesh names"),
        "theta": D("M B 3", "pose of each mesh, axis-angle", "rad"),
        "beta": D("M B 3", "per-bone scale of each mesh"),
        "scale": D("M 3", "global scale of each mesh"),
    },
))

FRAMES = register(Schema(
    "animrecon.frames", (1, 0),
    "RGB video frames per camera.",
    {
        "frames": D("C T H W 3", "RGB images, uint8"),
        "camera_names": D("C", "camera names"),
        "frame_index": D("T", "frame number of each image"),
    },
))

MEASUREMENTS = register(Schema(
    "animrecon.measurements", (1, 0),
    "Body measurements per subject (animal or frame).",
    {
        "values": D("A M", "measured values, NaN where not measured", "world"),
        "names": D("M", "measurement names"),
        "subjects": D("A", "subject identifiers"),
    },
))


SSM = register(Schema(
    "animrecon.ssm", (1, 0),
    "A statistical shape model of one template's topology (`animrecon build-ssm`): shape = mean + "
    "sum_i z_i sqrt(variance_i) component_i, z ~ N(0, I).",
    {
        "mean": D("N 3", "mean rest mesh after generalized Procrustes alignment", "world"),
        "components": D("C N 3", "principal components, orthonormal as (C, 3N)"),
        "variances": D("C", "variance along each component", "world^2"),
        "explained": D("C", "share of the total variance each component explains"),
        "joint_mean": D("B 3", "rest joints of the mean (the template's joint regressor)", "world"),
        "joint_components": D("C B 3", "how the joints follow each component"),
        "faces": D("F 3", "triangles (the template's)"),
        "bone_names": D("B", "the template's bones"),
        "weights": D("N B", "SSDR skinning weights (py-dem-bones); absent: the template's", required=False),
        "pose_mean": D("B 3", "pose prior: mean theta", "rad", required=False),
        "pose_cov": D("D D", "pose prior: covariance of theta flattened (3B)", "rad^2", required=False),
        "quality/components": D("Q", "numbers of components of the quality curves"),
        "quality/compactness": D("Q", "cumulative explained variance share"),
        "quality/generalization": D("Q", "leave-one-out mean vertex error (NaN where too few shapes)", "world"),
        "quality/specificity": D("Q", "mean vertex distance of model samples to the nearest training shape",
                                 "world"),
        "training_names": D("M", "the training meshes"),
    },
))


TRACK = register(Schema(
    "animrecon.track", (1, 0),
    "Joint coordinates tracked from pixels by rigged 2D Gaussian splats (`animrecon track-gs`, GHOST).",
    {
        "q": D("T D", "the rig's coordinates per frame: angles in rad, root translation in world units"),
        "q_deg": D("T D", "the same with angles in degrees (translations unchanged)"),
        "dof_names": D("D", "coordinate names (root_rx .. root_tz, then bone_axis; or MJCF joint names)"),
        "tracked": D("D", "true where a coordinate was tracked (the others followed the initial pose)"),
        "angular": D("D", "true where a coordinate is an angle"),
        "frames": D("T", "frame numbers"),
        "loss": D("T", "final photometric + limit energy of each frame (the reference frame: its fit)"),
        "iterations": D("T", "optimiser iterations of each frame"),
        "seconds": D("T", "wall-clock seconds of each frame", "s"),
        "reference_history": D("I", "reference fit: loss per iteration"),
        "theta": D("T B 3", "template rigs: the pose as joint axis-angles", "rad", required=False),
        "rotation": D("T 3", "template rigs: global rotation", "rad", required=False),
        "translation": D("T 3", "template rigs: global translation", "world", required=False),
        "qpos": D("T Q", "MJCF rigs: MuJoCo's qpos per frame (untracked joints at qpos0, couplings applied)",
                  required=False),
        "bone_names": D("B", "the rig's bones"),
        "splats/means": D("G 3", "reference splats: centres", "world"),
        "splats/quats": D("G 4", "reference splats: orientation quaternions wxyz"),
        "splats/scales": D("G 2", "reference splats: scales along their two tangents", "world"),
        "splats/opacities": D("G", "reference splats: opacities"),
        "splats/colors": D("G 3", "reference splats: RGB in 0..1"),
        "splats/bones": D("G J", "the bones each splat follows"),
        "splats/weights": D("G J", "their blend weights (rows sum to 1)"),
        "splats/parts": D("G", "each splat's part (the model's, refined by --parts masks; MJCF: body index + 1)",
                          required=False),
    },
))

FIT_RESUME = register(Schema(
    "animrecon.fit_resume", (1, 0),
    "`animrecon fit`'s progress, kept beside the output while it runs (`.fit.h5.resume.h5`) so that a killed "
    "run continues from the first unfinished frame (attribute `resume_key`: the stage key it belongs to; "
    "`stage1_switch`). Plain arrays only: nothing in it can run code.",
    {
        "beta": D("B 3", "Stage I: per-bone scales"),
        "scale": D("3", "Stage I: global scale"),
        "colors": D("N 3", "Stage I: per-vertex RGB in 0..1"),
        "init/theta": D("T B 3", "the initial pose of every frame: joint axis-angles", "rad"),
        "init/rotation": D("T 3", "initial global rotation", "rad"),
        "init/translation": D("T 3", "initial global translation", "world"),
        "stage1_history": D("I", "Stage I total loss per iteration"),
        "done/theta": D("F B 3", "finished frames 0..F-1: joint axis-angles", "rad"),
        "done/rotation": D("F 3", "finished frames: global rotation", "rad"),
        "done/translation": D("F 3", "finished frames: global translation", "world"),
        "done/terms": D("F E", "finished frames: each energy term (NaN: not computed)"),
        "done/loss": D("F", "finished frames: weighted total energy"),
        "done/history": D("F J", "finished frames: loss per iteration, NaN-padded"),
        "done/history_length": D("F", "finished frames: iterations in done/history"),
        "done/switch": D("F", "finished frames: iterations before rendering began"),
        "done/seconds": D("F", "finished frames: wall-clock seconds", "s"),
    },
))


def markdown() -> str:
    """docs/artifacts.md, generated from the schemas above."""
    out = [
        "# Artifacts",
        "",
        "<!-- generated by `python -m animrecon.io.schemas > docs/artifacts.md`; do not edit -->",
        "",
        "Every HDF5 artifact carries these file attributes: `schema` (name), `schema_version`",
        "(`major.minor`), `animrecon_version`, `created` (ISO 8601, UTC), `config` (the resolved",
        "stage configuration, YAML), `inputs` (JSON: role -> path and SHA-256 of each input file),",
        "`stage_key` (hash of stage, config and inputs) and `units` (the length unit of world",
        "coordinates). Every dataset carries `dims` (JSON list of axis names) and `unit`. Digits in",
        "dims are fixed sizes; a letter names an axis whose size agrees across the file. `world` as",
        "a unit means the file's `units`. Writes are atomic (temporary file, then rename), and a",
        "stage's outputs appear together: its key is recorded last, in `.NAME.stage.json` beside",
        "its first output with each output's SHA-256, and a stage whose record holds the current",
        "key and whose outputs are still those files is skipped unless `--force`",
        "(see [reliability.md](reliability.md)).",
        "",
        "A reader accepts any minor version of the major it knows and refuses a newer major.",
        "",
        "A *part* (`fit`, `triangulate-bpst` or `track-gs` run with `--frame-range START:STOP`) is the",
        "stage's artifact over those frame numbers only, with the attributes `frame_range` (JSON",
        "[START, STOP]) and `stage`; `animrecon merge` puts parts together and records them in the",
        "attribute `parts` (JSON: each part's path, frame range, the frames it gave, stage key and",
        "creation time) (see [batch.md](batch.md)).",
        "",
    ]
    for s in SCHEMAS.values():
        out += [f"## `{s.name}` (version {s.version_str})", "", s.doc, "",
                "| dataset | dims | unit | required | meaning |", "|---|---|---|---|---|"]
        for name, d in s.datasets.items():
            out.append(f"| `{name}` | {' '.join(d.dims)} | {d.unit or '-'} | "
                       f"{'yes' if d.required else 'no'} | {d.doc} |")
        out.append("")
    return "\n".join(out)


if __name__ == "__main__":
    print(markdown(), end="")
