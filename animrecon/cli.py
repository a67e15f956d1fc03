"""The ``animrecon`` command line: parse options, call one stage, print a summary.

Each command imports its stage inside the function, so ``--help`` is instant and a broken
optional dependency breaks only the command that needs it.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import typer

from animrecon import __version__

app = typer.Typer(
    name="animrecon",
    help="Calibrated cameras, 3D keypoints, articulated meshes, joint angles and body "
         "measurements from recordings of animals. Each command reads artifacts from the "
         "project folder and writes new ones there.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode="rich",
)


@dataclass
class Globals:
    project: Path = Path(".")
    config: Optional[Path] = None
    device: Optional[str] = None
    force: bool = False
    debug: bool = False
    quiet: bool = False
    settings: Optional[dict] = None
    raw: tuple = ()  # the global options as given, for commands that start others (batch)

    def open(self):
        from animrecon.project import Project

        return Project(self.project, self.config, device=self.device, force=self.force, settings=self.settings)


G = Globals()


def _version(value: bool):
    if value:
        typer.echo(f"animrecon {__version__}")
        raise typer.Exit()


@app.callback()
def main_options(
    project: Path = typer.Option(Path("."), "--project", "-p", help="project folder: where a command's default files are read and written (paths you give are taken from the current directory)"),
    config: Optional[Path] = typer.Option(None, "--config", help="config file instead of PROJECT/animrecon.yaml"),
    device: Optional[str] = typer.Option(None, "--device", help="torch device: auto, cpu or cuda"),
    force: bool = typer.Option(False, "--force", help="redo stages whose outputs are up to date; overwrite"),
    debug: bool = typer.Option(False, "--debug", help="show tracebacks for errors"),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="print results and errors only"),
    settings: Optional[list[str]] = typer.Option(None, "--set", help="SECTION.KEY=VALUE over animrecon.yaml "
                                                 "for this command (repeatable), e.g. --set fit.stage1_iters=25"),
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True, help="print the version"),
):
    """Global options, given before the command: ``animrecon --project DIR fit ...``."""
    from animrecon.config import parse_settings
    from animrecon.console import set_quiet

    G.project, G.config, G.device, G.force, G.debug, G.quiet = project, config, device, force, debug, quiet
    G.settings = parse_settings(settings or [])
    G.raw = tuple(["--force"] * force + [a for s in settings or [] for a in ("--set", s)]
                  + (["--device", device] if device else []) + (["--config", str(config.resolve())] if config else []))
    if device is not None and device not in ("auto", "cpu", "cuda"):
        raise typer.BadParameter(f"expected auto, cpu or cuda, got {device!r}", param_hint="--device")
    set_quiet(quiet)


@app.command()
def init(folder: Path = typer.Argument(..., help="project folder to create")):
    """Create a project folder with a commented animrecon.yaml of every stage's defaults."""
    from animrecon.console import note
    from animrecon.project import init_project

    cfg = init_project(folder, force=G.force)
    note(f"[green]created[/] {cfg} (edit it, or override keys with command-line flags)")


@app.command()
def inspect(file: Path = typer.Argument(..., help="an artifact (.h5) or a mesh / point cloud (.ply)")):
    """Print an artifact's schema, attributes, datasets (shape, dims, units) and a summary."""
    from animrecon.stages.inspect import render

    render(file)


def _frame_range(value: Optional[str]):
    if value is None:
        return None
    from animrecon.core.sampling import parse_range
    from animrecon.errors import AnimreconError

    if not all(p.strip() for p in value.split(":")):
        raise AnimreconError(f"--frame-range {value!r}: give both START and STOP (frame numbers, STOP excluded), e.g. 0:500")
    try:
        return parse_range(value, 0, 0)
    except ValueError as exc:
        raise AnimreconError(f"--frame-range {exc}") from None


FRAME_RANGE = "fit the frame numbers START:STOP only (STOP excluded, as recorded): a part for `animrecon merge`"


def _size(value: Optional[str]):
    if value is None:
        return None
    try:
        w, h = (int(v) for v in value.lower().split("x"))
    except ValueError:
        raise typer.BadParameter(f"expected WIDTHxHEIGHT, e.g. 320x240, got {value!r}") from None
    return w, h


