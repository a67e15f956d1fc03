"""2D keypoint files from detectors, in their native layouts, through one registry.

Every loader returns a :class:`Track2D`: keypoint names, ``xy`` (T, K, 2) pixels with NaN
where missing, ``confidence`` (T, K). Formats:

- ``dlc-h5``: DeepLabCut ``.h5`` (pandas, key ``df_with_missing``), single-animal columns
  ``scorer / bodyparts / coords`` or multi-animal ``scorer / individuals / bodyparts / coords``;
- ``dlc-csv``: DeepLabCut ``.csv`` with the same header rows;
- ``sleap-h5``: SLEAP analysis ``.h5`` (``tracks`` (tracks, 2, nodes, frames), ``node_names``,
  ``point_scores``);
- ``openpose-json``: a folder of OpenPose ``*_keypoints.json`` files, one per frame
  (``people[i].pose_keypoints_2d`` = x, y, c, ...); the layout (BODY_25, BODY_25B, COCO-18,
  COCO-17, HALPE-26) by ``skeleton``, or by the keypoint count where only one layout has it;
- ``anipose-csv``: a CSV with columns ``<part>_x, <part>_y, <part>_score`` (or ``_likelihood``).
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from animrecon.errors import AnimreconError
from animrecon.io.registry import FormatRegistry

KEYPOINT_FORMATS = FormatRegistry("2D keypoint")

OPENPOSE_BODY25 = ["Nose", "Neck", "RShoulder", "RElbow", "RWrist", "LShoulder", "LElbow", "LWrist", "MidHip",
                   "RHip", "RKnee", "RAnkle", "LHip", "LKnee", "LAnkle", "REye", "LEye", "REar", "LEar",
                   "LBigToe", "LSmallToe", "LHeel", "RBigToe", "RSmallToe", "RHeel"]
OPENPOSE_COCO18 = ["Nose", "Neck", "RShoulder", "RElbow", "RWrist", "LShoulder", "LElbow", "LWrist", "RHip",
                   "RKnee", "RAnkle", "LHip", "LKnee", "LAnkle", "REye", "LEye", "REar", "LEar"]
COCO17 = ["nose", "left_eye", "right_eye", "left_ear", "right_ear", "left_shoulder", "right_shoulder",
          "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hip", "right_hip", "left_knee",
          "right_knee", "left_ankle", "right_ankle"]
# OpenPose's experimental BODY_25B (the model Pose2Sim recommends): COCO's order, then the head and feet
OPENPOSE_BODY25B = ["Nose", "LEye", "REye", "LEar", "REar", "LShoulder", "RShoulder", "LElbow", "RElbow", "LWrist",
                    "RWrist", "LHip", "RHip", "LKnee", "RKnee", "LAnkle", "RAnkle", "UpperNeck", "HeadTop", "LBigToe",
                    "LSmallToe", "LHeel", "RBigToe", "RSmallToe", "RHeel"]
# AlphaPose's HALPE_26 (Halpe-FullBody's body and feet)
HALPE26 = ["Nose", "LEye", "REye", "LEar", "REar", "LShoulder", "RShoulder", "LElbow", "RElbow", "LWrist", "RWrist",
           "LHip", "RHip", "LKnee", "RKnee", "LAnkle", "RAnkle", "Head", "Neck", "Hip", "LBigToe", "RBigToe",
           "LSmallToe", "RSmallToe", "LHeel", "RHeel"]
# the layouts a JSON of bare keypoint lists can be in, by name; a count shared by two needs --skeleton
LAYOUTS = {"body25": OPENPOSE_BODY25, "body25b": OPENPOSE_BODY25B, "coco18": OPENPOSE_COCO18, "coco17": COCO17,
           "halpe26": HALPE26}

DEFAULT_CAM_REGEX = r"(?i)(cam(?:era)?[-_ ]?[a-z]?\d+)"  # a file name's camera: cam1, Cam_02, camera-3, camA1


def layout_segments(skeleton: str) -> list[list[str]]:
    """Keypoint pairs of a built-in layout whose distance a body keeps (BPST's segment term):
    upper arms, forearms, thighs, shanks, feet (heel to big toe) on both sides, and across the
    head (eye to eye, ear to ear)."""
    if skeleton not in LAYOUTS:
        raise AnimreconError(f"triangulate.skeleton {skeleton!r}: expected one of {', '.join(LAYOUTS)}")
    names = set(LAYOUTS[skeleton])
    coco = skeleton == "coco17"
    side = {"R": "right_", "L": "left_"} if coco else {"R": "R", "L": "L"}
    part = (lambda s: s.lower()) if coco else (lambda s: s)
    limbs = [("Shoulder", "Elbow"), ("Elbow", "Wrist"), ("Hip", "Knee"), ("Knee", "Ankle"), ("Heel", "BigToe")]
    pairs = [[side[x] + part(a), side[x] + part(b)] for x in "RL" for a, b in limbs]
    pairs += [[side["L"] + part(p), side["R"] + part(p)] for p in ("Eye", "Ear")]
    return [p for p in pairs if set(p) <= names]


def skeleton_edges(path: Path) -> list[tuple[str, str]]:
    """The edges (pairs of keypoint names) of a detector project's skeleton: a DeepLabCut
    ``config.yaml`` (``skeleton: [[a, b], ...]``) or a SLEAP analysis ``.h5`` (``edge_names``)."""
    path = Path(path)
    if not path.is_file():
        raise AnimreconError(f"{path}: not found (a skeleton is a built-in layout, {', '.join(LAYOUTS)}, or a "
                             "DeepLabCut config.yaml or SLEAP analysis .h5)")
    if path.suffix.lower() in (".yaml", ".yml"):
        from animrecon.io.yamlfile import read_yaml

        data = read_yaml(path, "DeepLabCut config")
        edges = data.get("skeleton") if isinstance(data, dict) else None
        if not isinstance(edges, list) or not all(isinstance(e, list) and len(e) == 2 for e in edges):
            raise AnimreconError(f"{path}: field 'skeleton': expected DeepLabCut's list of [bodypart, bodypart] "
                                 f"pairs, got {str(edges)[:60]}")
        return [(str(a), str(b)) for a, b in edges]
    import h5py

    try:
        with h5py.File(path, "r") as f:
            if "edge_names" not in f:
                raise AnimreconError(f"{path}: no dataset 'edge_names' (a SLEAP analysis .h5 holds its skeleton's "
                                     "edges there)")
            raw = f["edge_names"][()]
    except OSError as exc:
        raise AnimreconError(f"{path}: not a YAML or HDF5 file ({exc})") from None
    dec = lambda v: v.decode() if isinstance(v, bytes) else str(v)  # noqa: E731
    return [(dec(a), dec(b)) for a, b in np.asarray(raw).reshape(-1, 2)]


def layout_names(K: int, skeleton: str, source: Path) -> list[str]:
    """The keypoint names of a file holding K bare keypoints per person: the layout
    ``skeleton`` names (its length checked), or the only layout of that length; never a guess
    between two layouts of one length (BODY_25 and BODY_25B)."""
    if skeleton:
        if skeleton not in LAYOUTS:
            raise AnimreconError(f"--skeleton {skeleton!r}: expected one of {', '.join(LAYOUTS)}")
        if len(LAYOUTS[skeleton]) != K:
            raise AnimreconError(f"{source}: {K} keypoints per person, but layout {skeleton} has "
                                 f"{len(LAYOUTS[skeleton])}")
        return list(LAYOUTS[skeleton])
    fits = [n for n, names in LAYOUTS.items() if len(names) == K]
    if len(fits) > 1:
        raise AnimreconError(f"{source}: {K} keypoints per person fit the layouts {' and '.join(fits)}, whose names "
                             f"differ; say which with --skeleton ({' or '.join(fits)})")
    return list(LAYOUTS[fits[0]]) if fits else [f"kp{k}" for k in range(K)]


@dataclass
class Track2D:
    names: list[str]
    xy: np.ndarray          # (T, K, 2)
    confidence: np.ndarray  # (T, K)
    nonfinite: int = 0      # detections whose coordinates or confidence were inf or NaN (now missing)
    frames: np.ndarray | None = None  # (T,) frame numbers as recorded, increasing; None: 0 .. T-1
    notes: tuple[str, ...] = ()       # what the reader decided that a user should know
    others: tuple["Track2D", ...] = ()  # other people the file holds (see associate_people)
    labels: tuple[str, ...] = ()      # the rows' labels as recorded (image paths of labelled or single images)


def frame_numbers(labels, source: Path) -> np.ndarray | None:
    """Frame numbers from a file's row labels: integers as they are; text (DeepLabCut's
    labelled images, ``labeled-data/video/img027.png``) by the last number in its last part.
    None when the labels are just 0 .. T-1 or carry no number; an error when two rows share one."""
    labels = list(labels)
    if not labels:
        return None
    if all(isinstance(v, (int, np.integer)) for v in labels):
        numbers = np.asarray(labels, dtype=np.int64)
    else:
        found = [re.findall(r"\d+", str(v).replace("\\", "/").rsplit("/", 1)[-1]) for v in labels]
        if not all(found):
            return None
        numbers = np.asarray([int(f[-1]) for f in found], dtype=np.int64)
    if len(set(numbers.tolist())) != len(numbers):
        raise AnimreconError(f"{source}: two rows have one frame number ({', '.join(map(str, labels[:3]))} ...)")
    if (numbers == np.arange(len(numbers))).all():
        return None
    return numbers


def _by_frame(track: Track2D) -> Track2D:
    """Rows sorted by frame number."""
    if track.frames is None or (np.diff(track.frames) > 0).all():
        return track
    order = np.argsort(track.frames, kind="stable")
    return Track2D(track.names, track.xy[order], track.confidence[order], track.nonfinite, track.frames[order],
                   track.notes, labels=tuple(track.labels[i] for i in order) if track.labels else ())


def natural_key(text: str):
    """Sort key that orders ``cam2`` before ``cam10``."""
    return [int(part) if part.isdigit() else part.lower() for part in re.split(r"(\d+)", text)]


def _clean(xy: np.ndarray, conf: np.ndarray, source: Path) -> tuple[np.ndarray, np.ndarray, int]:
    """NaN for missing or non-finite points, with confidence 0 there; and the number of
    detections that were not finite though not marked missing (an infinite coordinate or
    confidence, a NaN coordinate beside a positive confidence, a NaN confidence beside
    coordinates)."""
    xy = np.asarray(xy, dtype=np.float64)
    conf = np.asarray(conf, dtype=np.float64)
    bad = ~np.isfinite(xy).all(-1) | ~np.isfinite(conf)
    claimed = (np.isinf(xy).any(-1) | np.isinf(conf) | (bad & (np.nan_to_num(conf, nan=0.0) > 0))
               | (np.isfinite(xy).all(-1) & ~np.isfinite(conf)))
    xy[bad] = np.nan
    conf = np.where(bad, 0.0, conf)
    return xy, conf, int(claimed.sum())


def _dlc_frame(df, source: Path, individual: str | None) -> Track2D:
    cols = df.columns
    levels = list(cols.names)
    if levels[-1] != "coords" and cols.nlevels not in (3, 4):
        raise AnimreconError(f"{source}: columns are not DeepLabCut's scorer/(individuals)/bodyparts/coords")
    if cols.nlevels == 4 or "individuals" in levels:
        at = levels.index("individuals") if "individuals" in levels else 1
        inds = list(dict.fromkeys(cols.get_level_values(at)))
        pick = individual or inds[0]
        if pick not in inds:
            raise AnimreconError(f"{source}: individual '{pick}' not found; the file has {', '.join(inds)}")
        df = df.xs(pick, level=at, axis=1)
    parts = list(dict.fromkeys(df.columns.get_level_values(-2)))
    coords = set(df.columns.get_level_values(-1))
    if not {"x", "y"} <= coords:
        raise AnimreconError(f"{source}: coords level has {sorted(coords)}, expected x, y and likelihood")
    T, K = len(df), len(parts)
    xy = np.full((T, K, 2), np.nan)
    conf = np.ones((T, K))
    for k, part in enumerate(parts):
        sub = df.xs(part, level=-2, axis=1)
        sub = sub.droplevel(0, axis=1) if sub.columns.nlevels > 1 else sub
        xy[:, k, 0] = sub["x"].to_numpy(dtype=float)
        xy[:, k, 1] = sub["y"].to_numpy(dtype=float)
        if "likelihood" in sub:
            conf[:, k] = sub["likelihood"].to_numpy(dtype=float)
    index = list(df.index.map(lambda v: "/".join(map(str, v)) if isinstance(v, tuple) else v))
    labels = tuple(map(str, index))
    try:
        frames, notes = frame_numbers(index, source), ()
    except AnimreconError:
        if len(set(labels)) < len(labels):
            raise
        # single images (one per view, e.g. left_0001.png, right_0001.png): not one video's frames
        frames, notes = None, (f"{source.name}: its rows are {len(labels)} images sharing frame numbers "
                               f"({', '.join(labels[:3])} ...): read in their order, not as one video's frames",)
    return _by_frame(Track2D(parts, *_clean(xy, conf, source), frames, notes, labels=labels))


def _is_dlc_h5(path: Path) -> bool:
    if path.suffix.lower() not in (".h5", ".hdf5") or not path.is_file():
        return False
    import h5py

    try:
        with h5py.File(path, "r") as f:
            return "tracks" not in f and "schema" not in f.attrs and any(
                isinstance(f[k], h5py.Group) and "pandas_type" in f[k].attrs for k in f)
    except OSError:
        return False


@KEYPOINT_FORMATS.register("dlc-h5", "DeepLabCut .h5 (pandas DataFrame)", _is_dlc_h5)
def load_dlc_h5(path: Path, individual: str | None = None, skeleton: str = "") -> Track2D:
    """Read with h5py alone (:mod:`animrecon.io.pandas_h5`): ``pandas.read_hdf`` would
    unpickle the file's attributes, and a crafted file would run code."""
    import pandas as pd

    from animrecon.io.pandas_h5 import read_frame

    frame = read_frame(path)
    depth = {len(c) for c in frame.columns}
    if len(depth) != 1 or depth.pop() not in (3, 4):
        raise AnimreconError(f"{path}: columns are not DeepLabCut's scorer/(individuals)/bodyparts/coords")
    n = len(frame.columns[0])
    names = frame.level_names if len(frame.level_names) == n else \
        ["scorer", "individuals", "bodyparts", "coords"][-n:]
    columns = pd.MultiIndex.from_tuples(frame.columns, names=names)
    return _dlc_frame(pd.DataFrame(frame.values, columns=columns, index=frame.index), path, individual)


