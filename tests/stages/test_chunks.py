"""Long recordings in parts: the chunk plan (core.sampling), the merge of parts (io.parts,
`animrecon merge`), and fit / triangulate-bpst over a --frame-range against the whole run."""

import json
from pathlib import Path

import numpy as np
import pytest

from animrecon.cli import main
from animrecon.core.sampling import chunk_ranges, owned_rows, rows_in, rows_with_references
from animrecon.errors import AnimreconError
from animrecon.io.artifact import read_artifact, write_artifact
from animrecon.io.parts import assemble, part_attrs, range_line
from tests.helpers import one_line_error
from tests.stages.test_fit import base, project  # noqa: F401  (test_fit's tiny project, with its short fit config)
from tests.synth.test_synth_outputs import tiny  # noqa: F401  (the session fixture)


# ----------------------------------------------------------------------------- the plan
def test_chunk_ranges_cover_every_frame_with_the_overlap_both_sides():
    numbers = np.arange(100, 200)  # frame numbers 100..199
    ranges = chunk_ranges(numbers, 25, 5)
    assert ranges == [(100, 130), (120, 155), (145, 180), (170, 200)]
    spans = [rows_in(numbers, a, b) for a, b in ranges]
    assert owned_rows(spans) == [(0, 25), (25, 50), (50, 75), (75, 100)]  # each share cut at its middle
    assert chunk_ranges(numbers, 100, 5) == [(100, 200)]
    assert chunk_ranges(np.arange(60), 25, 0) == [(0, 25), (25, 60)]  # no 10-frame sliver at the end
    with pytest.raises(ValueError):
        chunk_ranges(numbers, 0, 5)


def test_chunk_ranges_follow_recorded_frame_numbers():
    numbers = np.array([0, 2, 4, 10, 11, 12, 30, 31])  # labelled frames, not consecutive
    ranges = chunk_ranges(numbers, 4, 1)
    assert ranges == [(0, 12), (10, 32)]  # rows 0..4 and 3..7, by their frame numbers
    assert [rows_in(numbers, a, b) for a, b in ranges] == [(0, 5), (3, 8)]


def test_owned_rows_refuses_gaps_and_nested_chunks():
    assert owned_rows([(0, 10), (10, 20)]) == [(0, 10), (10, 20)]  # touching
    assert owned_rows([(0, 12), (8, 20)]) == [(0, 10), (10, 20)]
    with pytest.raises(ValueError, match="in no chunk"):
        owned_rows([(0, 10), (12, 20)])
    with pytest.raises(ValueError, match="does not follow"):
        owned_rows([(0, 20), (5, 15)])


def test_rows_with_references_adds_the_stage1_rows():
    rows, refs, block = rows_with_references(100, [0, 50, 99], (40, 60))
    assert rows.tolist() == [0, *range(40, 60), 99]
    assert rows[refs].tolist() == [0, 50, 99] and rows[block[0]:block[1]].tolist() == list(range(40, 60))
    with pytest.raises(ValueError):
        rows_in(np.arange(10), 20, 30)


# ----------------------------------------------------------------------------- the merge
def _part(path, frames, value, config="a: 1\n", frame_range=None, stage="triangulate-bpst", lengths=(1.0,)):
    T = len(frames)
    frame_range = frame_range or (int(frames[0]), int(frames[-1]) + 1)
    kp = np.full((T, 2, 3), value, float)
    kp[:, 0, 0] = frames  # each frame's own value, to see where it came from
    write_artifact(path, "animrecon.points3d", {
        "frames": np.asarray(frames), "keypoints": kp, "reprojection_error": np.zeros((T, 2)),
        "views": np.full((T, 2), 2, np.int32), "flags": np.zeros((T, 2), np.uint8),
        "keypoint_names": np.array(["a", "b"], dtype=object), "segments": np.array([[0, 1]]),
        "segment_lengths": np.array(lengths)}, units="m", config=config + range_line(frame_range),
        attrs=part_attrs(stage, frame_range) | {"robust": {"noise_px": value}})
    return path