@app.command()
def synth(
    preset: Optional[str] = typer.Argument(None, help="preset: tiny, small, bee-dbs, human, pig (see --list)"),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="project folder to write (default: the preset's name)"),
    seed: int = typer.Option(0, "--seed", help="random seed; one seed gives byte-identical files"),
    frames: Optional[int] = typer.Option(None, "--frames", "-T", help="frames (overrides the preset)"),
    cameras: Optional[int] = typer.Option(None, "--cameras", "-C", help="cameras (overrides the preset)"),
    size: Optional[str] = typer.Option(None, "--size", help="image size WIDTHxHEIGHT (overrides the preset)"),
    model: Optional[Path] = typer.Option(None, "--model", help="PIG model folder, for the pig preset"),
    population: Optional[int] = typer.Option(None, "--population", help="pig: individuals (and poses) of the shape population"),
    fps: Optional[float] = typer.Option(None, "--fps", help="frame rate (overrides the preset): the same motion, sampled finer"),
    orbit: Optional[float] = typer.Option(None, "--orbit", help="fly-around presets: degrees a frame the rig flies round the animal "
                                          "(overrides the preset; a fast-moving camera)"),
    list_: bool = typer.Option(False, "--list", help="describe the presets and exit"),
):
    """Write a synthetic project folder: creature, motion, cameras, renders, keypoints, CT, ground truth."""
    if list_ or preset is None:
        from rich.table import Table

        from animrecon.console import out as stdout
        from animrecon.synth.presets import PRESETS

        table = Table(title="animrecon synth presets")
        for col in ("preset", "creature", "cameras", "frames", "size", "description"):
            table.add_column(col)
        for p in PRESETS.values():
            table.add_row(p.name, p.creature, str(p.cameras or "-"), str(p.frames), f"{p.size[0]}x{p.size[1]}", p.description)
        stdout.print(table)
        if preset is None and not list_:
            raise typer.Exit(2)
        return
    from animrecon.stages import synth as stage

    stage.run(out or Path(preset), preset, seed=seed, frames=frames, cameras=cameras, size=_size(size),
              force=G.force, config=G.config, settings=G.settings, model=model, population=population, fps=fps, orbit=orbit)


@app.command("import-keypoints")
def import_keypoints(
    sources: Optional[list[Path]] = typer.Argument(None, help="files or folders per camera (default: raw/dlc)"),
    out: Path = typer.Option(Path("keypoints2d.h5"), "--out", "-o", help="artifact to write"),
    format: Optional[str] = typer.Option(None, "--format", "-f", help="auto, dlc-h5, dlc-csv, sleap-h5, openpose-json, anipose-csv"),
    cam_regex: Optional[str] = typer.Option(None, "--cam-regex", help="regex whose group 'cam' (or first group) names the camera"),
    individual: Optional[str] = typer.Option(None, "--individual", help="animal of a multi-animal file"),
    skeleton: Optional[str] = typer.Option(None, "--skeleton", help="OpenPose JSON layout: body25, body25b, coco18, coco17, halpe26"),
):
    """Import 2D keypoints (DeepLabCut, SLEAP, OpenPose, anipose CSV) per camera into keypoints2d.h5."""
    from animrecon.stages import import_keypoints as stage

    stage.run(G.open(), sources, out, fmt=format, cam_regex=cam_regex, individual=individual, skeleton=skeleton)


@app.command()
def calibrate(
    keypoints: Path = typer.Option(Path("keypoints2d.h5"), "--keypoints", "-k", help="2D keypoints (imported from raw/dlc when missing)"),
    out: Path = typer.Option(Path("cameras.h5"), "--out", "-o", help="cameras to write (calibration.toml beside it)"),
    intrinsics: Optional[Path] = typer.Option(None, "--intrinsics", help="calibration.toml with each camera's intrinsics"),
    init: Optional[Path] = typer.Option(None, "--init", help="calibration.toml to refine from the keypoints"),
):
    """Calibrate camera extrinsics from the animal's keypoints: relative pose, RANSAC-PnP, bundle adjustment."""
    from animrecon.stages import calibrate as stage

    stage.run(G.open(), keypoints, out, init=init, intrinsics=intrinsics)


@app.command("import-tracks")
def import_tracks(
    source: Path = typer.Argument(..., help="a point tracker's output: CoTracker or TAPIR / BootsTAP tracks (.npz, .h5)"),
    out: Path = typer.Option(Path("tracks.h5"), "--out", "-o", help="artifact to write"),
    camera: Optional[str] = typer.Option(None, "--camera", help="camera the tracks were made in (default: the project's only one)"),
    layout: str = typer.Option("auto", "--layout", help="auto, NT (points first: tapnet) or TN (frames first: CoTracker)"),
    coords: str = typer.Option("px", "--coords", help="px, or normalized (0..1 of width and height)"),
    size: Optional[str] = typer.Option(None, "--size", help="WIDTHxHEIGHT of the frames the tracker ran on, when not the camera's"),
):
    """Import 2D point tracks (CoTracker, TAPIR / BootsTAP) of one camera into tracks.h5, in its pixels and frame numbers."""
    from animrecon.stages import import_tracks as stage

    stage.run(G.open(), source, out, camera=camera, layout=layout, coords=coords, size=_size(size))


