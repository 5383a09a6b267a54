"""``cdpr-ws simulate``: the paper's closed-loop experiments on the simulated plant."""

from __future__ import annotations

import argparse
import math
import sys

from .common import add_json_argument, add_robot_argument, print_json

NAME = "simulate"
HELP = "closed-loop experiments: nominal, impacts, crushing, release (paper sections 4-6)"

EXPERIMENTS = ("nominal", "impacts", "crushing", "release")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("experiment", choices=EXPERIMENTS, help="which experiment to run")
    add_robot_argument(parser)
    parser.add_argument("--seed", type=int, default=0, help="seed of the first run (default 0)")
    parser.add_argument("--runs", type=int, default=1, help="number of seeded runs (default 1)")
    parser.add_argument(
        "--detector",
        default="paper",
        choices=["paper", "fast", "residual", "matched"],
        help="collision detector filter (default: paper, 5th-order Butterworth 10 Hz)",
    )
    parser.add_argument(
        "--contact",
        default="reachable",
        choices=["reachable", "mid"],
        help="threshold contact model: worst fraction over the human-reachable part of "
        "each cable (default) or the paper's mid-point",
    )
    parser.add_argument(
        "--es",
        default="robot",
        metavar="robot|calibrated|N",
        help="ES of the thresholds: the robot file's es_calibrated (default), the "
        "section 4.4 calibration on the simulated plant, or a number [N]",
    )
    parser.add_argument("--radius", type=float, default=0.5, help="circle radius [m] (0.5)")
    parser.add_argument("--period", type=float, default=10.0, help="circle period [s] (10)")
    parser.add_argument("--noise", type=float, default=None, help="sensor noise std [N] (2/3)")
    parser.add_argument("--out", default=None, metavar="DIR", help="write summary.json (and plots)")
    parser.add_argument("--plot", action="store_true", help="plot the first run (needs --out)")
    add_json_argument(parser)


def _es(value: str) -> float | str:
    from ..errors import InputError

    if value in ("robot", "calibrated"):
        return value
    try:
        v = float(value)
    except ValueError as err:
        raise InputError(
            f"--es: expected robot, calibrated or a number [N], got {value!r}"
        ) from err
    if not (math.isfinite(v) and v > 0):
        raise InputError(f"--es: must be > 0 [N], got {value!r}")
    return v


def _fmt(v: object, spec: str = ".3f") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    if isinstance(v, float):
        return format(v, spec)
    return str(v)


def run(args: argparse.Namespace) -> int:
    import json
    from dataclasses import replace
    from pathlib import Path

    from ..errors import InputError
    from ..experiments import Bench, BenchConfig, plot_run, run_experiment, summarise
    from ..robot import load_robot
    from ..sim import PlantConfig
    from .common import to_jsonable

    if args.runs < 1:
        raise InputError(f"--runs must be >= 1, got {args.runs}")
    if args.plot and args.out is None:
        raise InputError("--plot needs --out DIR")
    out_dir = None
    if args.out is not None:
        out_dir = Path(args.out)
        out_dir.mkdir(parents=True, exist_ok=True)
    robot = load_robot(args.robot)
    plant = PlantConfig()
    if args.noise is not None:
        if not (math.isfinite(args.noise) and args.noise >= 0):
            raise InputError(f"--noise must be >= 0 [N], got {args.noise}")
        plant = replace(plant, sensor_noise=args.noise)
    bench = Bench(
        robot,
        BenchConfig(
            detector=args.detector,
            detector_es=_es(args.es),
            detector_contact=args.contact,
            radius=args.radius,
            period=args.period,
            plant=plant,
        ),
    )
    bar = None
    if args.runs > 1 and not args.json and sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=args.runs, desc=args.experiment, unit="run")
    try:
        outcomes = run_experiment(
            bench,
            args.experiment,
            args.runs,
            args.seed,
            keep_first=args.plot,
            progress=None if bar is None else (lambda i: bar.update(1)),
        )
    finally:
        if bar is not None:
            bar.close()
    summary = summarise(bench, args.experiment, outcomes, args.seed)
    if out_dir is not None:
        path = out_dir / f"{args.experiment}.json"
        tmp = path.with_name(f".{path.name}.tmp")
        tmp.write_text(json.dumps(to_jsonable(summary), indent=1, allow_nan=False) + "\n")
        tmp.replace(path)
        summary["files"] = [str(path)]
        if args.plot:
            png = plot_run(bench, outcomes[0], out_dir / f"{args.experiment}.png")
            summary["files"].append(str(png))
    if args.json:
        print_json(summary)
        return 0
    _print_table(summary)
    return 0


def _print_table(s: dict) -> None:
    print(
        f"{s['experiment']} on {s['robot']}: {s['runs']} run(s) from seed {s['seed']}, "
        f"detector {s['detector']} (ES {s['detector_es']:g} N, contact {s['detector_contact']}), "
        f"f_adm {s['f_adm']:.2f} N"
    )
    head = (
        f"{'seed':>4} {'cable':>5} {'x':>5} {'class':>11} {'max f [N]':>9} {'det':>3} "
        f"{'flag':>5} {'t_r [ms]':>8} {'t_r,f [ms]':>10} {'pose [mm]':>9}  stop"
    )
    print(head)
    for o in s["outcomes"]:
        rt = o["reaction_time"]
        rtf = o["reaction_time_force"]
        print(
            f"{o['seed']:>4} {o['cable'] or '-':>5} {_fmt(o['x'], '.2f'):>5} "
            f"{o['category']:>11} {o['max_hand_force']:9.2f} {'yes' if o['detected'] else 'no':>3} "
            f"{','.join(map(str, o['flagged'])) or '-':>5} "
            f"{_fmt(None if rt is None else rt * 1000, '.0f'):>8} "
            f"{_fmt(None if rtf is None else rtf * 1000, '.0f'):>10} "
            f"{o['max_pose_error'] * 1000:9.1f}  {o['stop_reason']}"
        )
    mean, std = s["reaction_time_mean"], s["reaction_time_std"]
    print(
        f"reaction time (tension crossing -> flag, contacts above f_adm): "
        f"{_fmt(None if mean is None else mean * 1000, '.1f')} +/- "
        f"{_fmt(None if std is None else std * 1000, '.1f')} ms over {len(s['reaction_times'])}"
    )
    print(
        f"missed (above f_adm): {s['missed']}, false alarms: {s['false_alarms']}, "
        f"wrong cable flagged: {s['wrong_cable']}, max hand force {s['max_hand_force']:.2f} N, "
        f"time above f_adm {s['time_above_f_adm']:.3f} s, max pose error "
        f"{s['max_pose_error'] * 1000:.1f} mm"
    )
    if s["final_tension_released"] is not None:
        print(f"final tension of the released cable: {s['final_tension_released']:.2f} N")
    for f in s.get("files", []):
        print(f"wrote {f}")
