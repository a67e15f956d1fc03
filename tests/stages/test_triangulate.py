"""reports/triangulation.png: each keypoint's x, y and z traces share its colour."""

import numpy as np

import animrecon.plots as plots
from animrecon.reports.triangulate import report_png


def test_the_traces_of_one_keypoint_share_its_colour(tmp_path, monkeypatch):
    figures = []
    save = plots._save
    monkeypatch.setattr(plots, "_save", lambda fig, path, title="": (figures.append(fig), save(fig, path, title))[1])
    rng = np.random.default_rng(0)
    points = np.cumsum(rng.normal(size=(30, 6, 3)), axis=0)
    report_png(tmp_path / "t.png", points, rng.random((90, 6)), [f"kp{i}" for i in range(6)], "mm")
    assert (tmp_path / "t.png").stat().st_size > 0
    lines = figures[0].axes[1].get_lines()
    assert len(lines) == 12  # the four fastest keypoints, x, y, z each
    colours = [tuple(line.get_color()) if not isinstance(line.get_color(), str) else line.get_color() for line in lines]
    for i in range(4):
        assert len(set(colours[3 * i: 3 * i + 3])) == 1, colours
    assert len(set(colours[::3])) == 4
    labels = [t.get_text() for t in figures[0].axes[1].get_legend().get_texts()]
    assert len(labels) == 4 and all(lab.startswith("kp") for lab in labels)