@app.command("import-correspondences")
def import_correspondences(
    source: Path = typer.Argument(..., help="per-pixel template-vertex maps, or CSE pixel embeddings (.npz, .h5)"),
    out: Path = typer.Option(Path("correspondences.h5"), "--out", "-o", help="artifact to write"),
    camera: Optional[str] = typer.Option(None, "--camera", help="camera the maps were made in (default: the project's only one)"),
    vertex_embedding: Optional[Path] = typer.Option(None, "--vertex-embedding", help="the template's per-vertex embedding (V, D), if not in SOURCE"),
    max_points: int = typer.Option(2000, "--max-points", help="correspondences kept per frame (drawn uniformly on the mask)"),
    template: Path = typer.Option(Path("template.h5"), "--template", "-t", help="template whose vertices the maps index"),
):
    """Import dense pixel-to-vertex correspondences (vertex maps or CSE embeddings) of one camera into correspondences.h5."""
    from animrecon.stages import import_correspondences as stage

    stage.run(G.open(), source, out, camera=camera, vertex_embedding=vertex_embedding, max_points=max_points,
              template=template)


@app.command("import-calibration")
def import_calibration(
    source: Path = typer.Argument(..., help="anipose / Pose2Sim calibration.toml, OpenCV / ROS YAML/XML per camera, NPZ per moving camera, or a COLMAP model folder"),
    out: Path = typer.Option(Path("cameras.h5"), "--out", "-o", help="cameras to write (calibration.toml beside it)"),
    format: str = typer.Option("auto", "--format", "-f", help="auto, toml, opencv, npz, colmap (npz, colmap: moving cameras, a pose per frame)"),
    units: Optional[str] = typer.Option(None, "--units", help="the file's length unit (m, cm, mm) when it does not say"),
    keypoints: Path = typer.Option(Path("keypoints2d.h5"), "--keypoints", "-k", help="2D keypoints whose camera names to match"),
):
    """Import a known calibration as cameras.h5, in its own units; cameras matched to the keypoints' names."""
    from animrecon.stages import import_calibration as stage

    stage.run(G.open(), source, out, format, units, keypoints)


@app.command("triangulate-bpst")
def triangulate_bpst(
    keypoints: Path = typer.Option(Path("keypoints2d.h5"), "--keypoints", "-k", help="2D keypoints (imported from raw/dlc when missing)"),
    cameras: Path = typer.Option(Path("cameras.h5"), "--cameras", "-c", help="calibrated cameras: cameras.h5, or a calibration.toml / OpenCV YAML as it is"),
    out: Path = typer.Option(Path("points3d.h5"), "--out", "-o", help="3D keypoints to write (.trc beside it)"),
    template: Path = typer.Option(Path("template.h5"), "--template", "-t", help="template whose rigid keypoint pairs give the segments"),
    frame_range: Optional[str] = typer.Option(None, "--frame-range", help=FRAME_RANGE.replace("fit", "triangulate")),
):
    """Triangulate all frames jointly: RANSAC-DLT, then BPST (robust reprojection + temporal + segment terms)."""
    from animrecon.stages import triangulate as stage

    stage.run(G.open(), keypoints, cameras, out, template, frame_range=_frame_range(frame_range))


@app.command("segment-import")
def segment_import(
    masks: Optional[list[Path]] = typer.Argument(None, help="mask sources per camera (default: raw/masks)"),
    frames: Optional[list[Path]] = typer.Option(None, "--frames", help="RGB frame sources per camera (default: raw/frames when present)"),
    out: Path = typer.Option(Path("masks.h5"), "--out", "-o", help="masks artifact to write"),
    frames_out: Path = typer.Option(Path("frames.h5"), "--frames-out", help="frames artifact to write"),
    format: Optional[str] = typer.Option(None, "--format", "-f", help="auto, image-folder, coco-rle, numpy, hdf5, video"),
    pose: Optional[Path] = typer.Option(None, "--pose", help="pose artifact whose rendered silhouette to outline in the overlay PNG"),
    cameras: Path = typer.Option(Path("cameras.h5"), "--cameras", help="cameras for --pose"),
    sam: Optional[Path] = typer.Option(None, "--sam", help="make the masks with a local SAM / HQ-SAM checkpoint, "
                                       "prompted by the 2D keypoints (needs segment_anything[_hq] installed)"),
    keypoints: Path = typer.Option(Path("keypoints2d.h5"), "--keypoints", help="2D keypoints that prompt --sam"),
):
    """Import masks (PNG folders, COCO RLE, NumPy/HDF5 stacks, videos) and RGB frames per camera."""
    from animrecon.stages import segment_import as stage

    stage.run(G.open(), masks, frames, out, frames_out, fmt=format, pose=pose, cameras=cameras, sam=sam,
              keypoints=keypoints)


