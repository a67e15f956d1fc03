"""evaluate's report: the summary table's rows, and the measurement errors against the truth."""

from __future__ import annotations

import math
from pathlib import Path


def mape_png(path: Path, result: dict, units: str) -> None:
    from animrecon.plots import _pyplot, _save

    per = result["per_measurement"]
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 0.45 * len(per) + 1.5))
    names = list(per)
    vals = [per[n]["mape"] for n in names]
    ax.barh(names, vals, color=["tab:red" if v > 3 else "tab:blue" for v in vals])
    for i, n in enumerate(names):
        ax.text(vals[i], i, f" {vals[i]:.2f}% (MAE {per[n]['mae']:.3g} {units})", va="center", fontsize=8)
    ax.axvline(3, color="grey", ls="--", lw=0.8)
    ax.invert_yaxis()
    ax.set_xlabel("MAPE (%)")
    ax.set_xlim(0, max(max(vals) * 1.6, 4))
    _save(fig, path, f"measurements vs truth: {len(result['subjects'])} subjects, mean MAPE "
                     f"{result['mape_mean']:.2f}%")


def _fmt(x: float) -> str:
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.4g}"


def summary_rows(result: dict) -> list[tuple[str, str, str]]:
    """(metric, value, unit) rows for the printed table."""
    u = result.get("units") or ""
    rows = []
    if "keypoints" in result:
        k = result["keypoints"]
        pck = f"3D-PCK @ {k['pck']['threshold']:g} {u}"
        raw = "raw world frame" + (": arbitrary, cameras from keypoints" if k.get("world") == "keypoints" else "")
        seq = [("MPJPE (one similarity for the sequence)", _fmt(k["sequence_aligned"]["mpjpe"]), u),
               (f"{pck} (one similarity for the sequence)", _fmt(100 * k["sequence_aligned"]["pck"]), "%")]
        unaligned = [(f"MPJPE ({raw})", _fmt(k["mpjpe"]), u), (f"{pck} ({raw})", _fmt(100 * k["pck"]["value"]), "%")]
        first, then = (seq, unaligned) if k.get("world") == "keypoints" else (unaligned, seq)
        rows += first + then + [("PA-MPJPE (a similarity per frame)", _fmt(k["pa_mpjpe"]), u),
                                ("keypoints matched", str(k["keypoints_matched"]), "")]
    if "joint_angles" in result:
        a = result["joint_angles"]
        rows.append(("joint-angle Pearson r (mean)", _fmt(a["pearson_mean"]), ""))
        for m, v in a.get("violation_rate", {}).items():
            rows.append((f"joint-limit violations > {m}", _fmt(100 * v["mean"]), "% of joint-frames"))
        if "bilateral" in a:
            rows += [("bilateral length discrepancy", _fmt(a["bilateral"]["abs"]), u),
                     ("bilateral length discrepancy (rel.)", _fmt(100 * a["bilateral"]["rel"]), "%")]
    if "masks" in result:
        rows.append(("multi-view mask IoU", _fmt(result["masks"]["iou"]), ""))
        for part in ("held_out", "fitted"):
            if result["masks"].get(part, {}).get("frames"):
                rows.append((f"  {part.replace('_', '-')} frames ({result['masks'][part]['frames']})",
                             _fmt(result["masks"][part]["iou"]), ""))
    if "frames" in result:
        fr = result["frames"]
        rows.append(("PSNR / SSIM (rendered against recorded frames)", f"{_fmt(fr['psnr'])} / {_fmt(fr['ssim'])}",
                     "dB / "))
        for part in ("held_out", "fitted"):
            if fr.get(part, {}).get("frames"):
                rows.append((f"  {part.replace('_', '-')} frames ({fr[part]['frames']})",
                             f"{_fmt(fr[part]['psnr'])} / {_fmt(fr[part]['ssim'])}", "dB / "))
    if "joint_angles" in result and "joints" in result["joint_angles"]:
        jt = result["joint_angles"]["joints"]
        rows += [("template joints MPJPE (one similarity for the sequence)", _fmt(jt["mpjpe_sequence_aligned"]), u),
                 ("joint acceleration error (jitter)", _fmt(jt["acceleration_error"]), f"{u} / frame^2")]
    if "measurements" in result:
        m = result["measurements"]
        for name, v in m["per_measurement"].items():
            rows.append((f"{name}: MAE / MAPE", f"{_fmt(v['mae'])} / {_fmt(v['mape'])}", f"{u} / %"))
        rows += [("measurements: mean MAPE", _fmt(m["mape_mean"]), "%"), ("subjects", str(len(m["subjects"])), "")]
    if "track" in result:
        k = result["track"]
        rows += [("tracked coordinates compared", str(k["coordinates"]), ""),
                 ("joint-angle RMSE (mean / median)", f"{_fmt(k['rmse_deg_mean'])} / {_fmt(k['rmse_deg_median'])}", "deg"),
                 (f"Pearson r (mean over {k['moving']} moving angles)", _fmt(k["pearson_mean_moving"]), "")]
    if "leave_one_camera_out" in result:
        lo = result["leave_one_camera_out"]
        for name, label in (("dlt", "plain DLT"), ("bpst", "BPST")):
            rows.append((f"leave-one-camera-out, {label}: median / 90%",
                         f"{_fmt(lo[name]['median_px'])} / {_fmt(lo[name]['p90_px'])}", "px"))
    if "cameras" in result:
        c = result["cameras"]
        rows += [("camera rotation error (mean)", _fmt(c["mean_rotation_deg"]), "deg"),
                 ("camera centre error (mean)", _fmt(c["mean_center_error"]), u),
                 ("reprojection error (mean)", _fmt(c["mean_reprojection_px"]), "px")]
    return rows
