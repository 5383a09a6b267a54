"""Cable isolation on the rescue campaign's pinches: which cable each rule names at the
first flag, and up to 50 ms later (issue 22 §2).

Pinch i (seed --seed + i) is drawn as studies/rescue_campaign.py draws it
(:func:`cdpr_ws.experiments.pinch_plan`: cable 1 + i mod 8, inside or outside RSFW_k,
an ``obstacle`` or a ``held`` hand, poses across the SFW). It runs on the realistic plant
(``--plant``) with the default controller and detector, reaction ``monitor`` (the
controller flags but does not react, so every rule sees the same run), until 0.1 s after
the first flag. At the first flag and every 10 ms for 50 ms after it, each rule of
``--rules`` (:data:`cdpr_ws.control.config.ISOLATION_RULES`) is applied to what a
controller has in that period (:func:`cdpr_ws.experiments.isolation_picks`); for the
default rule also its 8 misfits chi [N^2] at the first flag (``misfits``) and 50 ms
later (``misfits_50ms``; None past the run's end), from the same causal low-pass, and
the rank of the touched cable among those at the first flag (top-2, top-3). Left out,
by reason: no pose found, never flagged, flagged before the hand came. This is the fast
part of the rescue campaign (about 1.5 s of CPU per pinch against 24 s):
the isolation alone, without the reactions.

Each finished pinch is appended to ``runs.jsonl`` in --out at once (Ctrl-C keeps them;
the same command resumes). The report (``report.md``, ``summary.json``) is written at
the end, or alone with ``--report``. It has a section on how ambiguous the default
rule's pick is (:func:`ambiguity`): rho = chi_(2) / chi_(1), the second-smallest misfit
over the smallest, its quantiles for right and wrong picks, and per threshold R the
pinches with rho < R, the wrong and right picks among them, the wrong picks with
rho >= R and the ambiguous pinches whose touched cable is the runner-up; at the first
flag and at +50 ms (pinches recorded before the misfits were are left out of it, and
a resume does not re-run them). ``--docs`` writes it into docs/control.md between
its ``isolation-pinches`` markers::

    python3 studies/isolation_pinches.py --pinches 512 --jobs 2 --docs
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import rescue_campaign as rc  # the pinch i -> (cable, region, kind) of the campaign
import stop_campaign as sc  # the campaign helpers: resume, pool, markers

DOCS = ("docs/control.md", "isolation-pinches")
OFFSETS = 6  # the first flag and 10, 20, ..., 50 ms after it
STEP = 10  # periods between two picks (10 ms at 1 kHz)
AFTER = 0.1  # [s] the run goes on this long after the first flag

_CACHE: dict[str, Any] = {}


def _setup(plant_name: str, rules: tuple[str, ...]):
    """The campaign's robot and in-place bench (:func:`rescue_campaign._benches`), and a
    release controller per isolation rule."""
    key = f"{plant_name}:{','.join(rules)}"
    if key not in _CACHE:
        from cdpr_ws.control import Controller, ControllerConfig
        from cdpr_ws.experiments import RELEASE_POSE
        from cdpr_ws.trajectory import Hold

        robot, benches, _ = rc._benches(plant_name, ("release",))
        isos = {
            r: Controller(
                robot, Hold(RELEASE_POSE), ControllerConfig(reaction="release", isolation=r)
            )
            for r in rules
        }
        _CACHE[key] = (robot, benches["release"], isos)
    return _CACHE[key]


def _contact(bench, ctrl, plan: dict[str, Any]):
    """The pinch's contact and run length, as :func:`cdpr_ws.experiments.pinch_run`."""
    from cdpr_ws.experiments import PINCH_MOTION, PINCH_START, _depth_for_force
    from cdpr_ws.sim import Contact, HandAt, Ramp

    k = plan["cable"]
    if plan["kind"] == "obstacle":
        contact = Contact(k, plan["x"], HandAt(0.0, t0=plan["t_contact"]), mode="obstacle")
        return contact, PINCH_START + PINCH_MOTION + 1.0
    depth = 3.0 * _depth_for_force(bench, ctrl, k, plan["x"], 2.0 * bench.f_adm)
    ramp = Ramp(plan["speed"], depth, t0=plan["t_contact"])
    contact = Contact(k, plan["x"], ramp, mode="displacement")
    return contact, plan["t_contact"] + min(depth / plan["speed"], 3.0) + 0.5