@app.command("import-template")
def import_template(
    source: Path = typer.Argument(..., help="the model: a folder or file in a known format"),
    out: Path = typer.Option(Path("template.h5"), "--out", "-o", help="template artifact to write (.h5; a .ply beside it)"),
    format: Optional[str] = typer.Option(None, "--format", "-f", help="input format: auto, pig-txt, gltf"),
):
    """Import a skinned model (e.g. the PIG model) as template.h5 + template.ply."""
    from animrecon.stages import import_template as stage

    stage.run(G.open(), source, out, fmt=format)


@app.command("clean-cloud")
def clean_cloud(
    depth: Optional[Path] = typer.Argument(None, help="folder of depth views (PLY/PCD/PNG) and camera_to_world.json (default raw/depth)"),
    out: Path = typer.Option(Path("cloud.ply"), "--out", "-o", help="clean point cloud to write"),
):
    """Depth views to one clean cloud of the animal: registration, floor, background, outliers."""
    from animrecon.stages import clean_cloud as stage

    stage.run(G.open(), depth, out)


@app.command("build-ssm")
def build_ssm(
    sources: list[Path] = typer.Argument(..., help="registered meshes in the standard pose (files or folders)"),
    template: Path = typer.Option(Path("template.h5"), "--template", help="the template they share the topology of"),
    poses: Optional[list[Path]] = typer.Option(None, "--poses", help="fitted poses (pose/fit/meshes artifact): pose prior; with meshes, SSDR weights"),
    out: Path = typer.Option(Path("ssm.h5"), "--out", "-o", help="shape model artifact to write"),
):
    """Statistical shape model: Procrustes + PCA, pose prior, SSDR weights, quality curves."""
    from animrecon.stages import build_ssm as stage

    stage.run(G.open(), sources, template, poses, out)


@app.command("adapt-template")
def adapt_template(
    fits: list[Path] = typer.Argument(..., help="fits of the template to scans of the new species (fit --points, per-bone scales)"),
    template: Path = typer.Option(Path("template.h5"), "--template", help="the template they were fitted with"),
    out: Path = typer.Option(Path("template_adapted.h5"), "--out", "-o", help="the re-proportioned template to write"),
):
    """A template re-proportioned to another species: the mean rest shape of fits to its scans."""
    from animrecon.stages import adapt_template as stage

    stage.run(G.open(), fits, template, out)


@app.command("scan-keypoints")
def scan_keypoints(
    sources: Optional[list[Path]] = typer.Argument(None, help="2D keypoint files (or folders), one per depth view (default raw/dlc_depth)"),
    depth: Optional[Path] = typer.Option(None, "--depth", help="folder of PNG depth views, their poses (camera_to_world.json or .toml, VIEW.txt, VIEW_to_OTHER.txt) and intrinsics.json (default raw/depth_png)"),
    out: Path = typer.Option(Path("scan_keypoints.h5"), "--out", "-o", help="3D keypoints artifact to write"),
    format: str = typer.Option("auto", "--format", "-f", help="2D keypoint format (see import-keypoints)"),
):
    """2D keypoints on depth views (DeepLabCut ...) lifted to 3D through depth and intrinsics."""
    from animrecon.stages import scan_keypoints as stage

    stage.run(G.open(), sources, depth, out, format)


@app.command()
def measure(
    source: Path = typer.Argument(Path("fit.h5"), help="a posed template: fit or pose artifact"),
    template: Path = typer.Option(Path("template.h5"), "--template", help="the template it poses"),
    out: Path = typer.Option(Path("measurements.h5"), "--out", "-o", help="measurements artifact (pose-normalised)"),
    subject: Optional[str] = typer.Option(None, "--subject", help="the animal's identifier (default: the project folder's name)"),
):
    """Body measurements off the pose-normalised mesh (theta = 0) and, for comparison, the raw pose."""
    from animrecon.stages import measure as stage

    stage.run(G.open(), source, template, out, subject)


@app.command("build-template")
def build_template(
    source: Path = typer.Argument(..., help="a CT volume (TIFF, DICOM folder, NRRD, NIfTI, .npy) or, with --from-mesh, a mesh"),
    skeleton: Path = typer.Option(..., "--skeleton", "-s", help="skeleton spec (YAML; see `animrecon export-skeleton`)"),
    out: Path = typer.Option(Path("template.h5"), "--out", "-o", help="template artifact to write (.h5; a .ply beside it)"),
    from_mesh: bool = typer.Option(False, "--from-mesh", help="SOURCE is a surface mesh (PLY/OBJ/STL), not a volume"),
    format: Optional[str] = typer.Option(None, "--format", "-f", help="volume format: auto, tiff, dicom, nrrd, nifti, npy"),
    fill_holes: Optional[bool] = typer.Option(None, "--fill-holes/--no-fill-holes",
                                              help="--from-mesh: close the mesh's small holes first"),
):
    """Build an articulated template from a CT scan or a mesh: surface, skinning weights, keypoints."""
    from animrecon.stages import build_template as stage

    stage.run(G.open(), source, skeleton, out, from_mesh=from_mesh, fmt=format, fill_holes=fill_holes)


