"""The optimisation report's figures as a designer reads them (issue 23 §4): a legend on
every panel, one discrete colour per count of releasable cables with outside-SFW points
apart from 0 releasable, a zero bar that shows. The figures are caught as they are saved
and inspected, not their PNGs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cdpr_ws import design_report
from cdpr_ws.cli import main

from .design_helpers import write_spec

pytest.importorskip("matplotlib")
pytest.importorskip("optuna")


@pytest.fixture(scope="module")
def report(tmp_path_factory) -> tuple[dict, dict]:
    tmp = tmp_path_factory.mktemp("report")
    figures: dict = {}
    real = design_report.save_figure

    def capture(fig, path, **kw):
        figures[Path(path).name] = fig
        return real(fig, path, **kw)

    mp = pytest.MonkeyPatch()
    mp.setattr(design_report, "save_figure", capture)
    try:
        out = tmp / "o"
        args = ["design", "optimize", str(write_spec(tmp)), "--objective", "sfw"]
        args += ["--objective", "releasable_ge_6", "--budget", "6", "--out", str(out)]
        assert main([*args, "--workers", "1"]) == 0
    finally:
        mp.undo()
    return figures, json.loads((out / "report.json").read_text())


def test_every_panel_of_every_figure_has_a_legend(report) -> None:
    figures, _ = report
    assert {"volumes.png", "slices.png", "history.png", "pareto.png"} <= set(figures)
    panels = 0
    for name, fig in figures.items():
        for ax in fig.axes:
            if ax.get_label() == "<colorbar>":
                continue
            panels += 1
            assert ax.get_legend() is not None, (name, ax.get_title())
    assert panels >= 9  # 6 slices, volumes, 2 objectives' history, the Pareto pair


def test_the_release_map_has_a_discrete_colour_per_count_and_outside_apart(report) -> None:
    figures, data = report
    maps = [ax for ax in figures["slices.png"].axes if "releasable" in ax.get_title()]
    assert len(maps) == 2  # base and best
    for ax, name in zip(maps, ("base", "best"), strict=True):
        (image,) = ax.get_images()
        m = 8
        colours = [tuple(image.cmap(image.norm(k))) for k in range(-1, m + 1)]
        assert len(set(colours)) == m + 2  # -1 (outside), 0, 1, ..., 8: all different
        cats = np.asarray(image.get_array())
        want = data["slices"][name]["release_categories"]
        for k in range(-1, m + 1):  # the image draws the report's categories
            assert int(np.count_nonzero(cats == k)) == want[str(k)]
        labels = [t.get_text() for t in ax.get_legend().get_texts()]
        shown = [k for k in range(-1, m + 1) if want[str(k)]]
        assert len(labels) == len(shown)
        if want["-1"]:
            assert "outside SFW" in labels
        if want["0"]:
            assert "0 releasable" in labels


def test_a_zero_volume_is_marked_on_the_axis(report) -> None:
    figures, data = report
    (ax,) = figures["volumes.png"].axes
    zeros = sum(v == 0.0 for row in data["volumes"].values() for v in row.values())
    assert zeros >= 1  # the tiny space has empty sets (release-safe at 0.5 m)
    assert sum(t.get_text() == "0" for t in ax.texts) == zeros