class _AfterFlag:
    """``until`` of :func:`cdpr_ws.sim.simulate`: AFTER seconds after the first flag."""

    def __init__(self) -> None:
        self.t_flag = math.inf

    def __call__(self, t: float, status: Any, hand_force: np.ndarray) -> bool:
        if math.isinf(self.t_flag) and not math.isnan(status.t_col):
            self.t_flag = t
        return t > self.t_flag + AFTER


def _misfits(iso, res, rows: list[int]) -> list[np.ndarray | None]:
    """The default rule's 8 misfits chi [N^2] at each of ``rows`` (None past the run's
    end), from what a controller has in that period, as :func:`isolation_picks`: the
    low-pass of tau_m - tau_ff recomputed from the recorded samples up to the row."""
    gain = 1.0 - math.exp(-iso.config.dt / iso.config.isolation_time)
    if iso._isolation is None:
        iso._isolation = iso._make_isolation()
    from cdpr_ws.experiments import desired_acceleration

    want = {i for i in rows if i < res.t.size}
    found: dict[int, np.ndarray] = {}
    r = np.zeros(res.tau.shape[1])
    for i in range(max(want, default=-1) + 1):
        r += gain * (res.tau_measured[i] - res.tau_ff[i] - r)
        if i in want:
            acc = desired_acceleration(res.x_d, i, iso.config.dt)
            found[i] = iso._isolation(res.x_d[i], res.tau_ff[i] + r, res.q_measured[i],
                                      res.tau_measured[i], acc)  # fmt: skip
    return [found.get(i) for i in rows]


def pinch(robot, bench, isos: dict, seed: int, plan: dict[str, Any]) -> dict[str, Any]:
    """One pinch: the picks of every rule at the first flag and after it."""
    from cdpr_ws.experiments import _pinch_trajectory, isolation_picks
    from cdpr_ws.sim import simulate

    ctrl = bench.controller(_pinch_trajectory(plan), "monitor", ("iso",), cache=False)
    contact, duration = _contact(bench, ctrl, plan)
    until = _AfterFlag()
    res = simulate(robot, ctrl, duration, plant=bench.plant(ctrl.winch), contacts=[contact],
                   seed=seed, until=until)  # fmt: skip
    out: dict[str, Any] = {"seed": int(seed), **plan}
    if res.detection_time is None:
        return {**out, "excluded": "never flagged"}
    if res.detection_time < plan["t_contact"]:
        return {**out, "excluded": "flagged before the hand came"}
    i0 = int(np.searchsorted(res.t, res.detection_time - 1e-9))
    k = plan["cable"]
    out["force_at_flag"] = float(res.hand_force[i0, k - 1])
    out["picks"] = {
        name: isolation_picks(iso, res, i0, STEP, OFFSETS) for name, iso in isos.items()
    }
    default = next(iter(isos.values()))
    chi, chi50 = _misfits(default, res, [i0, i0 + (OFFSETS - 1) * STEP])
    order = np.argsort(chi)
    out["rank"] = int(np.flatnonzero(order == k - 1)[0]) + 1
    out["misfits"] = [float(v) for v in chi]
    out["misfits_50ms"] = None if chi50 is None else [float(v) for v in chi50]
    return out


def _work(task: tuple) -> tuple[tuple, dict]:
    from cdpr_ws.experiments import pinch_plan as draw

    _, plant_name, i, seed0, rules = task
    c0 = time.process_time()
    robot, bench, isos = _setup(plant_name, rules)
    p = rc.pinch_plan(i)
    plan = draw(robot, seed0 + i, cable=p["cable"], inside=p["inside"], kind=p["kind"])
    if plan is None:
        out: dict[str, Any] = {"seed": seed0 + i, **p, "excluded": "no pose found"}
    else:
        out = pinch(robot, bench, isos, seed0 + i, plan)
    out["task_cpu"] = time.process_time() - c0
    return task[:3], sc._jsonable(out)