@app.command("export-skeleton")
def export_skeleton(
    template: Path = typer.Argument(Path("template.h5"), help="template artifact"),
    out: Path = typer.Option(Path("skeleton.yaml"), "--out", "-o", help="skeleton spec to write"),
):
    """Write a template's skeleton as a build-template spec (bones, frames, limits, pairs, keypoints)."""
    from animrecon.stages import build_template as stage

    stage.export_skeleton(G.open(), template, out)


@app.command()
def fit(
    template: Path = typer.Argument(Path("template.h5"), help="template artifact"),
    keypoints: Optional[Path] = typer.Option(None, "--keypoints", "-k", help="3D keypoints (default points3d.h5 from triangulate-bpst; with --points scan_keypoints.h5 or a CSV name,x,y,z)"),
    points: Optional[Path] = typer.Option(None, "--points", help="fit to this point cloud instead (cloud.ply from clean-cloud)"),
    ssm: Optional[Path] = typer.Option(None, "--ssm", help="with --points: a shape model (build-ssm) for shape, pose prior and weights"),
    cameras: Path = typer.Option(Path("cameras.h5"), "--cameras", help="calibrated cameras: cameras.h5, or a calibration.toml / OpenCV YAML as it is"),
    masks: Path = typer.Option(Path("masks.h5"), "--masks", help="silhouettes (segment-import)"),
    frames: Path = typer.Option(Path("frames.h5"), "--frames", help="RGB frames (segment-import)"),
    out: Path = typer.Option(Path("fit.h5"), "--out", "-o", help="fit artifact to write"),
    max_frames: Optional[int] = typer.Option(None, "--max-frames", help="fit only the first N frames"),
    frame_range: Optional[str] = typer.Option(None, "--frame-range", help=FRAME_RANGE + " (multi-view fit)"),
    no_sym: bool = typer.Option(False, "--no-sym", help="ablation: no bilateral symmetry term"),
    no_kine: bool = typer.Option(False, "--no-kine", help="ablation: no joint-limit term"),
    no_mask: bool = typer.Option(False, "--no-mask", help="ablation: no silhouette term"),
    no_rgb: bool = typer.Option(False, "--no-rgb", help="ablation: no colour term"),
    no_temp: bool = typer.Option(False, "--no-temp", help="ablation: no temporal term"),
    no_rest: bool = typer.Option(False, "--no-rest", help="ablation: no pull to the rest pose (fit.w_rest)"),
    monocular: bool = typer.Option(False, "--monocular", help="fit one camera's masks, correspondences and point tracks, no keypoints (4D-Animal)"),
    camera: Optional[str] = typer.Option(None, "--camera", help="with --monocular: the camera to fit (default: the only one)"),
    correspondences: Optional[Path] = typer.Option(None, "--correspondences", help="with --monocular: import-correspondences' artifact (default correspondences.h5 when present)"),
    tracks: Optional[Path] = typer.Option(None, "--tracks", help="with --monocular: import-tracks' artifact (default tracks.h5 when present)"),
    parts: Optional[Path] = typer.Option(None, "--parts", help="with --monocular: part masks (segment-import with part_map; default parts.h5 when present)"),
    features: Optional[Path] = typer.Option(None, "--features", help="with --monocular: per-frame image features (T, D) (NPZ/HDF5, any backbone) for the feature network (fit_monocular.per_frame: network)"),
    no_part: bool = typer.Option(False, "--no-part", help="ablation (--monocular): no part-mask term"),
    no_obj: bool = typer.Option(False, "--no-obj", help="ablation (--monocular): no mask Chamfer term"),
    no_pix: bool = typer.Option(False, "--no-pix", help="ablation (--monocular): no correspondence term"),
    no_time: bool = typer.Option(False, "--no-time", help="ablation (--monocular): no point-track term"),
):
    """Fit the template to 3D keypoints, silhouettes and colours (BioMTBee, two stages), with
    --points to a point cloud and scan keypoints (cattle SSM pipeline), or with --monocular to
    one camera's dense cues (4D-Animal)."""
    off = tuple(k for k, v in (("sym", no_sym), ("kine", no_kine), ("mask", no_mask), ("rgb", no_rgb),
                               ("temp", no_temp), ("rest", no_rest), ("obj", no_obj), ("pix", no_pix), ("time", no_time), ("part", no_part)) if v)
    if frame_range is not None and (monocular or points is not None):
        from animrecon.errors import AnimreconError

        raise AnimreconError("--frame-range goes with the multi-view fit (fit --monocular and --points fit all frames at once)")
    if monocular:
        from animrecon.errors import AnimreconError
        from animrecon.stages import fit_monocular

        if points is not None or keypoints is not None or ssm is not None:
            raise AnimreconError("--monocular fits dense 2D cues: it takes no --points, --keypoints or --ssm")
        fit_monocular.run(G.open(), template, cameras, masks, frames, correspondences, tracks, out, camera=camera,
                          off=off, frame_limit=max_frames, parts=parts, features=features)
        return
    if camera is not None or correspondences is not None or tracks is not None or parts is not None or features is not None \
            or {"obj", "pix", "time", "part"} & set(off):
        from animrecon.errors import AnimreconError

        raise AnimreconError("--camera, --correspondences, --tracks, --parts, --features and --no-obj/pix/time/part go "
                             "with --monocular")
    if points is not None:
        from animrecon.stages import fit_points

        fit_points.run(G.open(), points, template, keypoints, ssm, out)
        return
    if ssm is not None:
        from animrecon.errors import AnimreconError

        raise AnimreconError("--ssm goes with --points (the multi-view fit fits per-bone scales)")
    from animrecon.stages import fit as stage

    keypoints = keypoints or Path("points3d.h5")
    stage.run(G.open(), template, keypoints, cameras, masks, frames, out, off=off, frame_limit=max_frames,
              frame_range=_frame_range(frame_range))


