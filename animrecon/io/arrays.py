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
