"""Does the rescue_volume design metric hold at a finer step? (issue 22 §7)

The base robot of studies/design_craft.toml (CRAFT) with ``rescue_time`` in the kinds
(in-place times, ``rescue_within`` --within, default 0.5 s), evaluated by
:func:`cdpr_ws.design.evaluate_robot` at each --steps: ``rescue_volume`` with its error
bar [lo, hi] and the SFW's, so each finer value can be checked against the coarser
brackets.

    python3 studies/rescue_volume_steps.py [--steps 0.2,0.1,0.05] [--within 0.5]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from cdpr_ws.design import evaluate_robot, load_spec

SPEC = Path(__file__).resolve().parent / "design_craft.toml"


def run(steps: list[float], within: float) -> list[dict]:
    text = SPEC.read_text(encoding="utf-8")
    text = text.replace(
        'kinds = "all"', f'kinds = ["all", "rescue_time"]\nrescue_within = {within!r}'
    )
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for step in steps:
            path = Path(tmp) / f"spec_{step}.toml"
            path.write_text(text.replace("step = 0.1 ", f"step = {step!r} "), encoding="utf-8")
            spec = load_spec(path)
            t0 = time.process_time()
            row = evaluate_robot(spec, spec.base)
            cpu = time.process_time() - t0
            rows.append({"step": step, "cpu": cpu, **{k: row[k] for k in (
                "rescue_volume", "rescue_volume_err", "sfw", "sfw_err")}})  # fmt: skip
    return rows


def table(rows: list[dict], within: float) -> str:
    lines = [
        f"CRAFT (the base of studies/design_craft.toml), rescue_within = {within} s, in place:",
        "",
        "| step [m] | rescue_volume [m³] | bracket [m³] | SFW [m³] | CPU [s] |",
        "|---:|---:|---|---:|---:|",
    ]
    for r in rows:
        v, e = r["rescue_volume"], r["rescue_volume_err"]
        lines.append(
            f"| {r['step']:g} | {v:.3f} | [{v - e:.3f}, {v + e:.3f}] | "
            f"{r['sfw']:.3f} ± {r['sfw_err']:.3f} | {r['cpu']:.1f} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", default="0.2,0.1,0.05")
    parser.add_argument("--within", type=float, default=0.5)
    args = parser.parse_args(argv)
    try:
        steps = [float(s) for s in args.steps.split(",")]
    except ValueError:
        parser.error(f"--steps: expected comma-separated numbers [m], got {args.steps!r}")
    if any(not s > 0 for s in steps):
        parser.error(f"--steps: every step must be > 0 [m], got {args.steps!r}")
    print(table(run(steps, args.within), args.within))
    return 0


if __name__ == "__main__":
    sys.exit(main())
