"""Sobol sensitivity indices of a design sweep's metrics, with SALib.

A ``saltelli`` sweep (:func:`cdpr_ws.design.sample_designs`) evaluates N base samples
in blocks of d + 2 designs (A, the d designs AB_i that take parameter i from B, then B;
Saltelli 2010's scheme as SALib lays it out). :func:`sobol_indices` gives, for each
metric and parameter, the first-order index S1 (the share of the metric's variance that
the parameter explains alone) and the total index ST (its share with every interaction
it takes part in), each with a bootstrap confidence interval (SALib's
``sobol.analyze``, 95 % by default).

A block in which the metric is not a number (a failed design) is left out whole: the
estimators need every design of a block. Every index carries n, the base samples used,
and the blocks excluded. docs/design.md says how many base samples make the indices
meaningful.

    >>> from cdpr_ws.sensitivity import sobol_indices                # doctest: +SKIP
    >>> res = sobol_indices(spec, rows, ["sfw"])                     # doctest: +SKIP
    >>> res.rows[0]["S1"], res.rows[0]["S1_conf"]                    # doctest: +SKIP
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import io as cdpr_io
from .design import DesignSpec, csv_text
from .errors import InputError
from .extras import require

__all__ = [
    "SENSITIVITY_NAME",
    "Sensitivity",
    "default_metrics",
    "sobol_indices",
    "write_sensitivity",
]

SENSITIVITY_NAME = "sensitivity.csv"
CONF_LEVEL = 0.95
"""Confidence level of the bootstrap intervals [-]."""
RESAMPLES = 200
"""Bootstrap resamples of each interval."""
COLUMNS = [
    "metric",
    "parameter",
    "S1",
    "S1_conf",
    "ST",
    "ST_conf",
    "n",
    "excluded",
    "variance",
]


@dataclass(frozen=True)
class Sensitivity:
    """Sobol indices of some metrics.

    Attributes:
        rows: one dict per (metric, parameter): S1, S1_conf (half-width of the
            interval), ST, ST_conf, n (base samples used), excluded (blocks left out:
            a design failed or its metric is NaN), variance (the metric's sample
            variance; 0: the indices are NaN, nothing to share).
        n: base samples of the sweep. excluded: the most blocks left out for a metric.
        path: ``sensitivity.csv`` when written, else None.
    """

    rows: list[dict[str, Any]]
    n: int
    excluded: int
    path: Path | None = None

    def index(self, metric: str, parameter: str) -> dict[str, Any]:
        """The row of one metric and parameter."""
        for r in self.rows:
            if r["metric"] == metric and r["parameter"] == parameter:
                return r
        raise InputError(f"no sensitivity row for metric {metric!r}, parameter {parameter!r}")


def default_metrics(spec: DesignSpec) -> list[str]:
    """The volumes and margins of a sweep's rows (not the histogram, not the timings)."""
    cols = spec.columns()
    start = cols.index("eval_time") + 1
    return [c for c in cols[start:] if not c.startswith("hist_")]


def sobol_indices(
    spec: DesignSpec,
    rows: Sequence[dict[str, Any]],
    metrics: Sequence[str] | None = None,
    *,
    seed: int = 0,
    conf_level: float = CONF_LEVEL,
) -> Sensitivity:
    """First-order and total Sobol indices of ``metrics`` (default
    :func:`default_metrics`) over the rows of a ``saltelli`` sweep.

    Args:
        rows: the sweep's rows (any order; ``index`` gives each design's place).
        seed: the bootstrap's seed (the intervals are reproducible).

    Raises:
        InputError: the rows are not a whole saltelli sweep (an index missing, or not
            n (d + 2) of them), or a metric is not a column.
    """
    analyze = require("SALib.analyze.sobol", "Sobol indices", "design")
    d = len(spec.parameters)
    block = d + 2
    by_index = {int(r["index"]): r for r in rows}
    total = len(by_index)
    if total == 0 or total % block or set(by_index) != set(range(total)):
        raise InputError(
            f"Sobol indices need a whole saltelli sweep: n (d + 2) = n x {block} designs "
            f"with indices 0.., got {total} designs"
        )
    n = total // block
    metrics = list(metrics) if metrics is not None else default_metrics(spec)
    problem = {
        "num_vars": d,
        "names": list(spec.names),
        "bounds": [[p.lower, p.upper] for p in spec.parameters],
    }
    out: list[dict[str, Any]] = []
    worst = 0
    for metric in metrics:
        if metric not in by_index[0]:
            raise InputError(f"no metric {metric!r} in the sweep's columns")
        y = np.array(
            [
                float(by_index[i][metric]) if by_index[i].get("status") == "ok" else math.nan
                for i in range(total)
            ]
        ).reshape(n, block)
        whole = np.all(np.isfinite(y), axis=1)
        excluded = int(n - whole.sum())
        worst = max(worst, excluded)
        y = y[whole]
        var = float(np.var(y[:, [0, -1]])) if y.size else 0.0
        if y.shape[0] < 2 or var == 0.0:
            s1 = st = s1c = stc = np.full(d, math.nan)
        else:
            with warnings.catch_warnings(), np.errstate(divide="ignore", invalid="ignore"):
                warnings.simplefilter("ignore")
                res = analyze.analyze(
                    problem,
                    y.reshape(-1),
                    calc_second_order=False,
                    num_resamples=RESAMPLES,
                    conf_level=conf_level,
                    seed=seed,
                )
            s1, s1c, st, stc = res["S1"], res["S1_conf"], res["ST"], res["ST_conf"]
        for j, name in enumerate(spec.names):
            out.append(
                {
                    "metric": metric,
                    "parameter": name,
                    "S1": float(s1[j]),
                    "S1_conf": float(s1c[j]),
                    "ST": float(st[j]),
                    "ST_conf": float(stc[j]),
                    "n": int(y.shape[0]),
                    "excluded": excluded,
                    "variance": var,
                }
            )
    return Sensitivity(rows=out, n=n, excluded=worst)


def write_sensitivity(
    spec: DesignSpec,
    rows: Sequence[dict[str, Any]],
    out: str | Path,
    *,
    metrics: Sequence[str] | None = None,
) -> Sensitivity:
    """:func:`sobol_indices` into ``out/sensitivity.csv`` (atomically); its bar plot is
    :func:`cdpr_ws.design_report.plot_sensitivity`."""
    sens = sobol_indices(spec, rows, metrics)
    path = Path(out) / SENSITIVITY_NAME
    cdpr_io.write_text(path, csv_text(COLUMNS, sens.rows))
    return Sensitivity(rows=sens.rows, n=sens.n, excluded=sens.excluded, path=path)
