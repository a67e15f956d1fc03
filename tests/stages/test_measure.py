"""measure: pose-normalised measurements of the synth pig reproduce its truth, raw ones do
not; declared specs are checked against the template's landmarks."""

import shutil

import numpy as np
import pytest
import yaml

from animrecon.cli import main
from animrecon.io.artifact import read_artifact
from tests.helpers import one_line_error
from tests.synth.test_synth_outputs import tiny  # noqa: F401  (the session fixture)
from tests.synth.test_synth_pig import pig_synth  # noqa: F401  (the session fixture)


@pytest.fixture
def project(pig_synth, tmp_path):  # noqa: F811
    dst = tmp_path / "pig"
    shutil.copytree(pig_synth, dst, ignore=shutil.ignore_patterns("population", "depth"))
    return dst


def test_normalised_measurements_match_the_truth(project, capsys):
    assert main(["-p", str(project), "measure", "truth/pose.h5"]) == 0
    m = read_artifact(project / "measurements.h5", "animrecon.measurements")
    raw = read_artifact(project / "measurements_raw.h5", "animrecon.measurements")
    truth = read_artifact(project / "truth" / "measurements.h5", "animrecon.measurements")
    assert m.names("names") == truth.names("names") and m.names("subjects") == ["frame_0000"]
    np.testing.assert_allclose(m["values"][0], truth["values"][0], rtol=1e-9)  # the truth is the neutral pose
    assert np.abs(raw["values"][0] / truth["values"][0] - 1).max() > 0.02  # the walking pose changes them
    lines = (project / "measurements.csv").read_text().splitlines()
    assert lines[0].startswith("subject,pose,body_length") and len(lines) == 3
    assert "heart_girth" in capsys.readouterr().out


def write_specs(project, specs):
    cfg = yaml.safe_load((project / "animrecon.yaml").read_text())
    cfg["measure"]["specs"] = specs
    (project / "animrecon.yaml").write_text(yaml.safe_dump(cfg))


def test_declared_specs_and_missing_landmarks(project, capsys):
    write_specs(project, [{"name": "length", "kind": "length", "joints": ["neck1", "tail1"]},
                          {"name": "hips", "kind": "width", "joints": ["hip"], "parts": [1]}])
    assert main(["-p", str(project), "measure", "truth/pose.h5", "-o", "mine.h5"]) == 0
    m = read_artifact(project / "mine.h5", "animrecon.measurements")
    assert m.names("names") == ["length", "hips"] and np.isfinite(m["values"]).all()
    write_specs(project, [{"name": "withers", "kind": "height", "joints": ["withers"]}])
    one_line_error(capsys, ["-p", project, "--force", "measure", "truth/pose.h5", "-o", "x.h5"],
                   "measure.specs[0]", "landmark joint 'withers' is not a bone of the template")
    write_specs(project, [{"name": "w", "kind": "volume", "joints": ["hip"]}])
    one_line_error(capsys, ["-p", project, "--force", "measure", "truth/pose.h5", "-o", "x.h5"], "measure.specs[0]",
                   "expected {name, kind")
    assert not (project / "x.h5").exists()


def test_a_template_without_built_in_measurements(tiny, capsys):  # noqa: F811
    one_line_error(capsys, ["-p", tiny, "measure", "truth/pose.h5", "-o", "/nonexistent/never.h5"],
                   "measure.specs is empty", "declare them")