@app.command("track-gs")
def track_gs(
    template: Path = typer.Argument(Path("template.h5"), help="template artifact"),
    init: Path = typer.Option(Path("fit.h5"), "--init", help="a pose per frame (fit or pose artifact): the reference pose and the untracked coordinates"),
    cameras: Path = typer.Option(Path("cameras.h5"), "--cameras", help="calibrated cameras: cameras.h5, or a calibration.toml / OpenCV YAML as it is"),
    masks: Path = typer.Option(Path("masks.h5"), "--masks", help="silhouettes (segment-import)"),
    frames: Path = typer.Option(Path("frames.h5"), "--frames", help="RGB frames (segment-import)"),
    out: Path = typer.Option(Path("track.h5"), "--out", "-o", help="track artifact to write (.mot beside it)"),
    max_frames: Optional[int] = typer.Option(None, "--max-frames", help="track only the first N frames"),
    parts: Optional[Path] = typer.Option(None, "--parts", help="part-label masks (segment-import with part_map): "
                                         "each splat learns its part; background ones are dropped"),
    model: Optional[str] = typer.Option(None, "--model", help="track an MJCF model (a .xml file, or a myo-sim name "
                                        "such as myoarm) instead of TEMPLATE; --init is then an OpenSim .mot"),
    frame_range: Optional[str] = typer.Option(None, "--frame-range", help=FRAME_RANGE.replace("fit", "track")),
):
    """Joint angles from pixels: Gaussian splats fitted at a reference frame, rigged to the model, tracked (GHOST)."""
    from animrecon.stages import track_gs as stage

    stage.run(G.open(), template, init, cameras, masks, frames, out, max_frames, parts, model,
              frame_range=_frame_range(frame_range))


@app.command()
def pose(
    template: Path = typer.Argument(Path("template.h5"), help="template artifact"),
    angles: Optional[Path] = typer.Option(None, "--angles", "-a", help="YAML keyframes of joint angles (degrees)"),
    out: Path = typer.Option(Path("pose.h5"), "--out", "-o", help="pose artifact to write"),
    frames: Optional[int] = typer.Option(None, "--frames", "-T", help="frames to write (keyframes interpolated)"),
    random_deg: Optional[float] = typer.Option(None, "--random-deg", help="add Gaussian joint-angle noise (degrees)"),
    seed: Optional[int] = typer.Option(None, "--seed", help="random seed"),
):
    """Pose a template with keyframed (and optionally random) joint angles; write pose.h5 and meshes."""
    from animrecon.stages import pose as stage

    stage.run(G.open(), template, angles, out, frames=frames, random_deg=random_deg, seed=seed)


@app.command()
def export(
    result: Path = typer.Argument(..., help="a template, pose, fit, track or points3d / keypoints3d artifact"),
    to: Path = typer.Option(..., "--to", "-o", help="file to write: .glb / .gltf (skinned, animated mesh), .c3d, "
                            ".csv (anipose pose-3d), .mp4 (overlay video)"),
    format: Optional[str] = typer.Option(None, "--format", "-f", help="glb, gltf, c3d, anipose-csv or mp4, when not the extension's"),
    template: Optional[Path] = typer.Option(None, "--template", "-t", help="the template a pose, fit or track poses (default: the one it was made from)"),
    frames: Optional[str] = typer.Option(None, "--frames", help="frame numbers START:STOP (STOP excluded) to export, as recorded"),
    fps: Optional[float] = typer.Option(None, "--fps", help="frame rate, when the result and its inputs record none"),
    camera: Optional[str] = typer.Option(None, "--camera", help="mp4: one camera (default: a grid of all)"),
    cameras: Path = typer.Option(Path("cameras.h5"), "--cameras", help="mp4: the cameras to draw in"),
    footage: Path = typer.Option(Path("frames.h5"), "--footage", help="mp4: the RGB frames (segment-import); grey without"),
    max_influences: Optional[int] = typer.Option(None, "--max-influences", help="glTF: keep the strongest N bone weights per vertex, renormalised"),
):
    """Write a result for other tools: glTF for Blender and three.js, C3D, anipose CSV, an MP4 of the fit over the footage."""
    from animrecon.stages import export as stage

    stage.run(G.open(), result, to, fmt=format, template=template, frames=frames, fps=fps, camera=camera,
              cameras=cameras, footage=footage, max_influences=max_influences)