def _first_cells(path: Path, n: int = 2) -> list[str]:
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            return [f.readline().split(",")[0].strip().lower() for _ in range(n)]
    except OSError:
        return []


DLC_LEVELS = ("scorer", "individuals", "bodyparts", "coords")


def _dlc_header(path: Path) -> list[str]:
    """The header rows of a DeepLabCut CSV by their first cells: scorer, (individuals),
    bodyparts, coords as DeepLabCut writes them, or without the scorer (and individuals) rows,
    as tables edited by hand often are; [] when it is not such a file."""
    cells = _first_cells(path, 4)
    rows = []
    for c in cells:
        if c not in DLC_LEVELS or (rows and DLC_LEVELS.index(c) <= DLC_LEVELS.index(rows[-1])):
            break
        rows.append(c)
    return rows if rows[-2:] == ["bodyparts", "coords"] else []


def _is_dlc_csv(path: Path) -> bool:
    return path.suffix.lower() == ".csv" and path.is_file() and bool(_dlc_header(path))


@KEYPOINT_FORMATS.register("dlc-csv", "DeepLabCut .csv (scorer/bodyparts/coords header rows, the scorer row optional)",
                           _is_dlc_csv)
def load_dlc_csv(path: Path, individual: str | None = None, skeleton: str = "") -> Track2D:
    import pandas as pd

    levels = _dlc_header(path)
    if not levels:
        raise AnimreconError(f"{path}: not a DeepLabCut .csv (its first cells should be scorer, bodyparts, coords)")
    header = list(range(len(levels)))
    with open(path, encoding="utf-8", errors="replace") as f:
        first = f.readline().rstrip("\r\n").split(",")
    # the row labels take one column, or three for labelled data (labeled-data, video, image)
    labels = 1 + next((i for i, c in enumerate(first[1:]) if c.strip()), 0)
    try:
        df = pd.read_csv(path, header=header, index_col=list(range(labels)))
    except (ValueError, pd.errors.ParserError) as exc:
        raise AnimreconError(f"{path}: cannot parse as a DeepLabCut .csv file: {exc}") from None
    df.columns = df.columns.set_names(levels)
    return _dlc_frame(df, path, individual)


