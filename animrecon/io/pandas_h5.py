"""pandas HDF5 files (what DeepLabCut's ``.h5`` are) read with h5py alone, never unpickled.

pandas writes a DataFrame through PyTables in one of two layouts:

- ``table`` (``pandas_type = frame_table``; DeepLabCut's ``analyze_videos``): a compound
  dataset ``KEY/table`` with an ``index`` field and ``values_block_N`` fields; the column labels
  are PyTables attributes holding *pickles* (``non_index_axes``, ``values_block_N_kind``);
- ``fixed`` (``pandas_type = frame``): ``block N_values`` arrays with their column labels as
  plain string arrays (``axis0_levelL`` / ``axis0_labelL``); an object column is a pickled
  ``VLArray``.

``pandas.read_hdf`` unpickles those attributes and object columns, so a crafted file runs
code. Here the label attributes are decoded by :func:`literal_pickle`, which walks the pickle's
opcodes (:mod:`pickletools`, a disassembler that executes nothing) and builds only lists,
tuples, dicts, strings and numbers: an opcode that would import or call anything is refused.
Object (pickled) columns are refused with a one-line error.
"""

from __future__ import annotations

import pickletools
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from animrecon.errors import AnimreconError

_MARK = object()
_PUSH = {"NONE": None, "NEWTRUE": True, "NEWFALSE": False, "EMPTY_LIST": "list", "EMPTY_TUPLE": "tuple",
         "EMPTY_DICT": "dict"}
_VALUES = {"INT", "BININT", "BININT1", "BININT2", "LONG", "LONG1", "LONG4", "FLOAT", "BINFLOAT", "STRING",
           "BINSTRING", "SHORT_BINSTRING", "UNICODE", "BINUNICODE", "SHORT_BINUNICODE", "BINUNICODE8",
           "BINBYTES", "SHORT_BINBYTES", "BINBYTES8"}


def literal_pickle(data: bytes, where: str):
    """The plain data (lists, tuples, dicts, str, bytes, int, float, bool, None) that the
    pickle ``data`` describes, built without unpickling; an opcode that would import, call or
    construct an object (GLOBAL, REDUCE, BUILD, ...) is an AnimreconError naming ``where``."""
    stack: list = []
    memo: dict = {}

    def since_mark() -> list:
        for i in range(len(stack) - 1, -1, -1):
            if stack[i] is _MARK:
                items = stack[i + 1:]
                del stack[i:]
                return items
        raise ValueError("no mark")

    try:
        for op, arg, _ in pickletools.genops(data):
            name = op.name
            if name in ("PROTO", "FRAME"):
                continue
            if name == "STOP":
                if len(stack) != 1:
                    raise ValueError("unbalanced stack")
                return stack[0]
            if name in _VALUES:
                stack.append(arg)
            elif name in _PUSH:
                value = _PUSH[name]
                stack.append([] if value == "list" else () if value == "tuple" else {} if value == "dict" else value)
            elif name == "MARK":
                stack.append(_MARK)
            elif name == "LIST":
                stack.append(since_mark())
            elif name == "TUPLE":
                stack.append(tuple(since_mark()))
            elif name in ("TUPLE1", "TUPLE2", "TUPLE3"):
                n = int(name[-1])
                items = tuple(stack[-n:])
                del stack[-n:]
                stack.append(items)
            elif name == "DICT":
                items = since_mark()
                stack.append(dict(zip(items[::2], items[1::2])))
            elif name == "APPEND":
                value = stack.pop()
                stack[-1].append(value)
            elif name == "APPENDS":
                items = since_mark()
                stack[-1].extend(items)
            elif name == "SETITEM":
                value, key = stack.pop(), stack.pop()
                stack[-1][key] = value
            elif name == "SETITEMS":
                items = since_mark()
                stack[-1].update(zip(items[::2], items[1::2]))
            elif name in ("PUT", "BINPUT", "LONG_BINPUT"):
                memo[arg] = stack[-1]
            elif name == "MEMOIZE":
                memo[len(memo)] = stack[-1]
            elif name in ("GET", "BINGET", "LONG_BINGET"):
                stack.append(memo[arg])
            elif name == "POP":
                stack.pop()
            elif name == "POP_MARK":
                since_mark()
            elif name == "DUP":
                stack.append(stack[-1])
            else:
                raise AnimreconError(f"{where}: holds a pickled Python object (opcode {name}), which could run "
                                     "code; refusing to read it")
            if stack and stack[-1] is not _MARK and not isinstance(stack[-1], (list, tuple, dict, str, bytes, int,
                                                                                  float, bool, type(None))):
                raise ValueError("unexpected value")
    except AnimreconError:
        raise
    except (ValueError, IndexError, KeyError, TypeError, AttributeError) as exc:
        raise AnimreconError(f"{where}: not a readable pickled label list ({exc})") from None
    raise AnimreconError(f"{where}: pickled data without an end (STOP)")