@app.command()
def merge(
    parts: list[Path] = typer.Argument(..., help="a stage's parts over frame ranges (written with --frame-range)"),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="the artifact to write (default: the stage's own, e.g. fit.h5)"),
):
    """Merge a stage's parts over overlapping frame ranges into the one artifact the stage writes."""
    from animrecon.stages import merge as stage

    stage.run(G.open(), parts, out)


@app.command()
def batch(
    patterns: list[str] = typer.Argument(..., help="project folders, or glob patterns of them (quoted: 'sessions/*/bee*')"),
    stages: Optional[str] = typer.Option(None, "--stages", "-s", help="the chain to run in each folder, e.g. calibrate,triangulate-bpst,fit"),
    make: Optional[str] = typer.Option(None, "--make", help="instead: run this target of each folder's Makefile"),
    workers: int = typer.Option(0, "--workers", help="local workers (0: cores / threads)"),
    threads: int = typer.Option(1, "--threads", help="threads per task (OMP_NUM_THREADS of each stage)"),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", help="join a running Dask scheduler, tcp://HOST:PORT"),
    cluster: Optional[str] = typer.Option(None, "--cluster", help="start workers as jobs through dask-jobqueue: slurm, pbs or sge"),
    cores: int = typer.Option(1, "--cores", help="--cluster: cores per job"),
    memory: str = typer.Option("4GB", "--memory", help="--cluster: memory per job"),
    walltime: str = typer.Option("01:00:00", "--walltime", help="--cluster: wall time per job"),
    queue: Optional[str] = typer.Option(None, "--queue", help="--cluster: queue (SLURM partition)"),
    dry_run: bool = typer.Option(False, "--dry-run", help="--cluster: print the job script and stop"),
    retries: int = typer.Option(0, "--retries", help="run a task again this many times when it is killed (out of memory, a lost worker)"),
    chunk_frames: int = typer.Option(0, "--chunk-frames", help="split each folder's fit and triangulate-bpst into parts of N frames run side by side, then merge them (0: no)"),
    chunk_overlap: int = typer.Option(10, "--chunk-overlap", help="frames each part reaches into its neighbours (its warm-up)"),
    out: Path = typer.Option(Path("batch.json"), "--out", "-o", help="the outcome of every folder and stage (JSON)"),
    report: Optional[Path] = typer.Option(Path("report.html"), "--report", help="the HTML report written at the end"),
):
    """Run a chain of stages over many project folders on Dask: a local cluster, a running scheduler, or SLURM / PBS / SGE."""
    from animrecon.stages import batch as stage

    s = stage.Settings(workers=workers, threads=threads, scheduler=scheduler or "", cluster=cluster or "", cores=cores,
                       memory=memory, walltime=walltime, queue=queue or "", retries=retries, dry_run=dry_run,
                       chunk_frames=chunk_frames, chunk_overlap=chunk_overlap, options=list(G.raw))
    known = [c.name or c.callback.__name__.replace("_", "-") for c in app.registered_commands]
    failed = stage.run(patterns, stages, make, s, known, out=out, report=report)
    if failed:
        raise typer.Exit(1)


@app.command()
def report(
    folders: list[Path] = typer.Argument(..., help="project folders"),
    out: Path = typer.Option(Path("report.html"), "--out", "-o", help="the HTML page to write"),
    embed: bool = typer.Option(False, "--embed", help="embed the stage pictures (one file to send; larger)"),
):
    """One HTML page over many projects: their key figures side by side (sortable), plots across them, their pictures."""
    from animrecon.console import note
    from animrecon.errors import AnimreconError
    from animrecon.reports.html import write_report

    missing = [str(f) for f in folders if not f.is_dir()]
    if missing:
        raise AnimreconError(f"{missing[0]}: not a project folder")
    write_report(folders, out, embed=embed)
    note(f"[green]wrote[/] {out}: {len(folders)} projects")