def test_assemble_takes_each_frame_from_the_part_that_owns_it(tmp_path):
    a = _part(tmp_path / "a.h5", np.arange(0, 14), 1.0)
    b = _part(tmp_path / "b.h5", np.arange(6, 30), 2.0, lengths=(1.5,))
    m = assemble([b, a])  # in any order
    assert m.data["frames"].tolist() == list(range(30))
    kp = m.data["keypoints"]
    assert (kp[:10, 1, 1] == 1.0).all() and (kp[10:, 1, 1] == 2.0).all()  # the share 6..13 cut at 10
    assert kp[:, 0, 0].tolist() == list(range(30))
    assert m.differ == ["segment_lengths"] and m.data["segment_lengths"].tolist() == [1.0]
    assert m.config == "a: 1\n" and m.stage == "triangulate-bpst"
    assert [p["owned"] for p in m.parts] == [[0, 10], [10, 30]]
    assert [p["frame_range"] for p in m.parts] == [[0, 14], [6, 30]]
    assert m.attrs["robust"] == {"noise_px": 1.0}


def test_assemble_refuses_what_is_not_one_run(tmp_path):
    a = _part(tmp_path / "a.h5", np.arange(0, 10), 1.0)
    with pytest.raises(AnimreconError, match="in no part"):
        assemble([a, _part(tmp_path / "gap.h5", np.arange(12, 20), 1.0)])
    with pytest.raises(AnimreconError, match="config differs"):
        assemble([a, _part(tmp_path / "cfg.h5", np.arange(8, 20), 1.0, config="a: 2\n")])
    with pytest.raises(AnimreconError, match="does not follow"):
        assemble([_part(tmp_path / "big.h5", np.arange(0, 30), 1.0), _part(tmp_path / "in.h5", np.arange(5, 20), 1.0)])
    with pytest.raises(AnimreconError, match="fit part"):
        assemble([a, _part(tmp_path / "fit.h5", np.arange(8, 20), 1.0, stage="fit")])
    whole = tmp_path / "whole.h5"
    _part(whole, np.arange(0, 10), 1.0)
    write_artifact(whole, "animrecon.points3d", read_artifact(whole).data, units="m")  # no frame_range
    with pytest.raises(AnimreconError, match="not a part"):
        assemble([a, whole])


