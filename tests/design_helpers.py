"""A small design space on CRAFT for the design tests (step 0.5 m: fast)."""

from __future__ import annotations

import math
from pathlib import Path

SPEC = """
[design]
name = "tiny"
base = "craft"

[grid]
step = {step}

[metrics]
releasable_at_least = [6]

[[parameters]]
name = "z_top"
target = "a"
cables = [1, 3, 5, 7]
axis = "z"
mode = "set"
lower = 1.8
upper = 2.78
levels = 2

[[parameters]]
name = "along_x"
target = "a"
cables = [1, 4, 5, 8]
signs = [1, 1, -1, -1]
axis = "x"
mode = "offset"
lower = 0.0
upper = 1.0
levels = 3

[[parameters]]
name = "mass"
target = "mass"
mode = "set"
lower = 4.0
upper = 14.0
levels = 2
{extra}
"""

FAILING = """
[[parameters]]
name = "t_max"
target = "t_max"
mode = "set"
lower = 1.0
upper = 100.0

[[parameters]]
name = "t_min"
target = "t_min"
mode = "set"
lower = 0.0
upper = 60.0
"""


def write_spec(folder: Path, extra: str = "", name: str = "design.toml", step: float = 0.5) -> Path:
    path = folder / name
    path.write_text(SPEC.replace("{extra}", extra).replace("{step}", repr(step)), encoding="utf-8")
    return path


def _same(v):
    return "nan" if isinstance(v, float) and math.isnan(v) else v


def table(rows: list[dict]) -> list[tuple]:
    """Rows without their timing (NaN made comparable), for comparisons between runs."""
    return [
        tuple(sorted((k, _same(v)) for k, v in r.items() if k not in ("eval_time", "eval_cpu")))
        for r in rows
    ]