def _is_sleap(path: Path) -> bool:
    if path.suffix.lower() not in (".h5", ".hdf5", ".slp") or not path.is_file():
        return False
    import h5py

    try:
        with h5py.File(path, "r") as f:
            return "tracks" in f and "node_names" in f
    except OSError:
        return False


@KEYPOINT_FORMATS.register("sleap-h5", "SLEAP analysis .h5 (tracks, node_names, point_scores)", _is_sleap)
def load_sleap(path: Path, individual: str | None = None, skeleton: str = "") -> Track2D:
    import h5py

    with h5py.File(path, "r") as f:
        tracks = f["tracks"][()]  # (tracks, 2, nodes, frames)
        names = [n.decode() if isinstance(n, bytes) else str(n) for n in f["node_names"][()]]
        track_names = [n.decode() if isinstance(n, bytes) else str(n) for n in f["track_names"][()]] \
            if "track_names" in f else []
        scores = f["point_scores"][()] if "point_scores" in f else None
    if tracks.ndim != 4 or tracks.shape[1] != 2 or tracks.shape[2] != len(names):
        raise AnimreconError(f"{path}: dataset 'tracks' has shape {tracks.shape}, expected (tracks, 2, "
                             f"{len(names)} nodes, frames)")
    i = 0
    if individual is not None:
        if individual not in track_names:
            raise AnimreconError(f"{path}: track '{individual}' not found; the file has {', '.join(track_names) or 'none'}")
        i = track_names.index(individual)
    xy = np.transpose(tracks[i], (2, 1, 0))  # (frames, nodes, 2)
    conf = np.transpose(scores[i], (1, 0)) if scores is not None else np.isfinite(xy).all(-1).astype(float)
    conf = np.where(np.isnan(xy).all(-1), 0.0, conf)  # SLEAP marks a missing node by NaN coordinates
    return Track2D(names, *_clean(xy, conf, path))


