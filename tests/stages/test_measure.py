"""measure: pose-normalised measurements of the synth pig reproduce its truth, raw ones do
not; declared specs are checked against the template's landmarks."""

import shutil

import numpy as np
import pytest
import yaml

from animrecon.cli import main
from animrecon.io.artifact import read_artifact
from tests.helpers import one_line_error, project_copy
from tests.synth.test_synth_outputs import tiny  # noqa: F401  (the session fixture)
from tests.synth.test_synth_pig import pig_synth  # noqa: F401  (the session fixture)


@pytest.fixture
def project(pig_synth, tmp_path, monkeypatch):  # noqa: F811
    return project_copy(pig_synth, tmp_path / "pig", monkeypatch, ignore=shutil.ignore_patterns("population", "depth"))


def test_normalised_measurements_match_the_truth(project, capsys):
    assert main(["-p", str(project), "measure", "truth/pose.h5"]) == 0
    m = read_artifact(project / "measurements.h5", "animrecon.measurements")
    raw = read_artifact(project / "measurements_raw.h5", "animrecon.measurements")
    truth = read_artifact(project / "truth" / "measurements.h5", "animrecon.measurements")
    assert m.names("names") == truth.names("names") and m.names("subjects") == ["pig"]  # the folder's name
    np.testing.assert_allclose(m["values"][0], truth["values"][0], rtol=1e-9)  # the truth is the neutral pose
    assert np.abs(raw["values"][0] / truth["values"][0] - 1).max() > 0.02  # the walking pose changes them
    lines = (project / "measurements.csv").read_text().splitlines()
    assert lines[0].startswith("subject,pose,flags,withers_height") and len(lines) == 3
    assert "heart_girth" in capsys.readouterr().out


def write_config(project, section, **values):
    cfg = yaml.safe_load((project / "animrecon.yaml").read_text())
    cfg.setdefault(section, {}).update(values)
    (project / "animrecon.yaml").write_text(yaml.safe_dump(cfg))


def test_declared_specs_and_landmarks(project, capsys):
    write_config(project, "landmarks", vertices={"top": [8344], "hook_r": [7678], "hook_l": [2336]})
    write_config(project, "measure", specs=[
        {"name": "length", "kind": "length", "points": ["neck1", "tail1"]},
        {"name": "hips", "kind": "width", "points": ["hip"], "parts": ["MAIN_BODY"]},
        {"name": "hooks", "kind": "breadth", "points": ["hook_r", "hook_l"]},
        {"name": "top", "kind": "height", "points": ["top"], "parts": [1]}])
    assert main(["-p", str(project), "measure", "truth/pose.h5", "-o", "mine.h5", "--subject", "cow7"]) == 0
    m = read_artifact(project / "mine.h5", "animrecon.measurements")
    assert m.names("names") == ["length", "hips", "hooks", "top"] and m.names("subjects") == ["cow7"]
    truth = read_artifact(project / "truth" / "measurements.h5", "animrecon.measurements")
    # the same landmarks and kinds as the built-in ilium width and withers height
    np.testing.assert_allclose(m["values"][0, 2], truth["values"][0, truth.names("names").index("ilium_width")])
    np.testing.assert_allclose(m["values"][0, 3], truth["values"][0, truth.names("names").index("withers_height")])
    bad = [("measure", {"specs": [{"name": "w", "kind": "height", "points": ["withers2"]}]},
            "point 'withers2' is neither a bone of the template nor a declared landmark"),
           ("measure", {"specs": [{"name": "w", "kind": "volume", "points": ["hip"]}]}, "expected {name, kind"),
           ("measure", {"specs": [{"name": "w", "kind": "breadth", "points": ["hip"]}]}, "a breadth needs 2 points"),
           ("landmarks", {"vertices": {"top": [99999]}}, "landmarks.vertices.top: vertex 99999 is not on the template"),
           ("landmarks", {"vertices": {"top": "withers"}}, "expected a list of vertex indices")]
    for section, values, message in bad:
        write_config(project, section, **values)
        one_line_error(capsys, ["-p", project, "--force", "measure", "truth/pose.h5", "-o", "x.h5"], message)
        write_config(project, "landmarks", vertices={"top": [8344]})
    assert not (project / "x.h5").exists()


def test_a_template_without_built_in_measurements(tiny, capsys):  # noqa: F811
    one_line_error(capsys, ["-p", tiny, "measure", "truth/pose.h5", "-o", "/nonexistent/never.h5"],
                   "measure.specs is empty", "declare them")




def _doctored(project, name, theta_scale=1.0, **attrs):
    """truth/pose.h5 with the joint angles scaled and the fit-quality attributes fit --points
    records set to ``attrs``."""
    from animrecon.io.artifact import write_artifact

    art = read_artifact(project / "truth" / "pose.h5", "animrecon.pose")
    data = dict(art.data) | {k: np.array(art.names(k), dtype=object) for k in ("bone_names", "keypoint_names")}
    data["theta"] = data["theta"] * theta_scale
    write_artifact(project / name, "animrecon.pose", data, units=art.units, attrs=attrs)


def test_a_fit_floating_above_the_floor_or_far_from_its_cloud_is_flagged(project, capsys):
    """As on the real cow: the PIG's short legs left the mesh 0.23 m above the floor, with a
    95th-percentile residual of 0.375 m; measure writes the values with their flags and warns,
    or (measure.on_flag: fail) writes nothing."""
    import json

    _doctored(project, "floating.h5", residual_p95=0.375, residual_median=0.024, body_size=2.0, floor_gap=0.23)
    assert main(["-p", str(project), "measure", "floating.h5", "-o", "f.h5"]) == 0
    err = capsys.readouterr().err
    assert "may be wrong" in err and "0.23 m above the floor" in err and "residuals" in err
    lines = (project / "f.csv").read_text().splitlines()
    assert lines[0].startswith("subject,pose,flags,") and "all: residuals+floor" in lines[1]
    report = json.loads((project / "reports" / "f.json").read_text())
    assert len(report["fit_flags"]) == 2 and len(report["flagged"]) == 9
    _doctored(project, "good.h5", residual_p95=0.03, residual_median=0.01, body_size=2.0, floor_gap=0.01)
    assert main(["-p", str(project), "measure", "good.h5", "-o", "g.h5"]) == 0
    assert "may be wrong" not in capsys.readouterr().err
    assert json.loads((project / "reports" / "g.json").read_text())["flagged"] == []
    write_config(project, "measure", on_flag="fail")
    one_line_error(capsys, ["-p", project, "measure", "floating.h5", "-o", "x.h5"], "floating.h5", "floor",
                   "measure.on_flag: fail")
    assert not (project / "x.h5").exists()


def test_a_measurement_re_posing_changes_beyond_the_limit_is_flagged(project, capsys):
    """Joint angles six times the walking pose's: re-posing to theta = 0 moves some
    measurements by more than 60% of the larger value, and those (only those) are flagged 'pose'."""
    import json

    _doctored(project, "bent.h5", theta_scale=6.0)
    assert main(["-p", str(project), "measure", "bent.h5", "-o", "b.h5"]) == 0
    assert "pose-normalised against" in capsys.readouterr().err
    report = json.loads((project / "reports" / "b.json").read_text())
    norm = read_artifact(project / "b.h5", "animrecon.measurements")["values"][0]
    raw = read_artifact(project / "b_raw.h5", "animrecon.measurements")["values"][0]
    changed = [n for n, a, b in zip(report["measurement_flags"], norm, raw) if abs(a - b) / max(abs(a), abs(b)) > 0.6]
    assert changed and report["flagged"] == changed and report["fit_flags"] == []
