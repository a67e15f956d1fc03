"""``animrecon inspect FILE``: what an artifact (.h5) or mesh/cloud (.ply) holds."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from animrecon.console import out as stdout
from animrecon.io.artifact import check_dims, file_attrs, list_datasets, load_dataset, open_h5
from animrecon.io.mesh import describe_ply
from animrecon.io.parts import provenance
from animrecon.io.schemas import SCHEMAS

SHOWN_ATTRS = ("schema", "schema_version", "animrecon_version", "created", "units", "stage_key")


def describe_h5(path: Path) -> dict:
    """Attributes, datasets (shape, dtype, dims, unit, value range) and axis sizes."""
    info: dict = {"path": str(path), "datasets": []}
    arrays = {}
    with open_h5(path) as f:
        attrs = file_attrs(f)
        info["attrs"] = {k: attrs[k] for k in SHOWN_ATTRS if k in attrs}
        info["config"] = str(attrs.get("config", ""))
        info["inputs"] = json.loads(attrs.get("inputs") or "{}")
        info["parts"] = provenance(attrs)
        if "frame_range" in attrs:
            info["frame_range"] = json.loads(attrs["frame_range"]) if isinstance(attrs["frame_range"], str) \
                else list(attrs["frame_range"])
        for name, ds in list_datasets(path, f):
            d = {"name": name, "shape": list(ds.shape), "dtype": str(ds.dtype),
                 "dims": json.loads(ds.attrs.get("dims", "[]")), "unit": ds.attrs.get("unit", "")}
            if ds.dtype.kind in "fiub" and ds.size:
                a = arrays[name] = load_dataset(path, name, ds)
                finite = np.isfinite(a) if a.dtype.kind == "f" else np.ones(a.shape, bool)
                d["nan"] = int(a.size - finite.sum())
                if finite.any():
                    d["min"], d["max"] = float(a[finite].min()), float(a[finite].max())
            else:
                arrays[name] = np.empty(ds.shape)  # shape only, for the dims check
            info["datasets"].append(d)
    schema = SCHEMAS.get(info["attrs"].get("schema", ""))
    info["known_schema"] = schema is not None
    if schema is not None:
        info["sizes"] = check_dims(schema, arrays, str(path))
        info["doc"] = schema.doc
    return info


def render(path: Path) -> None:
    """Print the description of ``path`` with rich."""
    from rich.markup import escape
    from rich.table import Table

    path = Path(path)
    if path.suffix.lower() == ".ply":
        info = describe_ply(path)
        stdout.print(f"[bold]{escape(str(path))}[/]: PLY ({escape(info['format'])})")
        for e in info["elements"]:
            stdout.print(escape(f"  {e['name']}: {e['count']}  [{', '.join(e['properties'])}]"))
        lo, hi = np.asarray(info["bounds"])
        stdout.print(escape(f"  bounds: {np.round(lo, 4).tolist()} .. {np.round(hi, 4).tolist()} "
                            f"(extent {np.round(hi - lo, 4).tolist()})"))
        if "watertight" in info:
            stdout.print(f"  watertight: {info['watertight']}, area: {info['area']:.5g}")
        return
    info = describe_h5(path)
    a = info["attrs"]
    title = f"{path}: {a.get('schema', 'no schema (not an animrecon artifact)')}"
    if "schema_version" in a:
        title += f" v{a['schema_version']}"
    stdout.print(f"[bold]{escape(title)}[/]")
    if info.get("doc"):
        stdout.print(escape(f"  {info['doc']}"))
    for k in SHOWN_ATTRS[2:]:
        if k in a:
            stdout.print(escape(f"  {k}: {a[k]}"))
    for role, rec in info["inputs"].items():
        stdout.print(escape(f"  input {role}: {rec.get('path')} (sha256 {rec.get('sha256', '')[:12]})"))
    if info.get("frame_range"):
        a, b = info["frame_range"]
        stdout.print(f"  a part: frames {a}:{b} (merge the parts with `animrecon merge`)")
    if info["parts"]:
        stdout.print(f"  merged from {len(info['parts'])} parts:")
        for q in info["parts"]:
            own = f"{q['owned'][0]}:{q['owned'][1]}" if q["owned"] else "none"
            stdout.print(escape(f"    {q['path']}: frames {q['frame_range'][0]}:{q['frame_range'][1]}, owns {own} "
                                f"(stage key {q['stage_key'][:12]}, {q['created']})"), highlight=False)
    if info.get("sizes"):
        stdout.print("  sizes: " + ", ".join(f"{k}={v}" for k, v in info["sizes"].items()))
    table = Table(show_edge=False)
    for col in ("dataset", "shape", "dims", "dtype", "unit", "range", "NaN"):
        table.add_column(col)
    for d in info["datasets"]:
        rng = f"{d['min']:.4g} .. {d['max']:.4g}" if "min" in d else ""
        table.add_row(*(escape(v) for v in (d["name"], "x".join(map(str, d["shape"])) or "scalar", " ".join(d["dims"]),
                                             d["dtype"], str(d["unit"]), rng, str(d.get("nan", "")))))
    stdout.print(table)
    if info["config"]:
        stdout.print("  config:")
        for line in info["config"].strip().splitlines():
            stdout.print(escape(f"    {line}"), highlight=False)
