"""Self-describing HDF5 artifacts: validated, atomic writes and checked reads.

See :mod:`animrecon.io.schemas` for what each schema holds and docs/artifacts.md for the
file attributes every artifact carries.

Every file animrecon writes goes through :func:`atomic_path`: it is written to a temporary
file beside its destination (``.NAME.XXXX.PID.tmp``), flushed to disk, and renamed into place
only when complete. Inside :func:`transaction` the renames wait until the whole block has
succeeded, so a stage's outputs appear together or not at all (docs/reliability.md). HDF5
files are built in memory and written with plain file writes: a full disk or a file-size limit
is an ordinary ``OSError`` then, never a crash inside the HDF5 library.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import os
import tempfile
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping

import numpy as np

from animrecon import __version__
from animrecon.errors import AnimreconError, ArtifactError, ShapeError
from animrecon.io.schemas import SCHEMAS, Schema

STRING = "string"
TEMP_SUFFIX = ".tmp"


def fingerprint(path: Path) -> tuple:
    """What identifies a file's bytes without reading them: (device, inode, size, mtime);
    a folder's is that of every file inside it."""
    path = Path(path)
    if path.is_dir():
        return tuple((p.relative_to(path).as_posix(), fingerprint(p)) for p in sorted(path.rglob("*")) if p.is_file())
    st = path.stat()
    return (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns)


_HASHES: dict[tuple, str] = {}


def sha256_file(path: Path, chunk: int = 1 << 20) -> str:
    """SHA-256 of a file's bytes (hex); of a folder, over its files' relative paths and hashes.

    Remembered per :func:`fingerprint`, so a stage's key and the provenance it records hash
    the same bytes once; a file replaced in between (a new inode) is hashed anew."""
    path = Path(path)
    if path.is_dir():
        h = hashlib.sha256()
        for p in sorted(q for q in path.rglob("*") if q.is_file()):
            h.update(f"{p.relative_to(path).as_posix()}\0{sha256_file(p)}\n".encode())
        return h.hexdigest()
    memo = (str(path.resolve()), fingerprint(path))
    if memo not in _HASHES:
        h = hashlib.sha256()
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(chunk), b""):
                h.update(block)
        _HASHES[memo] = h.hexdigest()
    return _HASHES[memo]


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


class Transaction:
    """Files written inside :func:`transaction`, renamed into place together at its end.

    ``before`` hooks run once every file is complete and before any rename (a check that can
    still abort the whole block); ``after`` hooks run once every file is in place (a stage
    records its key there, last)."""

    def __init__(self) -> None:
        self.files: list[tuple[Path, Path]] = []  # (temporary, destination)
        self.before: list[Callable[[], None]] = []
        self.after: list[Callable[[], None]] = []

    def commit(self) -> None:
        for hook in self.before:
            hook()
        for tmp, dest in self.files:
            os.replace(tmp, dest)
        self.files = []
        for hook in self.after:
            hook()

    def discard(self) -> None:
        for tmp, _ in self.files:
            tmp.unlink(missing_ok=True)
        self.files = []


_TRANSACTION: ContextVar[Transaction | None] = ContextVar("animrecon_transaction", default=None)


@contextmanager
def transaction() -> Iterator[Transaction]:
    """Defer the renames of every :func:`atomic_path` inside the block to its end: on success
    all files move into place (in the order written), on any exception none does and every
    temporary is removed. Transactions nest; an inner one commits on its own."""
    tx = Transaction()
    token = _TRANSACTION.set(tx)
    try:
        yield tx
        _TRANSACTION.reset(token)
        token = None
        tx.commit()
    finally:
        if token is not None:
            _TRANSACTION.reset(token)
        tx.discard()


def current_transaction() -> Transaction | None:
    """The innermost :func:`transaction` being run, if any."""
    return _TRANSACTION.get()


def on_commit(hook: Callable[[], None]) -> None:
    """Run ``hook`` once the enclosing transaction's files are all in place (at once outside
    one): removing a progress file only when the result it led to is there."""
    tx = _TRANSACTION.get()
    if tx is None:
        hook()
    else:
        tx.after.append(hook)


def _cannot_write(path: Path, exc: OSError) -> AnimreconError:
    reason = exc.strerror or str(exc)
    return AnimreconError(f"{path}: cannot be written ({reason}); the files already there are unchanged")


