"""cdpr_ws.palette: one cable palette and one lambda-space view box for the matplotlib
plots and the viewer."""

from __future__ import annotations

import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from cdpr_ws import palette


def _poly(vertices, lam):
    return SimpleNamespace(vertices=np.asarray(vertices, dtype=float), lam=np.asarray(lam))


def test_import_pulls_no_plotting_library():
    code = (
        "import sys, cdpr_ws.palette, cdpr_ws.plotting; "
        "print(sorted(m for m in ('matplotlib', 'plotly', 'viser') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_cable_palette():
    assert palette.cable_color(1) == "#d62728"  # cable 1 red, as in the paper's Fig. 24
    colours = [palette.cable_color(i) for i in range(1, 13)]
    assert len(set(colours)) == 12
    assert palette.cable_color(13) == palette.cable_color(1)
    for c in colours:
        assert palette.hex_color(palette.rgb(c)) == c
    assert palette.rgb("#ff8000") == (255, 128, 0)
    assert palette.hex_color((255, 128, 0)) == "#ff8000"
    assert palette.rgba("#2ca02c", 0.45) == "rgba(44, 160, 44, 0.45)"
    with pytest.raises(ValueError):
        palette.rgb("red")


def test_view_box_by_hand():
    # points: origin, vertices (10, 0) (20, 0) (20, 10), lam (15, 5)
    # -> extent x 0..20, y 0..10, centre (10, 5), half extent 10, padded 10 * 1.5 = 15
    p = _poly([[10, 0], [20, 0], [20, 10]], [15, 5])
    assert palette.polygon_view(p) == pytest.approx((-5, 25, -10, 20))
    assert palette.polygon_view([p], pad=0.0) == pytest.approx((0, 20, -5, 15))
    # an extra point and a second polygon widen it; a NaN lambda* is ignored
    q = _poly(np.zeros((0, 2)), [np.nan, np.nan])
    box = palette.polygon_view([p, q], extra=np.array([[-20.0, 0.0]]), pad=0.0)
    assert box == pytest.approx((-20, 20, -15, 25))
    # tiny: the minimum half side
    assert palette.polygon_view(_poly([[0.1, 0.1]], [0.1, 0.1])) == pytest.approx(
        (0.05 - 2, 0.05 + 2, 0.05 - 2, 0.05 + 2)
    )


@given(
    st.lists(
        st.tuples(st.floats(-1e4, 1e4), st.floats(-1e4, 1e4)),
        min_size=1,
        max_size=8,
    ),
    st.floats(0.0, 1.0),
)
def test_view_box_is_square_and_holds_every_point(points, pad):
    v = np.array(points)
    x0, x1, y0, y1 = palette.polygon_view(_poly(v, v.mean(axis=0)), pad=pad)
    assert x1 - x0 == pytest.approx(y1 - y0)
    assert x1 - x0 >= 4.0 - 1e-9
    tol = 1e-9 * (1 + np.abs(v).max())
    for px, py in [*points, (0.0, 0.0)]:
        assert x0 - tol <= px <= x1 + tol and y0 - tol <= py <= y1 + tol


def test_plots_and_viewer_draw_each_cable_in_the_same_colour(craft):
    pytest.importorskip("plotly")
    pytest.importorskip("matplotlib")
    from matplotlib.colors import to_hex

    from cdpr_ws.plotting import plot_polygon
    from cdpr_ws.polygon import feasibility_polygon
    from cdpr_ws_viz.figures import polygon_figure

    poly = feasibility_polygon(craft, np.array([2.5, 3.0, 0.5, 0.0, 0.0, 0.0]))
    assert poly.found and poly.dimension == 2
    box = palette.polygon_view(poly)
    ax = plot_polygon(poly, view=box)
    mpl = {ln.get_label(): to_hex(ln.get_color()) for ln in ax.get_lines()}
    fig = polygon_figure(poly, box)
    web = {tr.name: tr.line.color for tr in fig.data if tr.name.startswith("cable")}
    assert web, "no cable lines in the viewer's figure"
    for name, colour in web.items():
        cable = int(name.split()[1])
        assert colour == palette.cable_color(cable)
        if name.endswith("max"):
            assert mpl[f"cable {cable}"] == colour
    assert ax.get_xlim() == pytest.approx(box[:2])
