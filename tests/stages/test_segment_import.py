"""segment-import: every mask format, clean-up, part maps, frames, and the error paths."""

import json
import shutil

import cv2
import h5py
import numpy as np
import pytest

from animrecon.cli import main
from animrecon.io.artifact import read_artifact
from animrecon.io.masks import MASK_FORMATS, frame_number
from tests.helpers import one_line_error, project_copy
from tests.synth.test_synth_outputs import tiny  # noqa: F401  (the session fixture)


@pytest.fixture
def project(tiny, tmp_path, monkeypatch):  # noqa: F811
    artifacts = lambda d, names: [n for n in names if d == str(tiny) and n.endswith(".h5")  # noqa: E731
                                  and n not in ("template.h5",)]
    return project_copy(tiny, tmp_path / "proj", monkeypatch, ignore=artifacts)


def stack_of(project, cam="cam1"):
    files = sorted((project / "raw" / "masks" / cam).glob("*.png"))
    return np.stack([cv2.imread(str(f), cv2.IMREAD_GRAYSCALE) for f in files]) > 0


def test_synth_masks_and_frames(project, capsys):
    assert main(["-p", str(project), "segment-import"]) == 0
    m = read_artifact(project / "masks.h5", "animrecon.masks")
    assert m["masks"].shape == (3, 10, 96, 128) and m.names("camera_names") == ["cam1", "cam2", "cam3"]
    np.testing.assert_array_equal(m["masks"][0] > 0, stack_of(project))
    f = read_artifact(project / "frames.h5", "animrecon.frames")
    assert f["frames"].shape == (3, 10, 96, 128, 3) and f["frames"].dtype == np.uint8
    rgb = cv2.imread(str(project / "raw" / "frames" / "cam2" / "frame_0004.png"))[..., ::-1]
    np.testing.assert_array_equal(f["frames"][1, 4], rgb)
    with h5py.File(project / "masks.h5") as h:
        assert h["masks"].chunks == (1, 1, 96, 128) and h["masks"].compression == "gzip"
    assert (project / "reports" / "segment_import.png").exists()
    assert main(["inspect", str(project / "masks.h5")]) == 0
    assert "C T H W" in capsys.readouterr().out


def test_a_camera_without_masks_keeps_its_frames(project, capsys):
    """cam3's masks missing: a warning naming it; its frames are kept in frames.h5."""
    import shutil

    shutil.rmtree(project / "raw" / "masks" / "cam3")
    assert main(["-p", str(project), "segment-import"]) == 0
    err = capsys.readouterr().err
    assert "no masks for camera cam3" in err and "frames are kept" in err
    assert read_artifact(project / "masks.h5", "animrecon.masks").names("camera_names") == ["cam1", "cam2"]
    f = read_artifact(project / "frames.h5", "animrecon.frames")
    assert f.names("camera_names") == ["cam1", "cam2", "cam3"] and f["frames"].shape[0] == 3
    rgb = cv2.imread(str(project / "raw" / "frames" / "cam3" / "frame_0004.png"))[..., ::-1]
    np.testing.assert_array_equal(f["frames"][2, 4], rgb)


def test_formats_agree(project, tmp_path):
    from pycocotools import mask as rle

    truth = stack_of(project).astype(np.uint8)
    np.save(tmp_path / "cam1.npy", truth * 255)
    with h5py.File(tmp_path / "cam1.h5", "w") as f:
        f["sam/masks"] = truth
    coco = {"images": [], "annotations": []}
    for t, m in enumerate(truth):
        coco["images"].append({"id": t + 1, "file_name": f"cam1_{t:05d}.jpg", "height": 96, "width": 128})
        enc = rle.encode(np.asfortranarray(m))
        coco["annotations"].append({"id": t + 1, "image_id": t + 1, "category_id": 1,
                                    "segmentation": {"size": enc["size"], "counts": enc["counts"].decode()}})
    (tmp_path / "cam1.json").write_text(json.dumps(coco))
    video = tmp_path / "cam1.avi"
    w = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (128, 96), isColor=False)
    for m in truth:
        w.write(m * 255)
    w.release()
    for name, fmt in (("cam1.npy", "numpy"), ("cam1.h5", "hdf5"), ("cam1.json", "coco-rle"), ("cam1.avi", "video")):
        assert MASK_FORMATS.resolve(tmp_path / name).name == fmt
        frames, stack = MASK_FORMATS.load(tmp_path / name)
        got = stack > 127 if stack.max() > 1 else stack > 0
        if fmt == "video":  # lossy: nearly the same
            assert (got != truth.astype(bool)).mean() < 0.01
        else:
            np.testing.assert_array_equal(got, truth.astype(bool))
        np.testing.assert_array_equal(frames, np.arange(10))


