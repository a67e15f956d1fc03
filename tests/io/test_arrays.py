"""NPZ written the same way every time, and read back by NumPy and by read_arrays."""

import zipfile

import numpy as np

from animrecon.io.arrays import read_arrays, write_npz


def test_write_npz_round_trips_and_stamps_no_time(tmp_path):
    arrays = {"vertex": np.arange(12, dtype=np.int32).reshape(3, 4), "confidence": np.full((3, 4), 0.5, np.float16)}
    write_npz(tmp_path / "a.npz", arrays)
    with np.load(tmp_path / "a.npz") as z:  # NumPy's own reader
        assert sorted(z.files) == ["confidence", "vertex"]
        for k, v in arrays.items():
            assert z[k].dtype == v.dtype and np.array_equal(z[k], v)
    back = read_arrays(tmp_path / "a.npz")
    assert all(np.array_equal(back[k], v) for k, v in arrays.items())
    with zipfile.ZipFile(tmp_path / "a.npz") as z:
        assert {i.date_time for i in z.infolist()} == {(1980, 1, 1, 0, 0, 0)}  # the same bytes whenever written
