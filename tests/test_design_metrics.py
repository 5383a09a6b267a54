"""Design metrics and samplers where they bind (issue 24 section 7): a
``releasable_ge_r`` whose bins hold points, a ``min_distance`` constraint that some
designs break, and Sobol / Latin-hypercube samples that cover each parameter's range.
References: ``compute_workspace`` on the design's own robot (its fixed model, not the
parametric one a sweep evaluates) and the samplers' stratification, counted here."""

from __future__ import annotations

import numpy as np
import pytest

from cdpr_ws.design import evaluate_design, load_spec, sample_designs
from cdpr_ws.workspace import compute_workspace

from .design_helpers import SPEC, write_spec

MIN_DISTANCE = """
[[constraints]]
kind = "min_distance"
points = "a"
cables = [1, 2]
distance = 1.0
"""


def test_releasable_at_least_r_counts_the_points_of_its_bins(tmp_path):
    path = tmp_path / "design.toml"
    path.write_text(
        SPEC.replace("releasable_at_least = [6]", "releasable_at_least = [1, 3, 5, 7]")
        .replace("{extra}", "")
        .replace("{step}", "0.5")
    )
    spec = load_spec(path)
    values = {"z_top": 2.78, "along_x": 0.0, "mass": 10.0}
    row = evaluate_design(spec, values)
    assert row["status"] == "ok", row["error"]
    res = compute_workspace(spec.robot(values), spec.grid)
    counts = res.releasable.reshape(-1)[res.mask("sfw").reshape(-1)]
    cell = spec.grid.cell_volume
    strict = 0
    for r in (1, 3, 5, 7):
        want = int(np.count_nonzero(counts >= r))
        assert row[f"releasable_ge_{r}"] == pytest.approx(want * cell, abs=1e-12), r
        strict += 0 < want < counts.size  # the bins hold some SFW points, not all
    assert strict >= 2  # so a metric that ignored r, or counted nothing, fails


def test_min_distance_is_broken_by_some_designs_and_filters_them(tmp_path):
    free = load_spec(write_spec(tmp_path, name="free.toml"))
    kept = load_spec(write_spec(tmp_path, extra=MIN_DISTANCE, name="kept.toml"))

    def distance(spec, v):
        a = spec.robot(v).a
        return float(np.linalg.norm(a[0] - a[1]))

    pool = sample_designs(free, "sobol", 256, seed=1)
    d = np.array([distance(free, v) for v in pool])
    broken = int(np.count_nonzero(d < 1.0))
    assert 0.1 * len(pool) < broken < 0.9 * len(pool)  # the constraint binds
    out = sample_designs(kept, "sobol", 16, seed=1)
    assert len(out) == 16 and all(distance(kept, v) >= 1.0 - 1e-12 for v in out)
    # exactly the unconstrained stream with the breaking designs taken out
    assert out == [v for v, dist in zip(pool, d, strict=True) if dist >= 1.0][:16]


@pytest.mark.parametrize("method", ["sobol", "lhs"])
def test_samples_cover_each_parameter_range_one_per_stratum(tmp_path, method):
    spec = load_spec(write_spec(tmp_path))
    n = 64
    designs = sample_designs(spec, method, n, seed=4)
    assert len(designs) == n
    for p in spec.parameters:
        v = np.array([d[p.name] for d in designs])
        assert np.all((v >= p.lower) & (v <= p.upper)), p.name
        # each of n equal slices of [lower, upper] holds exactly one design (a Latin
        # hypercube by construction; a scrambled Sobol net of 2^6 points as well)
        strata = np.floor((v - p.lower) / (p.upper - p.lower) * n).astype(int)
        np.testing.assert_array_equal(np.sort(strata), np.arange(n), err_msg=p.name)
