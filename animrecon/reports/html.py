"""One self-contained HTML page over many project folders (``animrecon report``, and the end of
``batch``): a sortable table of each project's key figures, plots of those figures across
projects, each project's stage pictures, and the batch's folder x stage outcome. No network:
the CSS and the sorting script are inline, the plots embedded, the stage pictures linked
relative to the page (or embedded with ``embed``)."""

from __future__ import annotations

import base64
import html
import io
import json
import os
from pathlib import Path

import numpy as np


def _pairs(folder: Path) -> list[dict]:
    out = []
    for f in sorted((folder / "reports").glob("*metrics*.json")):
        try:
            out += json.loads(f.read_text()).get("pairs", [])
        except (OSError, ValueError, AttributeError):
            continue
    return out


def _leaf(d, *keys):
    for k in keys:
        if not isinstance(d, dict) or k not in d:
            return None
        d = d[k]
    return float(d) if isinstance(d, (int, float)) and not isinstance(d, bool) else None


def _find(d, name: str):
    """The first number stored under key ``name`` anywhere in ``d``."""
    if isinstance(d, dict):
        if name in d and isinstance(d[name], (int, float)) and not isinstance(d[name], bool):
            return float(d[name])
        for v in d.values():
            found = _find(v, name)
            if found is not None:
                return found
    if isinstance(d, list):
        for v in d:
            found = _find(v, name)
            if found is not None:
                return found
    return None


def key_figures(folder: Path) -> dict[str, float | None]:
    """A project's headline numbers, each None where the project has none."""
    pairs = _pairs(folder)

    def pick(test, *keys):
        vals = [_leaf(p, *keys) for p in pairs if test(Path(str(p.get("pred", ""))).name)]
        vals = [v for v in vals if v is not None]
        return vals[-1] if vals else None

    calib = {}
    try:
        calib = json.loads((folder / "reports" / "calibration.json").read_text())
    except (OSError, ValueError):
        pass
    medians = [c.get("median_px") for c in (calib.get("cameras") or {}).values() if isinstance(c, dict)]
    medians = [m for m in medians if isinstance(m, (int, float))]
    return {
        "reprojection px": float(np.median(medians)) if medians else None,
        "camera rotation error deg": pick(lambda n: True, "cameras", "mean_rotation_deg"),
        "points3d MPJPE": pick(lambda n: n.startswith("points3d"), "keypoints", "headline", "mpjpe"),
        "fit MPJPE": pick(lambda n: n.startswith("fit"), "keypoints", "headline", "mpjpe"),
        "mask IoU": pick(lambda n: True, "masks", "iou"),
        "measurement MAPE %": pick(lambda n: True, "measurements", "mape_mean"),
        "joint angle RMSE deg": _find([p for p in pairs if "track" in str(p.get("pred", ""))], "rmse_deg"),
    }


CSS = """body{font-family:system-ui,sans-serif;margin:24px;color:#222}table{border-collapse:collapse;margin:12px 0}
th,td{border:1px solid #ccc;padding:4px 8px;text-align:right;font-size:13px}th{background:#eee;cursor:pointer}
td:first-child,th:first-child{text-align:left}.failed{background:#fdd}.done{background:#dfd}.skipped{background:#eef}
img{max-width:420px;margin:4px;border:1px solid #ddd}details{margin:6px 0}summary{cursor:pointer;font-weight:600}"""
SORT = """document.querySelectorAll('table.sortable th').forEach((th,i)=>th.addEventListener('click',()=>{
const t=th.closest('table'),rows=[...t.tBodies[0].rows],up=th.dataset.up!=='1';th.dataset.up=up?'1':'0';
const v=r=>{const x=r.cells[i].dataset.v??r.cells[i].textContent;const n=parseFloat(x);return isNaN(n)?x:n};
rows.sort((a,b)=>{const p=v(a),q=v(b);return (p>q?1:p<q?-1:0)*(up?1:-1)});rows.forEach(r=>t.tBodies[0].appendChild(r))}));"""


