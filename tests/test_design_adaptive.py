"""``[grid] adaptive``: a design evaluated by adaptive refinement of the spec's grid
gives the uniform grid's metrics (to the refinement's accuracy), with error bars."""

from __future__ import annotations

import numpy as np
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


@pytest.mark.parametrize("extra", ["adaptive = 2", "adaptive = 3\nadaptive_finest = 2"])
def test_the_packed_metrics_equal_those_of_the_masks(tmp_path, extra) -> None:
    # the metrics of a refinement from its packed codes (table look-ups, no mask built)
    # against the same metrics from its masks, every one built, and the release count
    # summed from them (the path of a uniform grid): equal to the last bit, on designs
    # of a Sobol sample, with the compiled histograms and with numpy
    from dataclasses import replace

    from cdpr_ws import workspace
    from cdpr_ws.design import _metrics, _packed_metrics, _refined, sample_designs
    from cdpr_ws.model import use_parametric_model

    spec = _spec(tmp_path, extra, "packed.toml", step=0.1)
    for values in [spec.midpoint(), *sample_designs(spec, "sobol", 3, seed=5)]:
        robot = spec.robot(values)
        use_parametric_model(robot)
        res = _refined(spec, robot, True)
        assert _packed_metrics(spec, res) is not None and res.releasable is None
        count = sum(res.masks[f"rsfw_{k}"].astype(np.uint8) for k in range(1, robot.m + 1))
        plain = replace(res, masks={k: res.masks[k].copy() for k in res.masks}, releasable=count)
        assert _packed_metrics(spec, plain) is None
        ref = _metrics(spec, plain)
        assert _metrics(spec, res) == ref
        try:
            workspace.CODE_HIST_KERNEL = False
            assert _metrics(spec, res) == ref
        finally:
            workspace.CODE_HIST_KERNEL = True
        assert ref["sfw"] > 0 and sum(ref[f"hist_{k}"] for k in range(robot.m + 1)) > 0