# ----------------------------------------------------------------------------- the stages
def test_fit_in_two_parts_merges_into_the_whole_runs_artifact(project, capsys):  # noqa: F811
    p = str(project)
    kp = ["--keypoints", "truth/keypoints3d.h5"]
    assert main(["-p", p, "fit", *kp, "--out", "whole.h5"]) == 0
    whole = read_artifact(project / "whole.h5", "animrecon.fit")
    T = len(whole["frames"])
    cut = int(whole["frames"][T // 2])
    for name, rng in (("p0.h5", f"0:{cut + 2}"), ("p1.h5", f"{cut - 2}:{int(whole['frames'][-1]) + 1}")):
        assert main(["-p", p, "fit", *kp, "--frame-range", rng, "--out", name]) == 0
    part = read_artifact(project / "p0.h5", "animrecon.fit")
    assert part.json_attr("frame_range") == [0, cut + 2] and len(part["frames"]) == cut + 2
    assert main(["-p", p, "merge", "p1.h5", "p0.h5"]) == 0
    capsys.readouterr()
    merged = read_artifact(project / "fit.h5", "animrecon.fit")
    assert merged["frames"].tolist() == whole["frames"].tolist()
    np.testing.assert_allclose(merged["beta"], whole["beta"], atol=1e-9)  # Stage I on the same frames: one shape
    np.testing.assert_allclose(merged["stage1_frames"], whole["stage1_frames"])
    np.testing.assert_array_equal(merged["theta"][:T // 2], whole["theta"][:T // 2])  # the first part's own frames
    truth = read_artifact(project / "truth" / "pose.h5")
    err = {k: np.linalg.norm(a["keypoints"] - truth["keypoints"], axis=-1).mean() for k, a in (("whole", whole),
                                                                                                ("merged", merged))}
    assert err["merged"] < 1.25 * err["whole"], err  # the second part's fresh start lands as well (bench_chunks: angles)
    masks = read_artifact(project / "fit_masks.h5", "animrecon.masks")
    assert masks["masks"].shape == read_artifact(project / "whole_masks.h5")["masks"].shape
    assert "frame_range" not in merged.attrs and [q["owned"] for q in json.loads(merged.attrs["parts"])] == \
        [[0, cut], [cut, int(whole["frames"][-1]) + 1]]
    assert main(["-p", p, "fit", *kp]) == 0  # the merged fit is the whole run's: up to date
    assert "up to date" in capsys.readouterr().err
    assert main(["-p", p, "inspect", "fit.h5"]) == 0
    shown = capsys.readouterr().out
    assert "merged from 2 parts" in shown and "p0.h5" in shown


def test_triangulation_parts_merge_with_their_trc(project, capsys):  # noqa: F811
    p = str(project)
    assert main(["-p", p, "triangulate-bpst", "--frame-range", "0:3", "--out", "t0.h5"]) == 0
    assert main(["-p", p, "triangulate-bpst", "--frame-range", "2:99", "--out", "t1.h5"]) == 0
    assert (project / "reports" / "t0_triangulation.png").exists()
    assert main(["-p", p, "merge", "t0.h5", "t1.h5"]) == 0
    merged = read_artifact(project / "points3d.h5", "animrecon.points3d")
    kp2 = read_artifact(project / "keypoints2d.h5")
    assert len(merged["frames"]) == kp2["keypoints"].shape[1]
    assert (project / "points3d.trc").exists()


def test_frame_range_errors(project, capsys):  # noqa: F811
    kp = ["fit", "--keypoints", "truth/keypoints3d.h5"]
    one_line_error(capsys, ["-p", str(project), *kp, "--frame-range", "500:600"], "keypoints3d.h5", "--frame-range",
                   "no frame in 500:600")
    one_line_error(capsys, ["-p", str(project), *kp, "--frame-range", "5:"], "give both START and STOP")
    one_line_error(capsys, ["-p", str(project), *kp, "--frame-range", "6:2"], "START must be below STOP")
    one_line_error(capsys, ["-p", str(project), "merge", "nope.h5"], "nope.h5", "not found")
    one_line_error(capsys, ["-p", str(project), "merge", "truth/pose.h5"], "not a part")


def test_merge_refuses_parts_of_inputs_since_changed_and_keeps_what_is_there(project, capsys):  # noqa: F811
    p = str(project)
    tri = ["-p", p, "triangulate-bpst"]
    assert main([*tri, "--frame-range", "0:6", "--out", "t0.h5"]) == 0 and main([*tri, "--frame-range", "4:10", "--out", "t1.h5"]) == 0
    one_line_error(capsys, ["-p", p, "merge", "t0.h5", "t1.h5", "--out", "t1.h5"], "t1.h5", "one of the parts")
    kp = project / "keypoints2d.h5"
    before = kp.read_bytes()
    art = read_artifact(kp)
    write_artifact(kp, "animrecon.keypoints2d", art.data | {"keypoints": art["keypoints"] + 1.0}, units="px")
    one_line_error(capsys, ["-p", p, "merge", "t0.h5", "t1.h5"], "keypoints2d.h5", "changed since the parts were made")
    assert not (project / "points3d.h5").exists()
    kp.write_bytes(before)
    assert main(["-p", p, "merge", "t0.h5", "t1.h5"]) == 0


def test_batch_steps_run_parts_side_by_side_and_stop_at_a_failed_part(tmp_path):
    import h5py

    from animrecon.stages.batch_chunks import steps

    with h5py.File(tmp_path / "keypoints2d.h5", "w") as f:
        f["frames"] = np.arange(100, 110)
    ok = lambda cmd: {"stage": " ".join(cmd), "status": "done", "seconds": 1.0, "error": ""}  # noqa: E731
    plan = steps(tmp_path, [["import-keypoints"], ["triangulate-bpst"], ["fit"]], 4, 1)
    assert next(plan) == [[["import-keypoints"]]]  # the stages before the chunked one: one task
    parts = plan.send([[ok(["import-keypoints"])]])
    assert [p[0][p[0].index("--frame-range") + 1] for p in parts] == ["100:105", "103:109", "107:110"]
    assert all(Path(p[0][p[0].index("--out") + 1]).parent == tmp_path / "parts" for p in parts)
    failed = {"stage": "x", "status": "failed", "seconds": 2.0, "error": "error: boom"}
    with pytest.raises(StopIteration) as stop:
        plan.send([[ok(parts[0][0])], [failed], [ok(parts[2][0])]])  # no merge after a failed part
    assert [(r["stage"], r["status"]) for r in stop.value.value] == [
        ("import-keypoints", "done"), ("triangulate-bpst", "failed"), ("fit", "not run")]
    assert stop.value.value[1]["error"] == "error: boom" and stop.value.value[1]["parts"] == 3
