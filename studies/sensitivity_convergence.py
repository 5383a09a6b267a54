"""How many designs make Sobol indices meaningful: SALib's estimates on Ishigami's
function (indices known in closed form) against the number of base samples N of a
``saltelli`` sweep (N (d + 2) designs), through the same code as a design sweep
(``sample_designs(spec, "saltelli")`` and ``cdpr_ws.sensitivity.sobol_indices``).

For each N and each of ``--repeats`` seeds it records the largest error of S1 and ST
over the three parameters, the mean half-width of the 95 % intervals, and how often
the interval holds the true value. Prints a Markdown table (docs/design.md) and writes
``--out`` (default ``out/sensitivity_convergence.json``). Usage::

    python3 studies/sensitivity_convergence.py [--repeats 10] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
from pathlib import Path

import numpy as np

from cdpr_ws.design import load_spec, sample_designs
from cdpr_ws.sensitivity import sobol_indices

SPEC = """
[design]
name = "ishigami"
base = "craft"
[grid]
step = 0.5
""" + "".join(
    f"""
[[parameters]]
name = "x{i}"
target = "com"
axis = "{ax}"
lower = {-math.pi!r}
upper = {math.pi!r}
"""
    for i, ax in ((1, "x"), (2, "y"), (3, "z"))
)

A, B = 7.0, 0.1


def truth() -> tuple[np.ndarray, np.ndarray]:
    """Ishigami's S1 and ST (Sobol' & Levitan 1999)."""
    v1 = 0.5 * (1 + B * math.pi**4 / 5) ** 2
    v2 = A**2 / 8
    v13 = B**2 * math.pi**8 * (1 / 18 - 1 / 50)
    var = v1 + v2 + v13
    return np.array([v1, v2, 0.0]) / var, np.array([v1 + v13, v2, v13]) / var


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--out", default="out/sensitivity_convergence.json")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "ishigami.toml"
        path.write_text(SPEC, encoding="utf-8")
        spec = load_spec(path)
    s1, st = truth()
    rows = []
    for n in (32, 64, 128, 256, 512, 1024, 2048, 4096):
        err1, errt, half, held, total = [], [], [], 0, 0
        for seed in range(args.repeats):
            designs = sample_designs(spec, "saltelli", n, seed=seed)
            table = []
            for i, v in enumerate(designs):
                x1, x2, x3 = v["x1"], v["x2"], v["x3"]
                y = math.sin(x1) + A * math.sin(x2) ** 2 + B * x3**4 * math.sin(x1)
                table.append({"index": i, "status": "ok", "y": y})
            res = sobol_indices(spec, table, ["y"], seed=seed)
            got = [res.index("y", f"x{j}") for j in (1, 2, 3)]
            e1 = [abs(g["S1"] - s) for g, s in zip(got, s1, strict=True)]
            et = [abs(g["ST"] - s) for g, s in zip(got, st, strict=True)]
            err1.append(max(e1))
            errt.append(max(et))
            half.append(np.mean([g["S1_conf"] for g in got] + [g["ST_conf"] for g in got]))
            for g, a, b in zip(got, s1, st, strict=True):
                held += int(abs(g["S1"] - a) <= g["S1_conf"])
                held += int(abs(g["ST"] - b) <= g["ST_conf"])
                total += 2
        rows.append(
            {
                "N": n,
                "designs": n * 5,
                "repeats": args.repeats,
                "max_err_S1": float(np.median(err1)),
                "max_err_ST": float(np.median(errt)),
                "half_width": float(np.median(half)),
                "covered": held / total,
            }
        )
    print(
        "| N (base samples) | designs (d = 3) | max error S1 | max error ST "
        "| 95 % half-width | intervals holding the truth |"
    )
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['N']} | {r['designs']} | {r['max_err_S1']:.3f} | {r['max_err_ST']:.3f} | "
            f"{r['half_width']:.3f} | {100 * r['covered']:.0f} % |"
        )
    print(f"(medians over {args.repeats} seeds; 6 intervals per seed)")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"s1": s1.tolist(), "st": st.tolist(), "rows": rows}, indent=2))


if __name__ == "__main__":
    main()
