"""Measurement tables and scan keypoints as users bring them (CSV), and the depth lookup."""

import numpy as np
import pytest

from animrecon.errors import AnimreconError
from animrecon.io.depth import depth_at
from animrecon.io.keypoints3d import read_scan_keypoints
from animrecon.io.measurements import read_measurements, write_measurements_csv


def test_measurement_csv_round_trip_and_errors(tmp_path):
    p = write_measurements_csv(tmp_path / "m.csv", ["cow1", "cow2"], ["height", "girth"],
                               np.array([[1.25, np.nan], [1.5, 2.0]]), text={"pose": ["normalised", "raw"]})
    subjects, names, values = read_measurements(p)
    assert subjects == ["cow1"] and names == ["height", "girth"]  # only the normalised rows
    np.testing.assert_array_equal(np.isnan(values), [[False, True]])
    (tmp_path / "manual.csv").write_text("animal,height,girth\ncow1,1.3,\ncow2,1.4,2.1\n")
    s, n, v = read_measurements(tmp_path / "manual.csv")
    assert s == ["cow1", "cow2"] and n == ["height", "girth"] and v[1].tolist() == [1.4, 2.1]
    (tmp_path / "bad.csv").write_text("animal,height\ncow1,tall\n")
    with pytest.raises(AnimreconError, match="row 2, column 'height': expected a number"):
        read_measurements(tmp_path / "bad.csv")
    (tmp_path / "short.csv").write_text("animal,height\ncow1\n")
    with pytest.raises(AnimreconError, match="row 2 has 1 cells"):
        read_measurements(tmp_path / "short.csv")
    with pytest.raises(AnimreconError, match="file not found"):
        read_measurements(tmp_path / "none.csv")


def test_scan_keypoint_csv(tmp_path):
    (tmp_path / "k.csv").write_text("name,x,y,z,confidence\nwithers,0.1,0.2,1.3,0.9\nnose,,,,\n")
    names, xyz, conf = read_scan_keypoints(tmp_path / "k.csv")
    assert names == ["withers", "nose"] and xyz[0].tolist() == [0.1, 0.2, 1.3] and np.isnan(xyz[1]).all()
    assert conf.tolist() == [0.9, 0.0]


def test_depth_at_takes_the_front_surface():
    z = np.zeros((9, 9))
    z[:, :5] = 1.0   # the animal
    z[:, 5:] = 3.0   # the floor behind it
    z[4, 2] = 0      # a hole
    got = depth_at(z, np.array([[4.6, 4.0], [2.0, 4.0], [20.0, 1.0]]), radius=2)
    assert got[0] == 1.0 and got[1] == 1.0 and np.isnan(got[2])  # at the edge, not the floor's depth