# ----------------------------------------------------------------------------- report
def summarise(rows: list[dict], rules: tuple[str, ...]) -> dict[str, Any]:
    """Counts of right picks per rule and offset, per kind and region, the default
    rule's top-2 / top-3 and its confusion at the first flag; with n and exclusions."""
    kept = [r for r in rows if not r.get("excluded")]
    excluded: dict[str, int] = {}
    for r in rows:
        if r.get("excluded"):
            excluded[r["excluded"]] = excluded.get(r["excluded"], 0) + 1
    right = {
        name: [sum(r["picks"][name][j] == r["cable"] for r in kept) for j in range(OFFSETS)]
        for name in rules
    }
    groups: dict[str, dict[str, int]] = {}
    for r in kept:
        g = groups.setdefault(f"{r['kind']} {r['region']}", {"n": 0, **{n: 0 for n in rules}})
        g["n"] += 1
        for name in rules:
            g[name] += r["picks"][name][0] == r["cable"]
    conf = np.zeros((8, 8), dtype=int)
    for r in kept:
        conf[r["cable"] - 1, r["picks"][rules[0]][0] - 1] += 1
    forces = [r["force_at_flag"] for r in kept]
    return {
        "n": len(kept),
        "pinches": len(rows),
        "excluded": excluded,
        "rules": list(rules),
        "right": right,
        "groups": dict(sorted(groups.items())),
        "top2": sum(r["rank"] <= 2 for r in kept),
        "top3": sum(r["rank"] <= 3 for r in kept),
        "confusion": conf.tolist(),
        "force_at_flag_median": float(np.median(forces)) if forces else None,
        "ambiguity": [ambiguity(kept, key) for key in WHEN],
    }


THRESHOLDS = (1.05, 1.1, 1.2, 1.3, 1.5, 2.0, 3.0)  # R of the ambiguity table
QUANTILES = (0.0, 0.1, 0.25, 0.5, 0.75, 0.9, 1.0)
WHEN = {"misfits": "the first flag", "misfits_50ms": "+50 ms"}


def rho(chi: Any) -> float:
    """The ambiguity of a pick: the second-smallest misfit over the smallest (>= 1; inf
    when the smallest is 0)."""
    a, b = np.sort(np.asarray(chi, dtype=float))[:2]
    return float(b / a) if a > 0.0 else math.inf