@dataclass
class Frame:
    """A DataFrame's content: ``columns`` as label tuples, ``level_names``, ``values`` (T, N)
    float64 in column order, and the row ``index`` (T,): numbers, or text (a MultiIndex's
    levels joined by '/')."""

    columns: list[tuple]
    level_names: list[str]
    values: np.ndarray
    index: np.ndarray


def _text(v) -> str:
    if isinstance(v, np.ndarray) and v.shape == ():
        v = v[()]
    return v.decode("utf-8", "replace") if isinstance(v, (bytes, np.bytes_)) else str(v)


def _numeric(path: Path, what: str, dtype) -> None:
    if np.dtype(dtype).kind not in "fiub":
        raise AnimreconError(f"{path}: {what} holds {np.dtype(dtype)} values (object or text columns); "
                             "a keypoint file holds numbers only")


def _labels(value, where: str) -> list[tuple]:
    labels = literal_pickle(bytes(value), where)
    if not isinstance(labels, list):
        raise AnimreconError(f"{where}: expected a list of column labels, got {type(labels).__name__}")
    return [tuple(c) if isinstance(c, (list, tuple)) else (c,) for c in labels]


def _read_table(path: Path, key: str, g) -> Frame:
    if "table" not in g:
        raise AnimreconError(f"{path}: group '{key}' has no 'table' dataset (pandas table layout)")
    table = g["table"]
    fields = table.dtype.names or ()
    axes = literal_pickle(bytes(g.attrs.get("non_index_axes", b"")), f"{path}: {key} attribute non_index_axes")
    try:
        columns = [tuple(c) if isinstance(c, (list, tuple)) else (c,) for c in dict(axes)[1]]
    except (TypeError, ValueError, KeyError):
        raise AnimreconError(f"{path}: {key} attribute non_index_axes does not list the columns") from None
    position = {c: i for i, c in enumerate(columns)}
    rows = table[()]
    values = np.full((len(rows), len(columns)), np.nan)
    for name in fields:
        if not name.startswith("values_block_"):
            continue
        declared = _text(table.attrs.get(f"{name}_dtype", "float64"))
        _numeric(path, f"{key} column block {name}", declared if declared in np.sctypeDict else object)
        _numeric(path, f"{key} column block {name}", table.dtype[name].base)
        labels = _labels(table.attrs.get(f"{name}_kind", b""), f"{path}: {key} attribute {name}_kind")
        block = np.asarray(rows[name], dtype=np.float64).reshape(len(rows), -1)
        if block.shape[1] != len(labels) or any(c not in position for c in labels):
            raise AnimreconError(f"{path}: {key} {name}: {block.shape[1]} columns but labels {labels[:3]}...")
        values[:, [position[c] for c in labels]] = block
    info = literal_pickle(bytes(g.attrs.get("info", b"N.")), f"{path}: {key} attribute info")
    names = info.get(1, {}).get("names") if isinstance(info, dict) and isinstance(info.get(1), dict) else None
    # the row labels: the index field, or (a MultiIndex, as DeepLabCut's labelled data has) the
    # text fields pandas writes one per level, joined as a path
    levels = [n for n in fields if not n.startswith("values_block_") and table.dtype[n].kind in "SU"]
    if levels:
        index = np.array(["/".join(_text(r[n]) for n in levels) for r in rows], dtype=object)
    else:
        index = np.asarray(rows["index"]) if "index" in fields else np.arange(len(rows))
    return Frame(columns, [str(n) for n in names] if isinstance(names, list) else [], values, index)


