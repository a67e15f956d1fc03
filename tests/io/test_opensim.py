"""OpenSim .mot files: what write_mot writes, read_mot reads back; and its one-line errors."""

import numpy as np
import pytest

from animrecon.errors import AnimreconError
from animrecon.io.opensim import read_mot, write_mot


def test_round_trip(tmp_path):
    values = np.array([[1.5, -2.25, 0.0], [3.0, 4.0, np.nan]])
    write_mot(tmp_path / "a.mot", values, ["elbow", "wrist", "tx"], 50.0)
    names, got, degrees = read_mot(tmp_path / "a.mot")
    assert names == ["elbow", "wrist", "tx"] and degrees
    np.testing.assert_allclose(got, values)
    write_mot(tmp_path / "b.mot", values[:, :1], ["elbow"], 50.0, in_degrees=False)
    assert read_mot(tmp_path / "b.mot")[2] is False


def test_an_opensim_ik_file(tmp_path):
    (tmp_path / "ik.mot").write_text("Coordinates\nversion=1\nnRows=2\nnColumns=3\ninDegrees=yes\n\nUnits are S.I. "
                                     "units (second, meters, Newtons, ...)\nendheader\n"
                                     "time\telbow_flex\tpro_sup\n0.00\t10.0\t-5.0\n0.01\t11.0\t-4.0\n")
    names, values, degrees = read_mot(tmp_path / "ik.mot")
    assert names == ["elbow_flex", "pro_sup"] and values.shape == (2, 2) and degrees


@pytest.mark.parametrize("text, message", [
    ("time\ta\n0\t1\n", "no 'endheader'"),
    ("endheader\nframe\ta\n0\t1\n", "'time' first"),
    ("endheader\ntime\ta\n0\tx\n", "line 3: not numbers"),
    ("endheader\ntime\ta\n0\t1\t2\n", "line 3: 3 values for 2 columns"),
    ("endheader\ntime\ta\n", "no rows"),
])
def test_errors(tmp_path, text, message):
    (tmp_path / "m.mot").write_text(text)
    with pytest.raises(AnimreconError, match=message):
        read_mot(tmp_path / "m.mot")
    with pytest.raises(AnimreconError, match="file not found"):
        read_mot(tmp_path / "none.mot")