def _openpose_files(path: Path) -> list[Path]:
    if path.is_dir():
        return sorted(path.glob("*.json"), key=lambda p: natural_key(p.name))
    return [path] if path.suffix.lower() == ".json" else []


def _is_openpose(path: Path) -> bool:
    files = _openpose_files(path)
    if not files:
        return False
    try:
        return "people" in json.loads(files[0].read_text())
    except (OSError, ValueError):
        return False


@KEYPOINT_FORMATS.register("openpose-json", "OpenPose JSON, one *_keypoints.json per frame", _is_openpose)
def load_openpose(path: Path, individual: str | None = None, skeleton: str = "",
                  key: str = "pose_keypoints_2d") -> Track2D:
    files = _openpose_files(path)
    if not files:
        raise AnimreconError(f"{path}: no OpenPose .json files found")
    frames = []
    for f in files:
        try:
            people = json.loads(f.read_text()).get("people", [])
        except ValueError as exc:
            raise AnimreconError(f"{f}: not valid JSON ({exc})") from None
        arrays = [np.asarray(p.get(key, []), dtype=float).reshape(-1, 3) for p in people if p.get(key)]
        if individual is not None and people:
            ids = [str((p.get("person_id") or [-1])[0]) for p in people]
            arrays = [a for a, pid in zip(arrays, ids) if pid == individual]
        frames.append(arrays)
    tracks = person_tracks(frames)
    K = max((len(a) for tr in tracks for a in tr.values()), default=0)
    if K == 0:
        raise AnimreconError(f"{path}: no person with '{key}' in any of {len(files)} files")
    names = layout_names(K, skeleton, path)
    numbers = frame_numbers([f.name for f in files], path)

    def as_track(rows: dict[int, np.ndarray], notes=()) -> Track2D:
        data = np.full((len(files), K, 3), np.nan)
        for t, a in rows.items():
            if len(a) == K:
                data[t] = a
        data[data[..., 2] <= 0] = np.nan  # OpenPose writes 0, 0, 0 for undetected parts
        return _by_frame(Track2D(list(names), *_clean(data[..., :2], np.nan_to_num(data[..., 2]), path), numbers,
                                 notes))

    main = as_track(tracks[0])
    if len(tracks) == 1:
        return main
    crowded = sum(len(p) > 1 for p in frames)
    others = [tr for tr in tracks[1:] if len(tr) >= max(30, 0.1 * len(files))][:MAX_PEOPLE - 1]
    main.notes = (f"{path.name}: more than one person in {crowded} of {len(files)} frames ({len(tracks)} people "
                  f"followed from frame to frame; {1 + len(others)} seen in at least a tenth of them)",)
    main.others = tuple(as_track(tr) for tr in others)
    return main