def test_cleanup_and_part_labels(project):
    masks = project / "raw" / "masks"
    speck = cv2.imread(str(masks / "cam1" / "frame_0000.png"), cv2.IMREAD_GRAYSCALE)
    speck[2:4, 2:4] = 255  # a separate blob
    cv2.imwrite(str(masks / "cam1" / "frame_0000.png"), speck)
    cfg = (project / "animrecon.yaml").read_text().replace("largest_component: false", "largest_component: true")
    (project / "animrecon.yaml").write_text(cfg)
    assert main(["-p", str(project), "segment-import"]) == 0
    m = read_artifact(project / "masks.h5")["masks"]
    assert m[0, 0, 2:4, 2:4].max() == 0 and m[0, 0].sum() > 50
    # part labels through the template's part names
    parts = project / "truth" / "parts"
    parts_map = "part_map: ['1:head', '5:legs', '2:thorax', '3:abdomen', '4:antennae']"
    cfg = cfg.replace("labels: false", "labels: true").replace("part_map: []", parts_map)
    (project / "animrecon.yaml").write_text(cfg.replace("largest_component: true", "largest_component: false"))
    assert main(["-p", str(project), "--force", "segment-import", str(parts), "--out", "parts.h5", "--frames-out", "f2.h5"]) == 0
    p = read_artifact(project / "parts.h5")["masks"]
    raw = cv2.imread(str(parts / "cam2" / "frame_0003.png"), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(p[1, 3], raw)  # the map is the identity for the synth's own labels
    assert set(np.unique(p)) <= {0, 1, 2, 3, 4, 5}



def coco_parts(project, folder, names: dict[int, str], score=None) -> None:
    """The synth's part labels of each camera as a COCO JSON per camera (folder/camN.json), one
    RLE annotation per part and frame, category ``names`` (synth label -> name); ``score``
    (label -> score) as a segmenter's results carry it."""
    from pycocotools import mask as rle

    folder.mkdir()
    for cam in ("cam1", "cam2", "cam3"):
        files = sorted((project / "truth" / "parts" / cam).glob("*.png"))
        coco = {"images": [], "annotations": [], "categories": [{"id": 10 + k, "name": n} for k, n in names.items()]}
        for t, f in enumerate(files):
            labels = cv2.imread(str(f), cv2.IMREAD_UNCHANGED)
            coco["images"].append({"id": t + 1, "file_name": f.name, "height": 96, "width": 128})
            for k in names:
                enc = rle.encode(np.asfortranarray((labels == k).astype(np.uint8)))
                a = {"id": len(coco["annotations"]) + 1, "image_id": t + 1, "category_id": 10 + k,
                     "segmentation": {"size": enc["size"], "counts": enc["counts"].decode()}}
                coco["annotations"].append(a | ({"score": score[k]} if score else {}))
        (folder / f"{cam}.json").write_text(json.dumps(coco))


def test_coco_part_masks_by_category_name(project, capsys):
    """Part masks as a part segmenter writes COCO: categories named as the template's parts map
    to them by name (a category the template lacks is left out, said aloud); a part_map entry
    may name a category; annotations below segment_import.min_score are dropped."""
    names = {1: "Head", 2: "thorax", 3: "abdomen", 4: "antennae", 5: "LEGS", 6: "wing"}
    coco_parts(project, project / "coco", names, score={k: 0.2 if k == 4 else 0.9 for k in names})
    cfg = (project / "animrecon.yaml").read_text().replace("labels: false", "labels: true")
    (project / "animrecon.yaml").write_text(cfg)
    capsys.readouterr()
    assert main(["-p", str(project), "segment-import", str(project / "coco"), "--out", "parts.h5",
                 "--frames-out", "f2.h5"]) == 0
    err = capsys.readouterr().err
    assert "Head -> head" in err and "LEGS -> legs" in err and "left out: wing" in err
    p = read_artifact(project / "parts.h5")["masks"]
    raw = cv2.imread(str(project / "truth" / "parts" / "cam2" / "frame_0003.png"), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(p[1, 3], raw)  # by name, the synth's own labels come back
    (project / "animrecon.yaml").write_text(cfg.replace("min_score: 0.0", "min_score: 0.5").replace(
        "part_map: []", "part_map: ['Head:head', 'thorax:thorax', '13:abdomen', 'antennae:antennae', 'legs:legs']"))
    assert main(["-p", str(project), "segment-import", str(project / "coco"), "--out", "parts.h5",
                 "--frames-out", "f2.h5"]) == 0
    p = read_artifact(project / "parts.h5")["masks"]
    np.testing.assert_array_equal(p[1, 3], np.where(raw == 4, 0, raw))  # the antennae scored 0.2: dropped
    (project / "animrecon.yaml").write_text(cfg.replace("part_map: []", "part_map: ['tail:thorax']"))
    one_line_error(capsys, ["-p", str(project), "-q", "segment-import", str(project / "coco"), "--out", "x.h5"],
                   "part_map[0]", "no COCO category 'tail'")
    assert not (project / "x.h5").exists()


def test_errors(project, capsys):
    shutil.copy(project / "truth" / "cameras.h5", project / "cameras.h5")
    with h5py.File(project / "cameras.h5", "a") as f:
        f["image_size"][0] = [130, 96]
    one_line_error(capsys, ["-p", str(project), "-q", "segment-import"], "cam1 images are 128x96", "image_size 130x96")
    (project / "cameras.h5").unlink()
    assert main(["-p", str(project), "-q", "import-keypoints"]) == 0
    with h5py.File(project / "keypoints2d.h5", "a") as f:  # pretend only 5 frames were tracked
        data = f["keypoints"][:, :5]
        del f["keypoints"]
        f["keypoints"] = data
        conf = f["confidence"][:, :5]
        del f["confidence"]
        f["confidence"] = conf
        if "frames" in f:
            del f["frames"]
    one_line_error(capsys, ["-p", str(project), "-q", "segment-import"], "frames 0..9 lie outside the frames 0..4")
    (project / "keypoints2d.h5").unlink()
    cfg = (project / "animrecon.yaml").read_text()
    (project / "animrecon.yaml").write_text(cfg.replace("part_map: []", "part_map: ['1:wing']"))
    one_line_error(capsys, ["-p", str(project), "-q", "segment-import"], "part_map[0]", "'1:wing'")
    (project / "animrecon.yaml").write_text(cfg)
    one_line_error(capsys, ["-p", str(project), "-q", "segment-import", str(project / "nope")], "nope: not found")
    bad = project / "raw" / "masks" / "cam2" / "frame_0003.png"
    bad.write_bytes(b"not a png")
    one_line_error(capsys, ["-p", str(project), "-q", "segment-import"], "frame_0003.png: cannot be read")
    assert not (project / "masks.h5").exists()


def test_frame_number():
    assert frame_number("frame_0012.png") == 12 and frame_number("cam3_img7_00031.jpg") == 31
    assert frame_number("mask.png") is None


def test_overlay_with_the_rendered_pose(project, capsys):
    assert main(["-p", str(project), "segment-import", "--pose", "truth/pose.h5", "--cameras", "truth/cameras.h5"]) == 0
    assert (project / "reports" / "segment_import.png").stat().st_size > 20000
    from animrecon.project import Project
    from animrecon.reports.segment_import import rendered_outlines

    r = rendered_outlines(Project(project), "truth/pose.h5", "truth/cameras.h5", "template.h5", ["cam1", "cam2", "cam3"], 0, (128, 96))
    m = read_artifact(project / "masks.h5")["masks"][:, 0] > 0
    iou = (m & (r > 0.5)).sum() / (m | (r > 0.5)).sum()
    assert iou > 0.85  # 128x96: legs are a pixel wide
    capsys.readouterr()
    before = (project / "masks.h5").read_bytes()
    one_line_error(capsys, ["-p", str(project), "-q", "--force", "segment-import", "--pose", "truth/pose.h5",
                            "--cameras", "truth/keypoints3d.h5"], "schema is animrecon.keypoints3d")
    assert (project / "masks.h5").read_bytes() == before


def fake_sam(monkeypatch, calls):
    """A stand-in `segment_anything` package with SAM's API: the predictor records each call
    and answers the prompt's box, filled."""
    import importlib.machinery
    import sys
    import types

    class Net:
        def __init__(self, checkpoint):
            calls.append(("checkpoint", checkpoint))

        def to(self, device):
            calls.append(("device", str(device)))
            return self

    class Predictor:
        def __init__(self, net):
            self.image = None

        def set_image(self, image):
            assert image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3
            self.image = image.copy()

        def predict(self, point_coords, point_labels, box, multimask_output):
            assert not multimask_output and (point_labels == 1).all()
            calls.append(("predict", self.image, point_coords, box))
            m = np.zeros(self.image.shape[:2], bool)
            x0, y0, x1, y1 = np.round(box).astype(int)
            m[y0:y1 + 1, x0:x1 + 1] = True
            return m[None], np.array([0.9]), None

    mod = types.ModuleType("segment_anything")
    mod.__spec__ = importlib.machinery.ModuleSpec("segment_anything", None)
    mod.sam_model_registry = {"default": Net, "vit_h": Net, "vit_l": Net, "vit_b": Net}
    mod.SamPredictor = Predictor
    monkeypatch.setitem(sys.modules, "segment_anything", mod)


def test_sam_prompted_by_the_keypoints(project, monkeypatch, tmp_path):
    calls = []
    fake_sam(monkeypatch, calls)
    ckpt = tmp_path / "sam_vit_b_01ec64.pth"
    ckpt.write_bytes(b"weights")
    assert main(["-p", str(project), "--device", "cpu", "segment-import", "--sam", str(ckpt)]) == 0
    assert ("checkpoint", str(ckpt)) in calls and ("device", "cpu") in calls
    kp = read_artifact(project / "keypoints2d.h5", "animrecon.keypoints2d")
    frames = read_artifact(project / "frames.h5", "animrecon.frames")["frames"]
    masks = read_artifact(project / "masks.h5", "animrecon.masks")["masks"]
    predicts = [c for c in calls if c[0] == "predict"]
    assert len(predicts) == 3 * 10  # every camera and frame of the tiny project has confident keypoints
    for i, (_, image, pts, box) in enumerate(predicts):
        c, t = divmod(i, 10)
        np.testing.assert_array_equal(image, frames[c, t])
        ok = np.isfinite(kp["keypoints"][c, t]).all(1) & (kp["confidence"][c, t] >= 0.5)
        np.testing.assert_allclose(pts, kp["keypoints"][c, t][ok])
        assert (box[:2] <= pts.min(0)).all() and (box[2:] >= pts.max(0)).all()
        assert masks[c, t].sum() == (np.round(box[2]) - np.round(box[0]) + 1) * (np.round(box[3]) - np.round(box[1]) + 1)


def test_sam_errors(project, capsys, tmp_path):
    ckpt = tmp_path / "sam_vit_b.pth"
    ckpt.write_bytes(b"weights")
    one_line_error(capsys, ["-p", project, "segment-import", "--sam", ckpt], "segment_anything", "animrecon segment-import MASKS")
    one_line_error(capsys, ["-p", project, "segment-import", "raw/masks", "--sam", ckpt], "not both")
    shutil.rmtree(project / "raw" / "masks")
    one_line_error(capsys, ["-p", project, "segment-import"], "raw/masks: not found", "COCO RLE", "--sam")
    assert not (project / "masks.h5").exists()


def test_sam_checkpoint_and_model_errors(project, capsys, monkeypatch, tmp_path):
    fake_sam(monkeypatch, [])
    one_line_error(capsys, ["-p", project, "segment-import", "--sam", tmp_path / "nope_vit_b.pth"], "checkpoint not found")
    odd = tmp_path / "weights.pth"
    odd.write_bytes(b"w")
    one_line_error(capsys, ["-p", project, "segment-import", "--sam", odd], "segment_import.sam_model", "vit_h")