@contextmanager
def atomic_path(path: Path, defer: bool = True) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; move it over ``path`` only on success (at the
    end of the enclosing :func:`transaction`, if any and ``defer``: a stage's own progress
    file is renamed at once).

    A crash or exception leaves whatever was at ``path`` untouched; a failed write (a full
    disk, a file-size limit, a read-only folder) is an AnimreconError naming ``path``.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=f".{os.getpid()}{TEMP_SUFFIX}", dir=path.parent)
    except OSError as exc:
        raise AnimreconError(f"{path.parent}: cannot write in this folder ({exc.strerror or exc})") from None
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        try:
            yield tmp_path
            with open(tmp_path, "rb+") as f:  # on disk before the rename: a power cut keeps old or new
                os.fsync(f.fileno())
            os.chmod(tmp_path, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual permissions
        except OSError as exc:
            raise _cannot_write(path, exc) from None
        tx = _TRANSACTION.get() if defer else None
        if tx is not None:
            tx.files.append((tmp_path, path))
        else:
            os.replace(tmp_path, path)
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise


def remove_stale_temporaries(folder: Path, alive: Callable[[int], bool]) -> list[Path]:
    """Remove the temporaries (``.NAME.XXXX.PID.tmp``) of processes no longer ``alive`` in
    ``folder`` and below; the removed paths."""
    gone = []
    for p in Path(folder).rglob(f".*{TEMP_SUFFIX}"):
        pid = p.name[: -len(TEMP_SUFFIX)].rpartition(".")[2]
        if p.is_file() and pid.isdigit() and not alive(int(pid)):
            p.unlink(missing_ok=True)
            gone.append(p)
    return gone


def _as_numpy(name: str, value) -> np.ndarray:
    if hasattr(value, "detach"):  # torch tensor
        value = value.detach().cpu().numpy()
    arr = np.asarray(value)
    if arr.dtype.kind in "OU":
        arr = np.asarray([str(v) for v in arr.reshape(-1)], dtype=object).reshape(arr.shape)
    return arr


def check_dims(schema: Schema, data: Mapping[str, np.ndarray], source: str) -> dict[str, int]:
    """Check datasets against ``schema``: required present, ranks and sizes agree.

    Returns the size of each named axis. Raises ArtifactError naming ``source`` and the field.
    """
    sizes: dict[str, int] = {}
    for name in data:
        if name not in schema.datasets:
            raise ArtifactError(f"{source}: dataset '{name}' is not part of schema {schema.name}")
    for name, spec in schema.datasets.items():
        if name not in data:
            if spec.required:
                raise ArtifactError(f"{source}: missing dataset '{name}' required by {schema.name}")
            continue
        shape = data[name].shape
        if len(shape) != len(spec.dims):
            raise ArtifactError(f"{source}: dataset '{name}' has shape {shape}, expected dims "
                                f"({', '.join(spec.dims)})")
        for axis, (dim, n) in enumerate(zip(spec.dims, shape)):
            if dim.isdigit():
                if n != int(dim):
                    raise ArtifactError(f"{source}: dataset '{name}' axis {axis} has size {n}, "
                                        f"expected {dim}")
            elif sizes.setdefault(dim, n) != n:
                raise ArtifactError(f"{source}: dataset '{name}' axis {axis} ({dim}) has size {n}, "
                                    f"but other datasets give {dim} = {sizes[dim]}")
    return sizes


@contextmanager
def h5_in_memory(path: Path) -> Iterator[Any]:
    """An HDF5 file built in memory, written to ``path`` with plain file writes when the block
    ends (nothing written if it raises). HDF5 writing to disk itself can crash the process
    when a write fails part-way (a full disk, a file-size limit); a Python write fails cleanly."""
    import h5py

    f = h5py.File(f"{path}.{id(path)}.inmemory", "w", driver="core", backing_store=False)
    try:
        yield f
        f.flush()
        image = f.id.get_file_image()
    finally:
        f.close()
    with open(path, "wb") as out:
        out.write(image)


def write_artifact(
    path: Path,
    schema: str,
    data: Mapping[str, Any],
    *,
    units: str,
    config: str = "",
    inputs: Mapping[str, Path] | None = None,
    stage_key: str = "",
    attrs: Mapping[str, Any] | None = None,
    compress: bool = False,
    created: str | None = None,
    chunks: Mapping[str, tuple] | None = None,
    defer: bool = True,
) -> Path:
    """Validate ``data`` against ``schema`` and write it atomically to ``path``.

    ``inputs`` maps a role ("template", "gt", ...) to the input file; its SHA-256 is
    recorded. ``attrs`` are extra scalar or JSON-able file attributes. ``created`` overrides
    the creation time (ISO 8601); reproducible outputs pass a fixed one. ``chunks`` gives a
    dataset's HDF5 chunk shape (e.g. one frame), compressed. ``defer`` as for :func:`atomic_path`.
    """
    import h5py

    spec = SCHEMAS[schema]
    arrays = {k: _as_numpy(k, v) for k, v in data.items()}
    check_dims(spec, arrays, str(path))
    record = {role: {"path": str(p), "sha256": sha256_file(Path(p))} for role, p in (inputs or {}).items()}
    with atomic_path(Path(path), defer) as tmp, h5_in_memory(tmp) as f:
        f.attrs["schema"] = spec.name
        f.attrs["schema_version"] = spec.version_str
        f.attrs["animrecon_version"] = __version__
        f.attrs["created"] = created or _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
        f.attrs["config"] = config
        f.attrs["inputs"] = json.dumps(record)
        f.attrs["stage_key"] = stage_key
        f.attrs["units"] = units
        for key, value in (attrs or {}).items():
            f.attrs[key] = value if isinstance(value, (str, int, float, bool)) else json.dumps(value)
        for name, arr in arrays.items():
            ds_spec = spec.datasets[name]
            if arr.dtype == object:
                ds = f.create_dataset(name, data=arr, dtype=h5py.string_dtype())
            else:
                opts = {}
                if chunks and name in chunks:
                    opts = {"compression": "gzip", "compression_opts": 4, "shuffle": True,
                            "chunks": tuple(min(c, n) for c, n in zip(chunks[name], arr.shape))}
                elif compress and arr.ndim >= 2 and arr.size > 4096:
                    opts = {"compression": "gzip", "compression_opts": 4, "shuffle": True,
                            "chunks": (1,) * (arr.ndim - 2) + arr.shape[-2:]}
                ds = f.create_dataset(name, data=arr, **opts)
            ds.attrs["dims"] = json.dumps(list(ds_spec.dims))
            ds.attrs["unit"] = units if ds_spec.unit == "world" else ds_spec.unit
    return Path(path)


@dataclass
class Artifact:
    """An artifact read into memory."""

    path: Path
    schema: Schema
    version: str
    attrs: dict[str, Any]
    data: dict[str, np.ndarray] = field(repr=False)

    @property
    def units(self) -> str:
        return str(self.attrs.get("units", ""))

    @property
    def stage_key(self) -> str:
        return str(self.attrs.get("stage_key", ""))

    @property
    def inputs(self) -> dict:
        return json.loads(self.attrs.get("inputs") or "{}")

    def input_path(self, role: str) -> Path | None:
        """The file recorded as input ``role``: where it was, else one of its name beside this
        artifact (a project folder moved or copied); None when none was recorded or neither is there."""
        recorded = self.inputs.get(role, {}).get("path")
        for candidate in ([Path(recorded), self.path.parent / Path(recorded).name] if recorded else []):
            if candidate.exists():
                return candidate
        return None

    def json_attr(self, key: str, default: Any = None) -> Any:
        """A file attribute that :func:`write_artifact` stored as JSON (a list, a dict)."""
        value = self.attrs.get(key)
        return default if value is None else json.loads(value) if isinstance(value, str) else value

    def __getitem__(self, name: str) -> np.ndarray:
        return self.data[name]

    def __contains__(self, name: str) -> bool:
        return name in self.data

    def get(self, name: str, default=None):
        return self.data.get(name, default)

    def names(self, name: str) -> list[str]:
        """A string dataset as a list of str."""
        return [str(_text(v)) for v in self.data[name]]


def open_h5(path: Path):
    import h5py

    path = Path(path)
    if not path.exists():
        raise ArtifactError(f"{path}: file not found")
    if path.is_dir():
        raise ArtifactError(f"{path}: is a folder, expected an HDF5 artifact")
    try:
        return h5py.File(path, "r")
    except OSError as exc:
        raise ArtifactError(f"{path}: not a readable HDF5 file (truncated or corrupt?): "
                            f"{str(exc).splitlines()[0]}") from None


def _text(v):
    return v.decode() if isinstance(v, bytes) else v


def file_attrs(f) -> dict[str, Any]:
    """An open HDF5 file's attributes, bytes decoded."""
    return {k: _text(v) for k, v in f.attrs.items()}


def list_datasets(path: Path, f) -> list[tuple[str, Any]]:
    """(name, h5py.Dataset) of every dataset in an open file, in file order."""
    import h5py

    found: list[tuple[str, Any]] = []
    try:
        f.visititems(lambda name, obj: found.append((name, obj)) if isinstance(obj, h5py.Dataset) else None)
    except (OSError, RuntimeError, KeyError) as exc:
        raise ArtifactError(f"{path}: cannot be read (truncated or corrupt?): {str(exc).splitlines()[0]}") from None
    return found


def load_dataset(path: Path, name: str, ds) -> np.ndarray:
    """A dataset's values; a read failure becomes an ArtifactError naming file and dataset."""
    try:
        return np.asarray(ds[()])
    except OSError as exc:
        raise ArtifactError(f"{path}: dataset '{name}' cannot be read (truncated or corrupt?): "
                            f"{str(exc).splitlines()[0]}") from None


def read_header(path: Path) -> tuple[str, str, dict[str, Any]]:
    """(schema name, version, attrs) without loading data."""
    with open_h5(path) as f:
        attrs = file_attrs(f)
    return str(attrs.get("schema", "")), str(attrs.get("schema_version", "")), attrs


def _check_version(path: Path, schema: Schema, version: str) -> None:
    try:
        major, minor = (int(x) for x in version.split("."))
    except ValueError:
        raise ArtifactError(f"{path}: attribute 'schema_version' is {version!r}, expected 'major.minor'") from None
    if major > schema.version[0]:
        raise ArtifactError(f"{path}: {schema.name} version {version} is newer than this animrecon "
                            f"reads ({schema.version_str}); upgrade animrecon")
    if major < schema.version[0]:
        raise ArtifactError(f"{path}: {schema.name} version {version} is older than this animrecon "
                            f"reads ({schema.version_str}); re-run the stage that made it")


def read_artifact(path: Path, schema: str | tuple[str, ...] | None = None) -> Artifact:
    """Read and check an artifact; ``schema`` names the schema (or schemas) expected.

    Raises ArtifactError for a missing or corrupt file, a wrong or unknown schema, a newer
    major version, missing datasets or inconsistent shapes.
    """
    path = Path(path)
    with open_h5(path) as f:
        attrs = file_attrs(f)
        name = str(attrs.get("schema", ""))
        expected = (schema,) if isinstance(schema, str) else schema
        if not name:
            raise ArtifactError(f"{path}: no 'schema' attribute; not an animrecon artifact")
        if expected and name not in expected:
            raise ArtifactError(f"{path}: schema is {name}, expected {' or '.join(expected)}")
        if name not in SCHEMAS:
            raise ArtifactError(f"{path}: unknown schema {name}")
        spec = SCHEMAS[name]
        version = str(attrs.get("schema_version", ""))
        _check_version(path, spec, version)
        data = {key: load_dataset(path, key, ds) for key, ds in list_datasets(path, f) if key in spec.datasets}
    check_dims(spec, data, str(path))
    if name in CONTENT_CHECKS:
        try:
            CONTENT_CHECKS[name](data)
        except ShapeError as exc:
            raise ArtifactError(f"{path}: {exc}") from None
    return Artifact(path, spec, version, attrs, data)


def _check_camera_artifact(data: Mapping[str, np.ndarray]) -> None:
    from animrecon.core.checks import check_cameras

    names = [str(_text(v)) for v in data["names"]]
    check_cameras(names, data["image_size"], data["K"], data["dist"], data["R"], data["t"])


def _nonempty(dataset: str, axes: str):
    """A check that ``dataset``'s axes (named as in its dims) are not empty."""

    def check(data: Mapping[str, np.ndarray]) -> None:
        for name, n in zip(axes.split(), data[dataset].shape):
            if name != "-" and n == 0:
                raise ShapeError(f"dataset '{dataset}' has no {name} (size 0 along that axis)")

    return check


# schema -> a check of the values (beyond shapes) every reader of that schema relies on
CONTENT_CHECKS: dict[str, Callable[[Mapping[str, np.ndarray]], None]] = {
    "animrecon.cameras": _check_camera_artifact,
    "animrecon.keypoints2d": _nonempty("keypoints", "cameras frames keypoints -"),
    "animrecon.points3d": _nonempty("keypoints", "frames keypoints -"),
    "animrecon.keypoints3d": _nonempty("keypoints", "frames keypoints -"),
    "animrecon.masks": _nonempty("masks", "cameras frames - -"),
}