def ambiguity(
    kept: list[dict], key: str = "misfits", thresholds: tuple[float, ...] = THRESHOLDS
) -> dict[str, Any]:
    """How ambiguous the default rule's pick is, from the misfits ``key`` of each kept
    pinch (pinches without them are counted in ``missing``): the pick is the smallest
    misfit, right when it is the touched cable's; rho = chi_(2) / chi_(1). The quantiles
    of rho for right and wrong picks, and per threshold R: the pinches with rho < R
    (ambiguous), the wrong picks among them, the right picks among them (the cost), the
    wrong picks with rho >= R (confidently wrong), and the ambiguous pinches whose
    touched cable has the second-smallest misfit (the runner-up). ``agree``: pinches
    whose recorded pick (``picks`` of the default rule at that time) is the smallest
    misfit, of ``checked``."""
    have = [r for r in kept if r.get(key) is not None]
    j = 0 if key == "misfits" else OFFSETS - 1
    rhos, wrong, second, partner = [], [], [], 0
    agree = checked = 0
    for r in have:
        chi = np.asarray(r[key], dtype=float)
        order = np.argsort(chi)
        k = r["cable"] - 1
        rhos.append(rho(chi))
        wrong.append(bool(order[0] != k))
        second.append(bool(order[1] == k))
        m = chi.size
        partner += bool(order[0] != k and order[0] == (k + m // 2) % m)
        picks = r.get("picks")
        if picks:
            checked += 1
            agree += int(next(iter(picks.values()))[j] == order[0] + 1)
    x, w, s2 = np.array(rhos), np.array(wrong, dtype=bool), np.array(second, dtype=bool)

    def q(v: np.ndarray) -> list[float] | None:
        return [float(np.quantile(v, p)) for p in QUANTILES] if v.size else None

    table = []
    for big_r in thresholds:
        amb = x < big_r
        table.append({
            "R": big_r,
            "ambiguous": int(amb.sum()),
            "wrong_ambiguous": int((amb & w).sum()),
            "right_ambiguous": int((amb & ~w).sum()),
            "wrong_confident": int((~amb & w).sum()),
            "runner_up_ambiguous": int((amb & s2).sum()),
        })  # fmt: skip
    return {
        "key": key,
        "n": len(have),
        "missing": len(kept) - len(have),
        "right": int((~w).sum()),
        "wrong": int(w.sum()),
        "wrong_partner": partner,
        "wrong_runner_up": int((w & s2).sum()),
        "quantiles": list(QUANTILES),
        "rho_right": q(x[~w]),
        "rho_wrong": q(x[w]),
        "table": table,
        "agree": agree,
        "checked": checked,
    }


def ambiguity_markdown(a: dict[str, Any]) -> str:
    """The ambiguity section of :func:`ambiguity` as markdown."""
    when, n = WHEN.get(a["key"], a["key"]), a["n"]
    if not n:
        return f"Ambiguity at {when}: no misfits recorded ({a['missing']} kept pinches).\n"
    miss = f" ({a['missing']} kept pinches without them left out)" if a["missing"] else ""
    lines = [
        f"Ambiguity of the default rule's pick at {when}, rho = chi_(2) / chi_(1) (second-"
        f"smallest misfit over the smallest), **n = {n}**{miss}: {a['right']} right, "
        f"{a['wrong']} wrong picks; of the wrong, the named cable is the length partner "
        f"(k +/- 4) in {_pct(a['wrong_partner'], a['wrong'])} and the touched cable the "
        f"runner-up in {_pct(a['wrong_runner_up'], a['wrong'])}. The recorded pick is the "
        f"smallest misfit in {a['agree']} of {a['checked']}.",
        "",
        "| rho of | n | " + " | ".join(f"q{100 * p:g}" for p in a["quantiles"]) + " |",
        "|---|---:|" + "---:|" * len(a["quantiles"]),
    ]
    for label, key, cnt in (("right picks", "rho_right", a["right"]),
                            ("wrong picks", "rho_wrong", a["wrong"])):  # fmt: skip
        vals = a[key] or [math.nan] * len(a["quantiles"])
        lines.append(f"| {label} | {cnt} | " + " | ".join(f"{v:.3g}" for v in vals) + " |")
    lines += [
        "",
        "| R | ambiguous (rho < R) of n | wrong of ambiguous | right called ambiguous "
        "of right | confidently wrong (rho >= R) of wrong | touched is runner-up of ambiguous |",
        "|---:|---|---|---|---|---|",
    ]
    for t in a["table"]:
        amb = t["ambiguous"]
        cells = (_pct(amb, n), _pct(t["wrong_ambiguous"], amb),
                 _pct(t["right_ambiguous"], a["right"]), _pct(t["wrong_confident"], a["wrong"]),
                 _pct(t["runner_up_ambiguous"], amb))  # fmt: skip
        lines.append(f"| {t['R']:g} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _pct(k: int, n: int) -> str:
    return f"{k} ({100.0 * k / n:.1f} %)" if n else "-"


def markdown(s: dict[str, Any], command: str) -> str:
    n, rules = s["n"], s["rules"]
    ex = ", ".join(f"{v} {k}" for k, v in s["excluded"].items()) or "none"
    lines = [
        f"`{command}`: {s['pinches']} pinches, **n = {n}** counted; left out: {ex}. "
        f"Median hand force at the first flag {s['force_at_flag_median']:.1f} N.",
        "",
        "| rule | right at the first flag | +10 ms | +20 ms | +30 ms | +40 ms | +50 ms |",
        "|---|---|---|---|---|---|---|",
    ]
    for name in rules:
        cells = [_pct(v, n) for v in s["right"][name]]
        lines.append(f"| `{name}` | " + " | ".join(cells) + " |")
    lines += [
        "",
        f"The default rule (`{rules[0]}`) at the first flag: the touched cable has the "
        f"smallest misfit in {_pct(s['right'][rules[0]][0], n)}, one of the two smallest in "
        f"{_pct(s['top2'], n)}, one of the three smallest in {_pct(s['top3'], n)}.",
        "",
        "| pinches | n | " + " | ".join(f"`{r}`" for r in rules) + " |",
        "|---|---:|" + "---|" * len(rules),
    ]
    for key, g in s["groups"].items():
        lines.append(
            f"| {key} | {g['n']} | " + " | ".join(_pct(g[r], g["n"]) for r in rules) + " |"
        )
    head = f"Confusion of `{rules[0]}` at the first flag (rows: touched cable, columns: named):"
    lines += ["", head, "", "| touched | " + " | ".join(str(j) for j in range(1, 9)) + " |",
              "|---|" + "---:|" * 8]  # fmt: skip
    for i, row in enumerate(s["confusion"]):
        lines.append(f"| {i + 1} | " + " | ".join(str(v) for v in row) + " |")
    for a in s.get("ambiguity", []):
        lines += ["", ambiguity_markdown(a).rstrip("\n")]
    return "\n".join(lines) + "\n"


def report(args: argparse.Namespace, out: Path) -> dict[str, Any]:
    rows = list(sc._load(out / "runs.jsonl").values())
    rules = tuple(args.rules.split(","))
    s = summarise(rows, rules)
    shown = [a for a in args.argv if a not in ("--report", "--docs")]
    cmd = "python3 studies/isolation_pinches.py " + " ".join(shown)
    text = markdown(s, cmd.strip())
    for name, body in (
        ("summary.json", json.dumps(sc._jsonable(s), indent=1)),
        ("report.md", text),
    ):
        tmp = out / (name + ".tmp")
        tmp.write_text(body)
        tmp.replace(out / name)
    print(text)
    if args.docs:
        sc._write_block(Path(DOCS[0]), DOCS[1], text)
    return s


def main(argv: list[str] | None = None) -> int:
    from cdpr_ws.control.config import ISOLATION_RULES

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pinches", type=int, default=512)
    parser.add_argument("--plant", default="realistic", choices=("realistic", "none"))
    parser.add_argument("--rules", default=",".join(ISOLATION_RULES),
                        help="isolation rules, the default first")  # fmt: skip
    parser.add_argument("--seed", type=int, default=6000)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--out", default="out/isolation_pinches")
    parser.add_argument("--report", action="store_true", help="only write the report")
    parser.add_argument("--docs", action="store_true", help="write the docs block")
    args = parser.parse_args(argv)
    bad = sorted(set(args.rules.split(",")) - set(ISOLATION_RULES))
    if bad:
        parser.error(f"--rules: unknown {', '.join(bad)} (known: {', '.join(ISOLATION_RULES)})")
    if args.pinches < 1 or args.jobs < 1:
        parser.error("--pinches and --jobs must be >= 1")
    args.argv = sys.argv[1:] if argv is None else list(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if not args.report:
        path = out / "runs.jsonl"
        done = sc._load(path)
        rules = tuple(args.rules.split(","))
        tasks = [("pinch", args.plant, i, args.seed, rules) for i in range(args.pinches)]
        todo = [t for t in tasks if tuple(t[:3]) not in done]
        print(f"{len(tasks)} pinches, {len(tasks) - len(todo)} done already, {len(todo)} to run")
        try:
            if todo:
                sc.run_pool(path, todo, _work, args.jobs, "pinch")
        except KeyboardInterrupt:
            return 130
    report(args, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