def _plot(names: list[str], figures: list[dict], columns: list[str]) -> str:
    """Base64 PNG of each figure across projects (one panel per figure any project has)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = [c for c in columns if any(f[c] is not None for f in figures)]
    if not cols:
        return ""
    fig, axes = plt.subplots(1, len(cols), figsize=(3.2 * len(cols), 2.8 + 0.08 * len(names)), squeeze=False)
    for ax, c in zip(axes[0], cols):
        vals = [np.nan if f[c] is None else f[c] for f in figures]
        ax.barh(range(len(names)), vals, color="tab:blue")
        ax.set_yticks(range(len(names)), names, fontsize=7)
        ax.invert_yaxis()
        ax.set_title(c, fontsize=9)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode()


def _image(png: Path, page: Path, embed: bool) -> str:
    if embed:
        return f'<img alt="{html.escape(png.name)}" src="data:image/png;base64,{base64.b64encode(png.read_bytes()).decode()}">'
    rel = os.path.relpath(png.resolve(), page.parent.resolve())
    return f'<a href="{html.escape(str(rel))}"><img alt="{html.escape(png.name)}" src="{html.escape(str(rel))}"></a>'


def render(folders: list[Path], page: Path, batch: dict | None = None, embed: bool = False) -> str:
    """The page's HTML."""
    figures = [key_figures(f) for f in folders]
    columns = list(figures[0]) if figures else []
    names = [f.name for f in folders]
    e = html.escape
    rows = []
    for folder, fig in zip(folders, figures):
        cells = "".join(f'<td data-v="{"" if v is None else v}">{"-" if v is None else f"{v:.4g}"}</td>' for v in fig.values())
        rows.append(f'<tr><td><a href="#{e(folder.name)}">{e(str(folder))}</a></td>{cells}</tr>')
    parts = [f"<!doctype html><html><head><meta charset='utf-8'><title>animrecon report</title><style>{CSS}</style></head><body>",
             f"<h1>animrecon report: {len(folders)} projects</h1>",
             "<table class='sortable' id='projects'><thead><tr><th>project</th>" + "".join(f"<th>{e(c)}</th>" for c in columns)
             + "</tr></thead><tbody>" + "".join(rows) + "</tbody></table>",
             "<p>Click a heading to sort. MPJPE in each project's units; '-': the project has no such figure "
             "(no truth, or the stage did not run).</p>"]
    plot = _plot(names, figures, columns)
    if plot:
        parts.append(f"<h2>Across projects</h2><img style='max-width:100%' alt='figures' src='data:image/png;base64,{plot}'>")
    if batch:
        stages = batch.get("stages", [])
        body = []
        for res in batch.get("results", []):
            by = {r["stage"]: r for r in res["stages"]}
            body.append(f"<tr><td>{e(res['folder'])}</td>" + "".join(
                f"<td class='{e(by[s]['status'])}' title='{e(by[s].get('error', ''))}'>{e(by[s]['status'])}</td>" if s in by
                else "<td>-</td>" for s in stages) + "</tr>")
        parts.append("<h2>Batch</h2><table class='sortable'><thead><tr><th>folder</th>" + "".join(f"<th>{e(s)}</th>" for s in stages)
                     + "</tr></thead><tbody>" + "".join(body) + "</tbody></table>")
    parts.append("<h2>Projects</h2>")
    for folder in folders:
        pngs = sorted((folder / "reports").glob("*.png"))
        imgs = "".join(_image(p, page, embed) for p in pngs) or "<p>no pictures</p>"
        parts.append(f"<details id='{e(folder.name)}'><summary>{e(str(folder))} ({len(pngs)} pictures)</summary>{imgs}</details>")
    parts.append(f"<script>{SORT}</script></body></html>")
    return "\n".join(parts)


def write_report(folders: list[Path], page: Path, batch: dict | None = None, embed: bool = False) -> Path:
    from animrecon.io.artifact import atomic_path

    text = render(folders, page, batch, embed)
    with atomic_path(Path(page), defer=False) as tmp:
        tmp.write_text(text)
    return Path(page)