@app.command()
def evaluate(
    pred: Optional[Path] = typer.Argument(None, help="predicted artifact (pose, points3d, keypoints3d, cameras, masks, measurements); default: the project's cameras.h5 and points3d.h5"),
    gt: Optional[Path] = typer.Argument(None, help="ground-truth artifact of a comparable schema; default: truth/"),
    template: Optional[Path] = typer.Option(None, "--template", "-t", help="template for joint limits and pairs (default: the one pred was made from)"),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="metrics file (default reports/metrics.json)"),
    pck_threshold: Optional[float] = typer.Option(None, "--pck", help="3D-PCK threshold in the data's units"),
):
    """Score a result against ground truth: MPJPE, PA-MPJPE, PCK, IoU, joint limits, cameras, ..."""
    from animrecon.stages import evaluate as stage

    stage.run(G.open(), pred, gt, out=out, template=template, pck_threshold=pck_threshold)


def _user_path(value: Path) -> Path:
    """A path typed on the command line: taken from the current directory, as every other
    tool takes it; one that is not there but is in the project folder (``-p DIR``) is read
    from there; one in both places is the current directory's, with a warning. An output path
    is the current directory's."""
    if value.is_absolute() or G.project.resolve() == Path.cwd().resolve():
        return value  # the same place either way
    here, there = Path.cwd() / value, G.project / value
    if here.exists() and there.exists() and not here.samefile(there):
        from animrecon.console import warn

        warn(f"{value} is both here and in the project folder {G.project}; reading the one here (give "
             f"{there} to read the project's)")
    return (there if not here.exists() and there.exists() else here).resolve()


def _is_named_model(value: Path) -> bool:
    """A shipped model's name (``pig``: see :mod:`animrecon.io.bundled`) where no file of that
    name is here or in the project: as a template, its template artifact; as a model to
    import, its folder."""
    from animrecon.io.bundled import is_model_name

    return is_model_name(value) and not (Path.cwd() / value).exists() and not (G.project / value).exists()


def _paths_from_cwd(func):
    """Wrap a command so that the paths given on its command line (not its defaults, which
    name files in the project) are resolved by :func:`_user_path`."""
    import functools
    import inspect

    sig = inspect.signature(func)
    defaults = {n: getattr(p.default, "default", p.default) for n, p in sig.parameters.items()}

    @functools.wraps(func)
    def wrapper(**kwargs):
        for name, value in kwargs.items():
            if value is None or value == defaults.get(name):
                continue
            if isinstance(value, Path) and _is_named_model(value):
                from animrecon.io import bundled

                kwargs[name] = bundled.template_path(str(value)) if name == "template" else bundled.model_dir(value)
            elif isinstance(value, Path):
                kwargs[name] = _user_path(value)
            elif isinstance(value, list) and value and all(isinstance(v, Path) for v in value):
                kwargs[name] = [_user_path(v) for v in value]
        return func(**kwargs)

    return wrapper


for _command in app.registered_commands:
    _command.callback = _paths_from_cwd(_command.callback)


def main(argv: list[str] | None = None) -> int:
    """Entry point: user errors print one line and exit 2; --debug shows the traceback."""
    from animrecon.errors import AnimreconError

    try:
        app(args=argv, prog_name="animrecon")
    except SystemExit as exc:  # typer's normal exit, usage errors included
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except (AnimreconError, OSError) as exc:
        if G.debug:
            raise
        from rich.console import Console
        from rich.markup import escape

        if isinstance(exc, OSError):  # what the system refused: a full disk, permissions, a read-only folder
            exc = f"{exc.filename or 'a file'}: {exc.strerror or exc}; the files already there are unchanged"
        message = " ".join(str(exc).split())  # one line, whatever the message held
        # a console of its own: --quiet silences notes, never errors
        Console(stderr=True, soft_wrap=True, width=100_000).print(f"[bold red]error:[/] {escape(message)}",
                                                                 highlight=False)
        return 2
    return 0


def chain(folder: str, options: list[str], commands: list[list[str]]) -> int:
    """Run animrecon ``commands`` in ``folder`` one after the other in this process (one start,
    one import of torch for the whole chain), each followed by batch's MARK line; stop at the
    first that fails. What ``python -m animrecon --batch-chain JSON`` runs for
    :func:`animrecon.stages.batch.run_folder`."""
    import json
    import time
    import traceback

    from animrecon.stages.batch import MARK

    for cmd in commands:
        start = time.time()
        try:
            code = main(["-p", folder, *options, *cmd])
        except Exception:  # a bug, not bad input: its traceback in the log, the chain stopped
            traceback.print_exc()
            code = 1
        sys.stdout.flush()
        sys.stderr.flush()
        print(MARK + json.dumps({"exit": code, "seconds": round(time.time() - start, 3)}), flush=True)
        if code:
            return code
    return 0


if __name__ == "__main__":
    sys.exit(main())
