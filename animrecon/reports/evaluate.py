"""evaluate's pictures: the measurement errors against the truth."""

from __future__ import annotations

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