def _read_fixed(path: Path, key: str, g) -> Frame:
    import h5py

    def axis(prefix: str) -> tuple[list[tuple], list[str]]:
        if _text(g.attrs.get(f"{prefix}_variety", "regular")) == "multi":
            n = int(g.attrs.get(f"{prefix}_nlevels", 0))
            levels = [[_text(v) for v in g[f"{prefix}_level{i}"][()]] for i in range(n)]
            codes = [g[f"{prefix}_label{i}"][()] for i in range(n)]
            names = [_text(g[f"{prefix}_level{i}"].attrs.get("name", f"level{i}")) for i in range(n)]
            return [tuple(levels[i][c[j]] for i, c in enumerate(codes)) for j in range(len(codes[0]))], names
        return [(_text(v),) for v in g[prefix][()]], []

    columns, names = axis("axis0")
    position = {c: i for i, c in enumerate(columns)}
    blocks = []
    for b in range(int(g.attrs.get("nblocks", 0))):
        ds = g.get(f"block{b}_values")
        if not isinstance(ds, h5py.Dataset) or _text(ds.attrs.get("CLASS", "")) == "VLARRAY":
            raise AnimreconError(f"{path}: {key} block{b}_values holds pickled Python objects (an object column), "
                                 "which could run code; refusing to read it")
        _numeric(path, f"{key} block{b}_values", ds.dtype)
        labels, _ = axis(f"block{b}_items")
        blocks.append((labels, np.asarray(ds[()], dtype=np.float64)))
    T = blocks[0][1].shape[0] if blocks else 0
    values = np.full((T, len(columns)), np.nan)
    for labels, block in blocks:
        if block.shape != (T, len(labels)) or any(c not in position for c in labels):
            raise AnimreconError(f"{path}: {key}: a block of shape {block.shape} does not match its {len(labels)} labels")
        values[:, [position[c] for c in labels]] = block
    if "axis1" in g or "axis1_level0" in g:
        rows, _ = axis("axis1")
        index = np.array(["/".join(str(v) for v in r) for r in rows], dtype=object)
    else:
        index = np.arange(T)
    return Frame(columns, names, values, index)


def read_frame(path: Path, key: str | None = None) -> Frame:
    """The DataFrame stored under ``key`` (default: DeepLabCut's ``df_with_missing``, else the
    only pandas group) of a pandas HDF5 file, in either layout, without unpickling anything."""
    import h5py

    path = Path(path)
    try:
        with h5py.File(path, "r") as f:
            groups = [k for k in f if isinstance(f[k], h5py.Group) and "pandas_type" in f[k].attrs]
            if key is None:
                key = "df_with_missing" if "df_with_missing" in groups else (groups[0] if len(groups) == 1 else None)
            if key is None or key not in groups:
                raise AnimreconError(f"{path}: no pandas DataFrame {'named ' + repr(key) if key else ''} in the file "
                                     f"(groups: {', '.join(groups) or 'none'})")
            g = f[key]
            kind = _text(g.attrs["pandas_type"])
            if kind == "frame_table":
                return _read_table(path, key, g)
            if kind == "frame":
                return _read_fixed(path, key, g)
            raise AnimreconError(f"{path}: {key} is a pandas {kind!r}, expected a DataFrame (frame or frame_table)")
    except OSError as exc:
        raise AnimreconError(f"{path}: not a readable HDF5 file ({str(exc).splitlines()[0]})") from None
    except KeyError as exc:
        raise AnimreconError(f"{path}: incomplete pandas layout (no {exc})") from None
