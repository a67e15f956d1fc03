"""No deserialiser that can run code ever sees a user's file (docs/reliability.md).

Each crafted file carries a payload that would create a marker file if it ran; the tests check
that the payload is live (the unsafe reader would run it) and that animrecon never runs it.
"""

import os
import pickle
import re
from pathlib import Path

import numpy as np
import pytest

from tests.helpers import one_line_error

REPO = Path(__file__).resolve().parents[1]


class Payload:
    """Unpickling this creates ``marker``."""

    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def dlc_table_with_payload(path: Path, marker: Path, attribute: str) -> None:
    """A DeepLabCut .h5 (pandas table layout) whose ``attribute`` pickle is replaced by one
    that runs code."""
    import h5py

    from animrecon.io.dlc import write_dlc_h5

    write_dlc_h5(path, np.ones((3, 2, 2)), np.ones((3, 2)), ["head", "tail"], "DLC_resnet50_x")
    with h5py.File(path, "a") as f:
        node = f["df_with_missing"] if attribute == "non_index_axes" else f["df_with_missing/table"]
        node.attrs[attribute] = np.bytes_(pickle.dumps([Payload(marker)], protocol=0))


@pytest.mark.parametrize("attribute", ["non_index_axes", "values_block_0_kind"])
def test_a_dlc_table_with_a_pickle_payload_never_runs(tmp_path, capsys, attribute):
    import pandas as pd

    marker = tmp_path / "pwned"
    src = tmp_path / "raw" / "cam1DLC_resnet50_x.h5"
    src.parent.mkdir(parents=True)
    dlc_table_with_payload(src, marker, attribute)
    live = tmp_path / "live.h5"
    dlc_table_with_payload(live, tmp_path / "live_marker", attribute)
    try:
        pd.read_hdf(live)
    except Exception:  # pandas chokes on what the payload returned, after running it
        pass
    assert (tmp_path / "live_marker").exists()  # the payload is live: pandas.read_hdf runs it

    one_line_error(capsys, ["-p", tmp_path, "import-keypoints", src], "cam1DLC_resnet50_x.h5",
                   "pickled Python object", "refusing")
    assert not marker.exists()
    assert not (tmp_path / "keypoints2d.h5").exists()


def test_a_dlc_file_with_an_object_column_is_refused(tmp_path, capsys):
    import pandas as pd

    marker = tmp_path / "pwned"
    cols = pd.MultiIndex.from_tuples([("s", "head", "x"), ("s", "head", "y"), ("s", "head", "likelihood")],
                                     names=["scorer", "bodyparts", "coords"])
    df = pd.DataFrame([[1.0, 2.0, Payload(marker)]] * 2, columns=cols)
    src = tmp_path / "cam1DLC.h5"
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # PyTables' warning that it pickles the object column
        df.to_hdf(src, key="df_with_missing", format="fixed")
    one_line_error(capsys, ["-p", tmp_path, "import-keypoints", src], "cam1DLC.h5", "object column")
    assert not marker.exists()


def test_dlc_files_read_without_pandas_match_pandas(tmp_path):
    """The h5py reader against pandas itself, on both of pandas' layouts and multi-animal columns."""
    import pandas as pd

    from animrecon.io.keypoints2d import load_dlc_h5

    cols = pd.MultiIndex.from_product([["sc"], ["ind1", "ind2"], ["head", "tail"], ["x", "y", "likelihood"]],
                                      names=["scorer", "individuals", "bodyparts", "coords"])
    values = np.random.default_rng(0).random((5, 12))
    values[2, 3] = np.nan
    df = pd.DataFrame(values, columns=cols)
    for layout in ("table", "fixed"):
        path = tmp_path / f"{layout}.h5"
        df.to_hdf(path, key="df_with_missing", format=layout)
        for ind in ("ind1", "ind2"):
            got = load_dlc_h5(path, ind)
            want = pd.read_hdf(path).xs(ind, level=1, axis=1)
            assert got.names == ["head", "tail"]
            np.testing.assert_array_equal(got.xy[..., 0], want.xs("x", level=-1, axis=1).to_numpy())
            seen = np.isfinite(want.xs("x", level=-1, axis=1).to_numpy())  # a NaN coordinate: missing
            np.testing.assert_array_equal(got.confidence, np.where(seen, want.xs("likelihood", level=-1, axis=1), 0))


BANNED = {
    r"^\s*(import|from)\s+(pickle|cPickle|dill|joblib|marshal|shelve)\b": "a pickle-family module",
    r"\bpickle\.(loads?|Unpickler)\b": "unpickling",
    r"\b(read_pickle|read_hdf|HDFStore)\s*\(": "pandas' HDF5/pickle readers (they unpickle)",
    r"allow_pickle\s*=\s*True": "np.load(allow_pickle=True)",
    r"\byaml\.(load_all|unsafe_load|full_load)\s*\(": "yaml loading without safe_load",
    r"\byaml\.load\s*\((?![^)]*SafeLoader)": "yaml.load without a SafeLoader",
    r"\b(eval|exec)\s*\(": "eval/exec",
    r"shell\s*=\s*True": "subprocess with shell=True",
    r"\bos\.system\s*\(": "os.system",
}


def test_no_code_running_deserialiser_in_the_package():
    offences = []
    for path in sorted((REPO / "animrecon").rglob("*.py")):
        for n, line in enumerate(path.read_text().splitlines(), 1):
            code = line.split("#", 1)[0]
            for pattern, what in BANNED.items():
                if re.search(pattern, code):
                    offences.append(f"{path.relative_to(REPO)}:{n}: {what}: {line.strip()}")
            for call in re.finditer(r"torch\.load\s*\(", code):
                if "weights_only=True" not in code[call.start():]:
                    offences.append(f"{path.relative_to(REPO)}:{n}: torch.load without weights_only=True")
    assert not offences, "\n".join(offences)


def test_the_scan_catches_what_it_bans(tmp_path):
    """The patterns match the calls they are there for (so the scan above can fail)."""
    samples = ["import pickle", "pd.read_hdf(p)", "np.load(p, allow_pickle=True)", "yaml.load(text)",
               "eval(s)", "subprocess.run(c, shell=True)", "os.system(c)"]
    for s in samples:
        assert any(re.search(p, s) for p in BANNED), s
    for safe in ("yaml.safe_load(text)", 'yaml.load(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))'):
        assert not any(re.search(p, safe) for p in BANNED), safe
    assert os.path.isdir(REPO / "animrecon")