def _distance(a: np.ndarray, b: np.ndarray) -> float:
    """Median distance (px) between two people's keypoints (K, 3) detected in both; inf if none."""
    both = (a[:, 2] > 0) & (b[:, 2] > 0) if len(a) == len(b) else np.zeros(0, dtype=bool)
    return float(np.median(np.linalg.norm(a[both, :2] - b[both, :2], axis=1))) if both.sum() >= 3 else np.inf


def _size(a: np.ndarray) -> float:
    xy = a[a[:, 2] > 0, :2]
    return float(np.ptp(xy, axis=0).max()) if len(xy) >= 2 else 0.0


MAX_PEOPLE = 3  # people per camera an import tells apart


def person_tracks(frames: list[list[np.ndarray]], near: float = 0.5) -> list[dict[int, np.ndarray]]:
    """Each frame's detected people ((K, 3) arrays of x, y, c) followed from frame to frame:
    a person joins the track whose last detection is nearest (median keypoint distance under
    ``near`` of its size), else starts one. Tracks that never overlap the best one in time join
    it (the subject found again after it was missed). Returns tracks (frame -> person), seen
    longest and most confidently first (the sum of their mean confidences)."""
    tracks: list[dict] = []
    for t, people in enumerate(frames):
        pairs = sorted((_distance(p, tr["last"]) / max(_size(tr["last"]), 1.0), i, j)
                       for i, p in enumerate(people) for j, tr in enumerate(tracks))
        used_p, used_t = set(), set()
        for d, i, j in pairs:
            if d > near:
                break
            if i not in used_p and j not in used_t:
                tracks[j]["rows"][t] = tracks[j]["last"] = people[i]
                used_p.add(i)
                used_t.add(j)
        tracks += [{"last": p, "rows": {t: p}} for i, p in enumerate(people) if i not in used_p]
    score = lambda rows: sum(a[:, 2].mean() for a in rows.values())  # noqa: E731
    out = sorted((tr["rows"] for tr in tracks), key=score, reverse=True)
    joined: list[dict[int, np.ndarray]] = []
    for rows in out:  # pieces that never overlap a longer track in time are more of it
        host = next((j for j in joined if not j.keys() & rows.keys()), None)
        if host is None:
            joined.append(dict(rows))
        else:
            host.update(rows)
    return sorted(joined, key=score, reverse=True)


