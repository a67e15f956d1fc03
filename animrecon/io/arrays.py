"""Named numeric arrays from NPZ or HDF5 files (the cue files of trackers and CSE models).

NPZ is read with ``allow_pickle=False``: an object array is refused, never unpickled.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from animrecon.errors import AnimreconError


def read_arrays(path: Path) -> dict[str, np.ndarray]:
    """The named numeric arrays of an NPZ file or of an HDF5 file's top level."""
    suffix = path.suffix.lower()
    try:
        if suffix == ".npz":
            with np.load(path, allow_pickle=False) as z:
                return {k: z[k] for k in z.files}
        if suffix in (".h5", ".hdf5"):
            import h5py

            with h5py.File(path, "r") as f:
                return {k: f[k][()] for k in f.keys() if isinstance(f[k], h5py.Dataset)}
    except ValueError as e:  # an object array: it would need pickle
        raise AnimreconError(f"{path}: {e} (cues are numeric arrays; object arrays are never unpickled)") from None
    except (OSError, EOFError, zipfile.BadZipFile) as e:
        raise AnimreconError(f"{path}: not a readable {suffix[1:].upper()} file ({e or 'empty'})") from None
    raise AnimreconError(f"{path}: cues are read from .npz or .h5 files, not {suffix or 'a file without a suffix'}")


def write_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """An NPZ that ``np.load`` reads, compressed and byte-identical for the same arrays (NumPy's
    own ``savez`` stamps each entry with the time of writing), written atomically."""
    from animrecon.io.artifact import atomic_path

    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as z:
            for name, a in arrays.items():
                info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
                info.compress_type = zipfile.ZIP_DEFLATED
                with z.open(info, "w", force_zip64=True) as f:
                    np.lib.format.write_array(f, np.asanyarray(a), allow_pickle=False)
