"""``[grid] adaptive``: a design evaluated by adaptive refinement of the spec's grid
gives the uniform grid's metrics (to the refinement's accuracy), with error bars."""

from __future__ import annotations

import pytest

from cdpr_ws.design import DesignFileError, evaluate_design, load_spec

from .design_helpers import write_spec


def _spec(tmp_path, grid_extra: str, name: str, step: float = 0.2):
    path = write_spec(tmp_path, name=name, step=step)
    text = path.read_text(encoding="utf-8").replace(
        f"step = {step!r}", f"step = {step!r}\n{grid_extra}"
    )
    path.write_text(text, encoding="utf-8")
    return load_spec(path)


def test_an_adaptive_design_row_matches_the_uniform_one(tmp_path) -> None:
    uniform = _spec(tmp_path, "", "uniform.toml")
    exact = _spec(tmp_path, "adaptive = 2\nadaptive_finest = 0", "exact.toml")
    banded = _spec(tmp_path, "adaptive = 2", "banded.toml")
    assert banded.adaptive is not None and banded.adaptive.finest == 1
    values = uniform.midpoint()
    u = evaluate_design(uniform, values)
    e = evaluate_design(exact, values)
    b = evaluate_design(banded, values)
    assert u["status"] == e["status"] == b["status"] == "ok"
    for col in ("sfw", "rsfw_1", "rsfw_5", "min_rsfw", "releasable_ge_6"):
        # finest 0 classifies every point of a mixed cell: the uniform grid's answer
        # except where a set's boundary slips between a uniform cell's corners
        assert e[col] == pytest.approx(u[col], rel=0.02, abs=2 * 0.2**3)
        assert b[col] == pytest.approx(u[col], rel=0.03, abs=3 * 0.2**3)
        assert b[col + "_err"] > 0.0
    assert sum(e[f"hist_{k}"] for k in range(9)) == pytest.approx(
        sum(u[f"hist_{k}"] for k in range(9)), rel=0.02
    )


def test_adaptive_spec_errors_name_the_field(tmp_path) -> None:
    with pytest.raises(DesignFileError, match=r"grid.adaptive'.*1\.\.10"):
        _spec(tmp_path, "adaptive = 0", "a.toml")
    with pytest.raises(DesignFileError, match=r"grid.adaptive_finest'"):
        _spec(tmp_path, "adaptive = 2\nadaptive_finest = 3", "b.toml")
    with pytest.raises(DesignFileError, match=r"grid.adaptive_band'.*needs"):
        _spec(tmp_path, "adaptive_band = 0.1", "c.toml")
    path = write_spec(tmp_path, name="d.toml", step=0.2)
    text = path.read_text(encoding="utf-8").replace("step = 0.2", "step = 0.2\nadaptive = 2")
    text = text.replace("[metrics]", '[metrics]\nkinds = ["sfw", "capacity"]')
    path.write_text(text, encoding="utf-8")
    with pytest.raises(DesignFileError, match=r"metrics.kinds'.*tension kinds only"):
        load_spec(path)
