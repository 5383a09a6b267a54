"""Rescue counts of `cdpr-ws simulate ... --out DIR` runs, before and after a change.

Reads the release.json (or crushing.json, ...) files that `cdpr-ws simulate --out`
writes, pairs them by label, and prints one Markdown table: per file, the number of
runs n and, counted over them, the hand force at most f_adm/2 within 0.5 s and within
1 s of the detection (and staying there: the simulator's time_to_half_f_adm), the hand
freed at the end of the run (final hand force < 1 N), the runs that released another
cable than the pressed one, and the largest hand force. Runs are paired by seed: the
files must hold the same seeds.

    python3 studies/rescue_compare.py before=out/a/release.json after=out/b/release.json
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from cdpr_ws.experiments import FREED_FORCE, released_another, rescue_counts

FREED = FREED_FORCE
"""A hand is free when its force is below this [N] (issue 22 §1; the experiments')."""


def _finite(x) -> bool:
    return x is not None and not (isinstance(x, float) and math.isnan(x))


def counts(data: dict) -> dict:
    """The rescue counts of one simulate JSON (its ``outcomes``): the wrong cable by
    :func:`cdpr_ws.experiments.released_another`; where the runs have the rescue
    figure's per-run times (a JSON of this version), its two timed counts by
    :func:`cdpr_ws.experiments.rescue_counts` (else None)."""
    runs = data["outcomes"]
    f_adm = float(data["f_adm"])
    half = [o["time_to_half_f_adm"] for o in runs]
    timed = all("time_to_free" in o for o in runs)
    rescue = rescue_counts(runs) if timed else None
    return {
        "n": len(runs),
        "seeds": sorted(int(o["seed"]) for o in runs),
        "half_0_5s": sum(1 for h in half if _finite(h) and h <= 0.5),
        "half_1s": sum(1 for h in half if _finite(h) and h <= 1.0),
        "freed_end": sum(1 for o in runs if o["final_hand_force"] < FREED),
        "wrong_cable": sum(released_another(o) for o in runs),
        "above_f_adm": sum(1 for o in runs if o["max_hand_force"] > f_adm),
        "max_force": max(o["max_hand_force"] for o in runs),
        "below_f_adm_0_5s": None if rescue is None else rescue["force_below_f_adm_0_5s"],
        "freed_3s": None if rescue is None else rescue["freed_3s"],
    }


def table(rows: list[tuple[str, dict]]) -> str:
    """The Markdown table of (label, :func:`counts`) rows."""
    head = (
        "| run | n | ≤ f_adm/2 within 0.5 s | within 1 s | freed at the end (< 1 N) "
        "| released another cable | hand force above f_adm (runs); max [N] "
        "| ≤ f_adm within 0.5 s | freed within 3 s |\n"
        "|---|---|---|---|---|---|---|---|---|\n"
    )

    def _opt(v) -> str:
        return "-" if v is None else str(v)

    body = "".join(
        f"| {label} | {c['n']} | {c['half_0_5s']} | {c['half_1s']} | {c['freed_end']} "
        f"| {c['wrong_cable']} | {c['above_f_adm']}; {c['max_force']:.1f} "
        f"| {_opt(c.get('below_f_adm_0_5s'))} | {_opt(c.get('freed_3s'))} |\n"
        for label, c in rows
    )
    return head + body


def main(argv: list[str] | None = None) -> int:
    """Print the table of the LABEL=FILE arguments; exit 2 on a bad file or other seeds."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", metavar="LABEL=FILE")
    args = parser.parse_args(argv)
    rows = []
    for text in args.runs:
        label, sep, path = text.partition("=")
        if not sep:
            parser.error(f"{text!r}: expected LABEL=FILE")
        try:
            data = json.loads(Path(path).read_text())
            rows.append((label, counts(data)))
        except (OSError, ValueError, KeyError) as e:
            parser.error(f"{path}: not a `cdpr-ws simulate --out` JSON ({e})")
    seeds = {tuple(c["seeds"]) for _, c in rows}
    if len(seeds) > 1:
        parser.error("the files hold different seeds: a before/after needs the same ones")
    sys.stdout.write(table(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