def _extent(xy: np.ndarray) -> np.ndarray:
    """(T,) the larger side of each frame's keypoint box (T, K, 2), NaN where none."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN frames
        return np.nanmax(np.nanmax(xy, axis=1) - np.nanmin(xy, axis=1), axis=-1)


def _epipolar_share(a: Track2D, b: Track2D, frames_a: np.ndarray, frames_b: np.ndarray, rng) -> float:
    """How well one person in camera a and one in camera b are the same: the share of their
    shared detections (frames in common, both confident) that one fundamental matrix explains
    (RANSAC at 2% of the person's size). The same person moving through the room fits far
    better than two people; NaN with fewer than 50 shared detections."""
    import cv2

    common, ia, ib = np.intersect1d(frames_a, frames_b, return_indices=True)
    if not len(common):
        return float("nan")
    if a.names != b.names:
        return float("nan")
    A, B = a.xy[ia].reshape(-1, 2), b.xy[ib].reshape(-1, 2)
    ok = np.isfinite(A).all(1) & np.isfinite(B).all(1) & (a.confidence[ia].ravel() > 0.3) & \
        (b.confidence[ib].ravel() > 0.3)
    if ok.sum() < 50:
        return float("nan")
    A, B = A[ok], B[ok]
    if len(A) > 3000:
        pick = rng.choice(len(A), 3000, replace=False)
        A, B = A[pick], B[pick]
    size = np.nanmedian(np.concatenate([_extent(a.xy[ia]), _extent(b.xy[ib])]))
    F, mask = cv2.findFundamentalMat(A.astype(np.float64), B.astype(np.float64), cv2.FM_RANSAC,
                                     max(0.02 * size, 1.0), 0.999, 2000)
    return float(mask.mean()) if F is not None and mask is not None else 0.0


def associate_people(tracks: dict[str, Track2D]) -> tuple[dict[str, Track2D], list[str]]:
    """One person in every camera, the same one: where a camera saw more than one person
    (``Track2D.others``), the one whose detections share one epipolar geometry with the other
    cameras' people (:func:`_epipolar_share`, summed over cameras) is kept, so that a bystander
    seen more confidently in one camera is not taken for the subject there. Coordinate ascent
    from each camera's most confident person. Returns the picks and a note per decided camera."""
    cams = [c for c in tracks if tracks[c].others]
    if not cams or len(tracks) < 2:
        return tracks, []
    rng = np.random.default_rng(0)
    cand = {c: [tracks[c], *tracks[c].others] for c in tracks}
    rows = {c: [t.frames if t.frames is not None else np.arange(len(t.xy)) for t in cand[c]] for c in tracks}
    cache: dict = {}

    def share(c, i, d, j):
        k = (c, i, d, j) if c < d else (d, j, c, i)
        if k not in cache:
            cache[k] = _epipolar_share(cand[c][i], cand[d][j], rows[c][i], rows[d][j], rng)
        return cache[k]

    pick = {c: 0 for c in tracks}

    def total(c, i):
        vals = [share(c, i, d, pick[d]) for d in tracks if d != c]
        vals = [v for v in vals if np.isfinite(v)]
        return float(np.mean(vals)) if vals else float("nan")

    for _ in range(3):
        changed = False
        for c in cams:
            scores = [total(c, i) for i in range(len(cand[c]))]
            if np.isfinite(scores).any():
                best = int(np.nanargmax(scores))
                changed |= best != pick[c]
                pick[c] = best
        if not changed:
            break
    notes = []
    for c in cams:
        scores = [total(c, i) for i in range(len(cand[c]))]
        shown = ", ".join(f"{s:.0%}" for s in scores)
        chosen = "its most confident person" if pick[c] == 0 else f"person {pick[c] + 1} by confidence"
        notes.append(f"{c}: kept {chosen}, the one the other cameras' detections agree with (share of shared "
                     f"detections one epipolar geometry explains, per person: {shown})")
    out = {c: cand[c][pick[c]] for c in tracks}
    for c in cams:
        out[c].notes = tracks[c].notes
    return out, notes


def _is_anipose_csv(path: Path) -> bool:
    if path.suffix.lower() != ".csv" or not path.is_file():
        return False
    with open(path, encoding="utf-8", errors="replace") as f:
        cols = f.readline().strip().split(",")
    return any(c.endswith("_x") for c in cols) and any(c.endswith("_y") for c in cols)


@KEYPOINT_FORMATS.register("anipose-csv", "CSV with <part>_x, <part>_y, <part>_score columns", _is_anipose_csv)
def load_anipose_csv(path: Path, individual: str | None = None, skeleton: str = "") -> Track2D:
    import pandas as pd

    df = pd.read_csv(path)
    parts = [c[:-2] for c in df.columns if c.endswith("_x") and f"{c[:-2]}_y" in df.columns]
    if not parts:
        raise AnimreconError(f"{path}: no <part>_x / <part>_y column pairs")
    xy = np.stack([df[[f"{p}_x", f"{p}_y"]].to_numpy(dtype=float) for p in parts], axis=1)
    conf = np.stack([df[f"{p}_score"].to_numpy(dtype=float) if f"{p}_score" in df else
                     df[f"{p}_likelihood"].to_numpy(dtype=float) if f"{p}_likelihood" in df else
                     np.ones(len(df)) for p in parts], axis=1)
    return Track2D(parts, *_clean(xy, conf, path))




def camera_name(path: Path, regex: str = DEFAULT_CAM_REGEX) -> str:
    """The camera a file belongs to: group ``cam`` (or 1) of ``regex`` searched in the file
    name, else the file's stem."""
    m = re.search(regex, path.name)
    if m is None:
        return path.stem
    return m.group("cam") if "cam" in m.groupdict() else m.group(1) if m.groups() else m.group(0)


def by_camera(paths: list[Path], regex: str, setting: str, named: dict[Path, str] | None = None) -> dict[str, Path]:
    """Camera -> path by :func:`camera_name` (or ``named``: a path's camera where its folder
    says it), cameras in natural order. ``setting`` names where the regex came from, for
    messages; an invalid regex or two paths for one camera are errors."""
    try:
        re.compile(regex)
    except re.error as exc:
        raise AnimreconError(f"{setting} {regex!r}: not a valid regular expression ({exc})") from None
    out: dict[str, Path] = {}
    for p in paths:
        cam = (named or {}).get(p) or camera_name(p, regex)
        if cam in out:
            raise AnimreconError(f"{p}: camera '{cam}' again (also {out[cam].name}); give {setting} a group "
                                 "that tells them apart")
        out[cam] = p
    return dict(sorted(out.items(), key=lambda kv: natural_key(kv[0])))


def merge_cameras(tracks: dict[str, Track2D]) -> tuple[list[str], list[str], np.ndarray, np.ndarray, np.ndarray,
                                                       list[str], list[str]]:
    """Stack per-camera tracks: cameras in natural order, keypoint names as the union in order
    of first appearance, frames the union of the cameras' frame numbers (NaN where a camera has
    none). Returns (cameras, names, frames (T,), xy (C, T, K, 2), confidence (C, T, K), notes,
    warnings). A camera none of whose keypoint names another
    camera has is a warning (it cannot be triangulated with them); cameras that share no name
    at all are an error."""
    cams = sorted(tracks, key=natural_key)
    names: list[str] = []
    for c in cams:
        names += [n for n in tracks[c].names if n not in names]
    numbers = {c: tracks[c].frames if tracks[c].frames is not None else np.arange(len(tracks[c].xy)) for c in cams}
    frames = np.unique(np.concatenate([numbers[c] for c in cams]))
    T = len(frames)
    xy = np.full((len(cams), T, len(names), 2), np.nan)
    conf = np.zeros((len(cams), T, len(names)))
    notes, warnings = [], []
    holders = {n: sum(n in tracks[c].names for c in cams) for n in names}
    if len(cams) > 1 and max(holders.values(), default=0) < 2:
        raise AnimreconError("the cameras share no keypoint name ("
                             + "; ".join(f"{c}: {', '.join(tracks[c].names[:4])}{' ...' if len(tracks[c].names) > 4 else ''}"
                                         for c in cams)
                             + "): the files are of different skeletons; re-export them with one set of body parts")
    for i, c in enumerate(cams):
        tr = tracks[c]
        idx = np.array([names.index(n) for n in tr.names])
        rows = np.searchsorted(frames, numbers[c])
        xy[i, rows[:, None], idx[None, :]] = tr.xy
        conf[i, rows[:, None], idx[None, :]] = tr.confidence
        if len(cams) > 1 and all(holders[k] < 2 for k in tr.names):
            warnings.append(f"{c}: none of its {len(tr.names)} keypoint names ({', '.join(tr.names[:3])} ...) is in "
                            "another camera's file, so it adds nothing to triangulation")
        else:
            missing = [n for n in names if n not in tr.names]
            if missing:
                notes.append(f"{c}: no {', '.join(missing)} (NaN)")
        notes += [f"{c}: {n}" for n in tr.notes]
        if len(tr.xy) < T:
            notes.append(f"{c}: {len(tr.xy)} frames of {T} (padded with NaN)")
        if tr.nonfinite:
            warnings.append(f"{c}: {tr.nonfinite} detections had non-finite coordinates or confidence (inf, or NaN "
                            "though detected); they are treated as missing")
    return cams, names, frames, xy, conf, notes, warnings
