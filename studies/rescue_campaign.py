"""The rescue campaign: dangerous pinches freed by each reaction (issue 22 §1, §2).

Pinch i (seed --seed + i) is on cable 1 + i mod 8, at a contact pose inside RSFW_k for
(i div 8) even and outside it for odd, and is an ``obstacle`` pinch (a hand against an
obstacle in the moving cable's path, the crushing experiment's contact) for (i div 16)
even, a ``held`` hand (the release experiment's: the hand presses the cable and stays)
for odd; the pose is drawn across the SFW (:func:`cdpr_ws.experiments.pinch_plan`), the
contact fraction over the cable's reachable band. On the realistic plant
(``--mismatch realistic``), each pinch runs under the reactions ``stop``, ``release``
(in place) and ``retreat`` (release with retreat), and once without reaction
(:func:`cdpr_ws.experiments.pinch_run`). The report counts the rescue figure
(:func:`cdpr_ws.experiments.rescue_counts`) per reaction, per cable and per region, over
the dangerous pinches (the hand force passes f_adm without reaction), and the isolation's
confusion table (touched x picked at the first flag, and right 50 ms later), each with
its n and the pinches left out, by reason.

Each finished pinch is appended to ``runs.jsonl`` in --out at once: an interrupted
campaign (Ctrl-C) keeps every finished pinch and the same command resumes it. The
report (``report.md``, ``summary.json``) is written at the end, or alone with
``--report``; ``--docs`` also writes it into docs/release.md (between its
``rescue-campaign`` markers). ``--controller KEY=VALUE`` sets a ControllerConfig field
of every reaction run (an ablation), ``--only I,J`` runs a subset of the pinches.
Structure and helpers: studies/stop_campaign.py. The one command::

    python3 studies/rescue_campaign.py --pinches 1024 --jobs 2 --docs
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
import stop_campaign as sc  # the campaign helpers: resume, markers, report

from cdpr_ws.io import atomic_open

REACTIONS = ("stop", "release", "retreat")
DOCS = ("docs/release.md", "rescue-campaign")
COUNTS = ("force_below_f_adm_0_5s", "freed_3s", "wrong_cable", "left_sfw", "over_t_max_by_reaction")
HEAD = ("≤ f_adm within 0.5 s", "freed within 3 s", "another cable released", "left the SFW",
        "over t_max by the reaction")  # fmt: skip


def pinch_plan(i: int) -> dict[str, Any]:
    """Cable 1..8, region and kind of pinch i."""
    return {
        "cable": 1 + i % 8,
        "inside": (i // 8) % 2 == 0,
        "kind": ("obstacle", "held")[(i // 16) % 2],
    }


# ---------------------------------------------------------------------------- workers
_CACHE: dict[str, Any] = {}


def _benches(plant_name: str, reactions: tuple[str, ...], overrides: tuple = ()):
    key = f"{plant_name}:{','.join(reactions)}:{overrides!r}"
    if key not in _CACHE:
        from cdpr_ws.control import Controller, ControllerConfig
        from cdpr_ws.experiments import RELEASE_POSE, Bench, BenchConfig
        from cdpr_ws.robot import load_robot
        from cdpr_ws.sim import PlantConfig, mismatch_preset
        from cdpr_ws.trajectory import Hold

        robot = load_robot("craft")
        plant = replace(PlantConfig(), **mismatch_preset(plant_name))
        extra = dict(overrides) or None  # --controller KEY=VALUE (an ablation)
        in_place = Bench(robot, BenchConfig(plant=plant, controller=extra))
        retreat = Bench(robot, BenchConfig(plant=plant, retreat=True, controller=extra))
        benches = {r: retreat if r == "retreat" else in_place for r in reactions}
        # the isolation rule of a release controller (the default)
        iso = Controller(robot, Hold(RELEASE_POSE), ControllerConfig(reaction="release"))
        _CACHE[key] = (robot, benches, iso)
    return _CACHE[key]


def _work(task: tuple) -> tuple[tuple, dict]:
    from cdpr_ws.experiments import pinch_plan as draw
    from cdpr_ws.experiments import pinch_run

    _, plant_name, i, seed0, reactions, overrides = task
    t0, c0 = time.perf_counter(), time.process_time()
    robot, benches, iso = _benches(plant_name, reactions, overrides)
    p = pinch_plan(i)
    plan = draw(robot, seed0 + i, cable=p["cable"], inside=p["inside"], kind=p["kind"])
    if plan is None:
        out: dict[str, Any] = {"seed": seed0 + i, **p, "excluded": "no pose found"}
    else:
        out = pinch_run(benches, iso, seed0 + i, plan)
        out["isolation_rule"] = iso.config.isolation
    out["controller"] = dict(overrides)  # --controller (a resume must use the same)
    out["task_wall"] = time.perf_counter() - t0
    out["task_cpu"] = time.process_time() - c0
    return task[:3], sc._jsonable(out)


def run(args: argparse.Namespace, out: Path) -> None:
    """Run the pinches not yet in runs.jsonl, appending each as it finishes."""
    path = out / "runs.jsonl"
    done = sc._load(path)
    reactions = tuple(args.reactions.split(","))
    over = tuple(args.overrides)
    only = range(args.pinches) if args.only is None else args.only
    tasks = [("pinch", args.plant, i, args.seed, reactions, over) for i in only]
    mixed = sorted(
        (key[2], row.get("controller", {}))
        for key, row in done.items()
        if row.get("controller", {}) != dict(over)
    )
    if mixed:
        raise SystemExit(
            f"{path}: pinch {mixed[0][0]} (and {len(mixed) - 1} more) ran with --controller "
            f"{mixed[0][1]}, not {dict(over)}: resume with the same --controller, or "
            "another --out"
        )
    todo = [t for t in tasks if tuple(t[:3]) not in done]
    print(f"{len(tasks)} pinches, {len(tasks) - len(todo)} done already, {len(todo)} to run")
    if not todo:
        return
    sc.run_pool(path, todo, _work, args.jobs, "pinch")


# ----------------------------------------------------------------------------- report
def split(rows: list[dict]) -> tuple[list[dict], dict[str, int]]:
    """(the pinches counted, the others by reason): a pinch counts when a pose was
    found, no reaction run flagged before the hand came, and it is dangerous (the hand
    force passes f_adm in the run without reaction)."""
    reasons = {
        "no pose found": [r for r in rows if r.get("excluded")],
        "a flag before the hand came (false alarm)": [
            r for r in rows if not r.get("excluded") and r["flag_before_contact"]
        ],
    }
    bad = {id(r) for v in reasons.values() for r in v}
    reasons["not dangerous (≤ f_adm without reaction)"] = [
        r for r in rows if id(r) not in bad and not r["dangerous"]
    ]
    bad |= {id(r) for r in reasons["not dangerous (≤ f_adm without reaction)"]}
    return [r for r in rows if id(r) not in bad], {k: len(v) for k, v in reasons.items()}


def counts_of(rows: list[dict], reaction: str) -> dict[str, Any]:
    """The rescue counts of one reaction over pinches (the experiments' definitions)."""
    from cdpr_ws.experiments import rescue_counts

    return rescue_counts([r["reactions"][reaction] for r in rows if reaction in r["reactions"]])


def confusion(rows: list[dict], m: int = 8) -> dict[str, Any]:
    """Touched x picked at the first flag (and 50 ms later, on the run without
    reaction), over the pinches with a flag; the in-loop release's cable against the
    replayed pick at the flag."""
    flagged = [r for r in rows if r.get("isolation")]
    table = [[0] * m for _ in range(m)]
    for r in flagged:
        table[r["cable"] - 1][r["isolation"]["picks"][0] - 1] += 1
    late = [r for r in flagged if len(r["isolation"]["picks"]) > 1]
    loop = [
        r
        for r in flagged
        if "release" in r["reactions"] and r["reactions"]["release"]["released_cables"]
    ]
    renamed = [r["reactions"].get("retreat", {}).get("renamed") or [] for r in flagged]
    renames = [(r["cable"], ren) for r, rens in zip(flagged, renamed, strict=True) for ren in rens]
    return {
        "n": len(flagged),
        "excluded": {"no flag": len(rows) - len(flagged)},
        "renames": len(renames),
        "renames_to_touched": sum(to == c for c, (_, _, to) in renames),
        "renames_from_touched": sum(fr == c for c, (_, fr, _) in renames),
        "renamed_pinches": sum(bool(rens) for rens in renamed),
        "table": table,
        "right_at_flag": sum(r["isolation"]["picks"][0] == r["cable"] for r in flagged),
        "n_late": len(late),
        "right_at_50ms": sum(r["isolation"]["picks"][-1] == r["cable"] for r in late),
        "right_throughout": sum(
            all(p == r["cable"] for p in r["isolation"]["picks"]) for r in late
        ),
        "n_loop": len(loop),
        "loop_agrees": sum(
            r["reactions"]["release"]["released_cables"][0] == r["isolation"]["picks"][0]
            for r in loop
        ),
    }


def _cells(c: dict) -> str:
    return " | ".join(str(c[k]) for k in COUNTS)


def markdown(summary: dict) -> str:
    """The report block (docs/release.md#rescue-campaign)."""
    meta = summary["meta"]
    lines = [f"<!-- generated by studies/rescue_campaign.py: {meta['command']} -->\n"]
    lines.append(
        f"Pinches run: {meta['done']} of the {meta['pinches']} planned (seeds {meta['seed']}–"
        f"{meta['seed'] + meta['pinches'] - 1}), plant `{meta['plant']}`, detector "
        f"`{meta['detector']}`; counted: {summary['n']} dangerous pinches; left out: "
        f"{sc._excl(summary['excluded'])}. CPU per pinch (every reaction and the run "
        f"without reaction), mean {meta['cpu_per_pinch']:.1f} s; "
        + (
            "wall time not known (the tables rebuilt with --report).\n"
            if meta["wall_time"] is None
            else f"wall time {meta['wall_time'] / 60:.1f} min on {meta['jobs']} process(es).\n"
        )
    )
    cols = " | ".join(HEAD)
    lines.append(f"| reaction | n | {cols} | not flagged |")
    lines.append("|---|---|---|---|---|---|---|---|")
    for name, c in summary["reactions"].items():
        lines.append(f"| {name} | {c['n']} | {_cells(c)} | {c['not_flagged']} |")
    for title, key in (("cable", "by_cable"), ("region (contact pose in RSFW_k)", "by_region")):
        lines.append(f"\nPer {title}:\n")
        lines.append(f"| {title.split()[0]} | reaction | n | {cols} |")
        lines.append("|---|---|---|---|---|---|---|---|")
        for group, per in summary[key].items():
            for name, c in per.items():
                lines.append(f"| {group} | {name} | {c['n']} | {_cells(c)} |")
    conf = summary["confusion"]
    lines.append(
        f"\nIsolation (the `{summary['isolation_rule']}` rule, replayed on the run without "
        "reaction): touched "
        f"(rows) × picked at the first flag (columns), n = {conf['n']} (left out: "
        f"{sc._excl(conf['excluded'])}); right at the flag {conf['right_at_flag']} of "
        f"{conf['n']}, right 50 ms after it {conf['right_at_50ms']} of {conf['n_late']}, "
        f"right at every 10 ms from the flag to 50 ms {conf['right_throughout']} of "
        f"{conf['n_late']}; the in-loop release's cable is the replayed pick in "
        f"{conf['loop_agrees']} of {conf['n_loop']} releases.\n"
    )
    if conf.get("renames"):
        lines.append(
            f"The retreat renamed its cable while it came to rest (docs/control.md#rename) "
            f"{conf['renames']} times in {conf['renamed_pinches']} pinches: "
            f"{conf['renames_to_touched']} to the touched cable, "
            f"{conf['renames_from_touched']} away from it.\n"
        )
    m = len(conf["table"])
    lines.append("| touched \\ picked | " + " | ".join(str(j + 1) for j in range(m)) + " | n |")
    lines.append("|---" * (m + 2) + "|")
    for i, row in enumerate(conf["table"]):
        lines.append(f"| {i + 1} | " + " | ".join(map(str, row)) + f" | {sum(row)} |")
    return "\n".join(lines) + "\n"


def _isolation_rule(rows: list[dict]) -> str:
    """The isolation rule the pinches were run with (recorded per pinch); for pinches run
    before it was recorded, the controller's default at report time, said so."""
    from cdpr_ws.control import ControllerConfig

    rules = sorted({r["isolation_rule"] for r in rows if r.get("isolation_rule")})
    if any(not r.get("isolation_rule") for r in rows if not r.get("excluded")):
        rules.append(f"{ControllerConfig().isolation}, the default at report time")
    return " / ".join(rules) if rules else ControllerConfig().isolation


def report(args: argparse.Namespace, out: Path, wall: float | None) -> dict:
    """Write summary.json and report.md from runs.jsonl (and the docs block)."""
    done = sc._load(out / "runs.jsonl")
    rows = [
        done[("pinch", args.plant, i)]
        for i in range(args.pinches)
        if ("pinch", args.plant, i) in done
    ]
    reactions = tuple(args.reactions.split(","))
    counted, excluded = split(rows)
    cpu = [r["task_cpu"] for r in rows if r.get("task_cpu") is not None]
    from cdpr_ws.experiments import DEFAULT_DETECTOR

    summary: dict[str, Any] = {
        "meta": {
            "command": "python3 studies/rescue_campaign.py " + " ".join(args.argv),
            "pinches": args.pinches,
            "done": len(rows),
            "seed": args.seed,
            "plant": args.plant,
            "detector": DEFAULT_DETECTOR,
            "jobs": args.jobs,
            "wall_time": wall,
            "cpu_per_pinch": sum(cpu) / len(cpu) if cpu else float("nan"),
            "cpu_n": len(cpu),
        },
        "n": len(counted),
        "excluded": excluded,
        "reactions": {r: counts_of(counted, r) for r in reactions},
        "by_cable": {
            str(k): {r: counts_of([p for p in counted if p["cable"] == k], r) for r in reactions}
            for k in range(1, 9)
        },
        "by_region": {
            g: {r: counts_of([p for p in counted if p["region"] == g], r) for r in reactions}
            for g in ("inside", "outside")
        },
        "by_kind": {
            g: {r: counts_of([p for p in counted if p["kind"] == g], r) for r in reactions}
            for g in ("obstacle", "held")
        },
        "confusion": confusion(counted),
        "isolation_rule": _isolation_rule(rows),
    }
    text = markdown(summary)
    with atomic_open(out / "summary.json") as fh:  # never half-written
        fh.write(json.dumps(summary, indent=1) + "\n")
    with atomic_open(out / "report.md") as fh:
        fh.write(text)
    print(text)
    if args.docs:
        sc._write_block(Path(DOCS[0]), DOCS[1], text)
    return summary


COMPARE_DOCS = ("docs/release.md", "rescue-compare")


def _f_adm() -> float:
    """The campaign's admissible hand force [N] (its benches' default)."""
    from cdpr_ws.experiments import Bench, BenchConfig
    from cdpr_ws.robot import load_robot

    return float(Bench(load_robot("craft"), BenchConfig()).f_adm)


def _pressed_at_end(rows: list[dict], reaction: str, f_adm: float) -> int:
    """Pinches whose hand force is still above f_adm when the reaction's run ends (the
    campaign's window, or the force decayed)."""
    out = 0
    for r in rows:
        f = r["reactions"].get(reaction, {}).get("final_hand_force")
        out += f is not None and f > f_adm
    return out


def compare(before: Path, after: Path) -> str:
    """The rescue counts before -> after a change, per reaction run in ``after``, over the
    same pinches: those that ``before`` (a campaign with every reaction) counts and that
    ``after`` ran too. A pinch the two judge differently (dangerous, or a flag before the
    hand came, in a reaction run of ``after``) is left out of both and counted."""
    b = sc._load(before / "runs.jsonl")
    a = sc._load(after / "runs.jsonl")
    both = sorted(set(b) & set(a), key=lambda key: key[2])
    counted, _ = split([b[key] for key in both])
    keep = {r["seed"] for r in counted}
    pairs = [(b[key], a[key]) for key in both if b[key]["seed"] in keep]
    differ = [
        x["seed"]
        for x, y in pairs
        if y.get("excluded") or y["dangerous"] != x["dangerous"] or y["flag_before_contact"]
    ]
    pairs = [(x, y) for x, y in pairs if x["seed"] not in set(differ)]
    names = [r for r in REACTIONS if pairs and r in pairs[0][1]["reactions"]]
    f_adm = _f_adm()
    seeds = sorted(x["seed"] for x, _ in pairs)
    span = f"seeds {seeds[0]}–{seeds[-1]}" if seeds else "no seeds"
    lines = [
        f"`python3 studies/rescue_campaign.py --out {after} --compare {before}`: "
        f"**n = {len(pairs)}** dangerous pinches counted in both ({span} of the "
        f"{len(both)} pinches both ran); left out, judged differently by the two runs: "
        f"{len(differ)}.",
        "",
        "| reaction | " + " | ".join(HEAD) + f" | > f_adm ({f_adm:.2f} N) at the run's end |",
        "|---|" + "---|" * (len(HEAD) + 1),
    ]
    for name in names:
        old = counts_of([x for x, _ in pairs], name)
        new = counts_of([y for _, y in pairs], name)
        cells = [f"{old[c]} → {new[c]}" for c in COUNTS]
        end_b = _pressed_at_end([x for x, _ in pairs], name, f_adm)
        end_a = _pressed_at_end([y for _, y in pairs], name, f_adm)
        cells.append(f"{end_b} → {end_a}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Run the campaign (resuming one in --out) and write its report."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--pinches",
        type=int,
        default=1024,
        help="pinches (1024: 32 x 32, every cable, region and kind alike)",
    )
    parser.add_argument("--plant", default="realistic", choices=("realistic", "none"))
    parser.add_argument("--reactions", default=",".join(REACTIONS), help="stop,release,retreat")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--out", default="out/rescue_campaign")
    parser.add_argument("--report", action="store_true", help="only write the report")
    parser.add_argument("--docs", action="store_true", help="write the docs block")
    parser.add_argument(
        "--compare",
        metavar="BEFORE",
        help="only print the counts of BEFORE -> --out on the same pinches (with --docs: "
        "into docs/release.md's rescue-compare block)",
    )
    parser.add_argument(
        "--controller",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a ControllerConfig field of every reaction run (an ablation; repeatable)",
    )
    parser.add_argument(
        "--only",
        metavar="I,J,...",
        help="run only these pinch indices (of 0..--pinches-1)",
    )
    parser.add_argument(
        "--block",
        default=COMPARE_DOCS[1],
        help="with --compare --docs: the docs/release.md block to write (its "
        "<!-- NAME:begin --> ... :end --> markers)",
    )
    args = parser.parse_args(argv)
    bad = sorted(set(args.reactions.split(",")) - set(REACTIONS))
    if bad:
        parser.error(f"--reactions: unknown {', '.join(bad)} (known: {', '.join(REACTIONS)})")
    if args.pinches < 1 or args.jobs < 1:
        parser.error("--pinches and --jobs must be >= 1")
    args.overrides = tuple(sc._override(text, parser) for text in args.controller)
    if args.only is not None:
        try:
            args.only = sorted({int(v) for v in args.only.split(",") if v.strip()})
        except ValueError:
            parser.error(f"--only {args.only!r}: expected comma-separated pinch indices")
        bad_i = [i for i in args.only if not 0 <= i < args.pinches]
        if bad_i or not args.only:
            parser.error(f"--only: indices must be in 0..{args.pinches - 1}, got {bad_i or 'none'}")
    args.argv = sys.argv[1:] if argv is None else list(argv)
    out = Path(args.out)
    if args.compare:
        for d in (Path(args.compare), out):
            if not (d / "runs.jsonl").is_file():
                parser.error(f"--compare: no runs.jsonl in {d}")
        text = compare(Path(args.compare), out)
        print(text)
        if args.docs:
            sc._write_block(Path(COMPARE_DOCS[0]), args.block, text)
        return 0
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    if not args.report:
        try:
            run(args, out)
        except KeyboardInterrupt:
            return 130
    # --report only rebuilds the tables: the campaign's wall time is not known then
    report(args, out, None if args.report else time.perf_counter() - t0)
    return 0


if __name__ == "__main__":
    sys.exit(main())
