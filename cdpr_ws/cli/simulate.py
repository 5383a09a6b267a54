"""``cdpr-ws simulate``: the paper's closed-loop experiments on the simulated plant."""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any

from ..collision import ES_MAX, ES_MIN
from ..experiments import DEFAULT_DETECTOR, EXPERIMENTS
from .common import add_json_argument, add_robot_argument, print_json

NAME = "simulate"
HELP = "closed-loop experiments: nominal, impacts, crushing, release (paper sections 4-6)"

NOISE_MAX = 100.0
"""Largest --noise [N] (5 times CRAFT's t_max range would drown every signal)."""

MISMATCH_OPTIONS = (
    # (option, PlantConfig field, type, help)
    ("--payload", "mass_scale", float, "platform mass and inertia scale, 1.2 = +20 %% (1)"),
    ("--com-offset", "com_offset", "vec3", "centre-of-mass error X,Y,Z [m] (0,0,0)"),
    ("--es-scale", "es_scale", float, "plant ES scale, all cables (1)"),
    ("--es-spread", "es_spread", float, "per-cable ES drawn per run in 1 +/- S (0)"),
    ("--length-spread", "length_spread", float, "per-cable L_zero error per run in +/- S [m] (0)"),
    ("--drum-radius-scale", "drum_radius_scale", float, "plant drum radius scale (1)"),
    ("--friction-scale", "friction_scale", float, "plant friction scale (1)"),
    ("--bias", "sensor_bias", float, "tension sensor bias [N] (0)"),
    ("--bias-spread", "sensor_bias_spread", float, "per-cable bias drawn per run in +/- S [N] (0)"),
    ("--gain", "sensor_gain", float, "tension sensor gain (1)"),
    ("--delay", "sensor_delay", int, "tension sensor delay [samples] (0)"),
    ("--quantum", "sensor_quantum", float, "tension sensor resolution [N] (0: none)"),
    ("--encoder-resolution", "encoder_resolution", float, "encoder resolution [rad] (0)"),
    ("--amp-lag", "amplifier_lag", float, "first-order amplifier lag [s] (0: none)"),
)
"""The plant-model mismatch options of ``cdpr-ws simulate``: each sets one
:class:`cdpr_ws.sim.PlantConfig` field (docs/simulation.md#mismatch), over the preset."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("experiment", choices=EXPERIMENTS, help="which experiment to run")
    add_robot_argument(parser)
    parser.add_argument(
        "--seed", type=int, default=0, help="seed of the first run, >= 0 (default 0)"
    )
    parser.add_argument("--runs", type=int, default=1, help="number of seeded runs (default 1)")
    parser.add_argument(
        "--detector",
        default=DEFAULT_DETECTOR,
        choices=["paper", "fast", "residual", "matched", "tolerant", "localised"],
        help=f"collision detector filter (default: {DEFAULT_DETECTOR}, the one with 0 false "
        "alarms and 0 misses on the realistic plant, docs/detection.md#default); paper: the "
        "paper's 5th-order Butterworth at 10 Hz (its figures); localised: tolerant with the "
        "band thresholds relaxed where a contact estimate bounds the force",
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
        f"section 4.4 calibration on the simulated plant, or a number in [{ES_MIN:g}, "
        f"{ES_MAX:g}] [N]",
    )
    parser.add_argument(
        "--radius",
        type=float,
        default=0.5,
        help="circle radius [m] (0.5); the platform must stay inside the exit-point box "
        "(<= 1.65 m for CRAFT)",
    )
    parser.add_argument(
        "--period", type=float, default=10.0, help="circle period [s] (10), at most 3600"
    )
    parser.add_argument(
        "--noise",
        type=float,
        default=None,
        help=f"sensor noise std [N] (2/3), at most {NOISE_MAX:g}",
    )
    group = parser.add_argument_group(
        "plant-model mismatch (docs/simulation.md#mismatch; an option overrides the preset)"
    )
    group.add_argument(
        "--mismatch",
        default="none",
        choices=["none", "realistic"],
        help="preset: none (the model's own plant) or realistic (payload +20 %%, bias +/-1 N "
        "per cable, 2 ms delay, 0.05 N quantum, ES +/-30 %% per cable, friction x2)",
    )
    for option, field, kind, text in MISMATCH_OPTIONS:
        group.add_argument(
            option,
            dest=field,
            type=str if kind == "vec3" else kind,
            default=None,
            metavar="X,Y,Z" if kind == "vec3" else ("K" if kind is int else "V"),
            help=text,
        )
    parser.add_argument(
        "--retreat",
        action="store_true",
        help="release only: start at [1, 1, 0.5] m, outside RSFW_1, where the controller "
        "retreats into RSFW_1 while it releases the cable (release_mode retreat)",
    )
    parser.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        help="write the summary to DIR/<experiment>.json (e.g. DIR/nominal.json)",
    )
    parser.add_argument(
        "--plot",
        action="store_true",
        help="plot the first run to DIR/<experiment>.png (needs --out)",
    )
    add_json_argument(parser)


def _plant_config(args: argparse.Namespace) -> Any:
    """The PlantConfig of --noise, --mismatch and the mismatch options."""
    from dataclasses import replace

    from ..errors import CdprError, InputError
    from ..sim import PlantConfig, mismatch_preset

    fields: dict[str, Any] = dict(mismatch_preset(args.mismatch))
    if args.noise is not None:
        fields["sensor_noise"] = args.noise
    for option, field, kind, _ in MISMATCH_OPTIONS:
        value = getattr(args, field)
        if value is None:
            continue
        if kind == "vec3":
            try:
                value = tuple(float(v) for v in value.split(","))
            except ValueError as err:
                raise InputError(f"{option}: expected X,Y,Z [m], got {value!r}") from err
        if isinstance(value, float) and not math.isfinite(value):
            raise InputError(f"{option}: must be finite, got {value!r}")
        fields[field] = value
    try:
        return replace(PlantConfig(), **fields)
    except CdprError as err:
        names = {f: o for o, f, _, _ in MISMATCH_OPTIONS}
        bad = next((o for f, o in names.items() if f"plant {f}" in str(err)), "mismatch")
        raise InputError(f"{bad}: {err}") from err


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
    if not (math.isfinite(v) and ES_MIN <= v <= ES_MAX):
        raise InputError(f"--es: must be in [{ES_MIN:g}, {ES_MAX:g}] [N], got {value!r}")
    return v


def _fmt(v: object, spec: str = ".3f") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    if isinstance(v, float):
        return format(v, spec)
    return str(v)


def _check_out_dir(out: str, experiment: str, plot: bool) -> Any:
    """Create --out DIR (after every other check) and make sure the files can go there."""
    import os
    from pathlib import Path

    from ..errors import InputError

    out_dir = Path(out)
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError(f"--out {out}: not a directory")
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise InputError(
            f"--out {out}: cannot create the directory: {err.strerror or err}"
        ) from err
    if not os.access(out_dir, os.W_OK | os.X_OK):
        raise InputError(f"--out {out}: directory is not writable")
    names = [f"{experiment}.json", *([f"{experiment}.png"] if plot else [])]
    for name in names:
        if (out_dir / name).is_dir():
            raise InputError(f"--out {out}: {out_dir / name} is a directory")
    return out_dir


def run(args: argparse.Namespace) -> int:

    from ..errors import CdprError, InputError
    from ..experiments import (
        Bench,
        BenchConfig,
        plot_run,
        run_experiment,
        summarise,
    )
    from ..io import write_json
    from ..robot import load_robot

    # every argument is checked before anything is written
    if args.runs < 1:
        raise InputError(f"--runs must be >= 1, got {args.runs}")
    if args.seed < 0:
        raise InputError(f"--seed must be >= 0, got {args.seed}")
    if args.plot and args.out is None:
        raise InputError("--plot needs --out DIR")
    if args.retreat and args.experiment != "release":
        raise InputError(f"--retreat: only with the release experiment, not {args.experiment}")
    if args.noise is not None and not (math.isfinite(args.noise) and 0 <= args.noise <= NOISE_MAX):
        raise InputError(f"--noise must be in [0, {NOISE_MAX:g}] [N], got {args.noise:g}")
    if not (math.isfinite(args.period) and 0 < args.period <= 3600.0):
        raise InputError(f"--period must be in (0, 3600] [s], got {args.period:g}")
    if not (math.isfinite(args.radius) and args.radius > 0):
        raise InputError(f"--radius must be > 0 [m], got {args.radius:g}")
    es = _es(args.es)
    robot = load_robot(args.robot)
    plant = _plant_config(args)
    try:
        config = BenchConfig(
            detector=args.detector,
            detector_es=es,
            detector_contact=args.contact,
            radius=args.radius,
            period=args.period,
            plant=plant,
            retreat=args.retreat,
        )
    except CdprError as err:
        raise InputError(f"--radius/--period: {err}") from err
    bench = Bench(robot, config)
    out_dir = None if args.out is None else _check_out_dir(args.out, args.experiment, args.plot)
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
        try:
            write_json(path, summary, indent=1)
        except OSError as err:
            raise InputError(f"--out: cannot write {path}: {err.strerror or err}") from err
        summary["files"] = [str(path)]
        if args.plot:
            png = out_dir / f"{args.experiment}.png"
            try:
                plot_run(bench, outcomes[0], png)
            except OSError as err:
                raise InputError(f"--out: cannot write {png}: {err.strerror or err}") from err
            summary["files"].append(str(png))
    if args.json:
        print_json(summary)
        return 0
    _print_table(summary)
    return 0


def _mm(v: float | None) -> float | None:
    return None if v is None else v * 1000.0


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
            f"{_fmt(_mm(o['max_pose_error']), '.1f'):>9}  {o['stop_reason']}"
        )
    mean, std = s["reaction_time_mean"], s["reaction_time_std"]
    print(
        f"reaction time (tension crossing -> flag, contacts above f_adm): "
        f"{_fmt(None if mean is None else mean * 1000, '.1f')} +/- "
        f"{_fmt(None if std is None else std * 1000, '.1f')} ms over n = {s['reaction_time_n']}"
        f" of {s['n_above']} contacts above f_adm (left out: "
        + ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in s["reaction_time_excluded"].items())
        + ")"
    )
    print(
        f"missed (above f_adm): {s['missed']}, false alarms (no contact): "
        f"{s['false_alarms']}, nuisance stops (flagged <= 0.5 f_adm): {s['nuisance_stops']}, "
        f"wrong cable flagged: {s['wrong_cable']}, max hand force {s['max_hand_force']:.2f} N, "
        f"time above f_adm {s['time_above_f_adm']:.3f} s (n = {s['n']['time_above_f_adm']}), "
        f"hand still crushed at the end: {s['trapped']}, max pose error "
        f"{_fmt(_mm(s['max_pose_error']), '.1f')} mm"
    )
    if s["final_tension_released"] is not None:
        print(f"final tension of the released cable: {s['final_tension_released']:.2f} N")
    r = s.get("retreat")
    if r is not None:
        ttr, half = r["time_to_release"], r["time_to_half_f_adm"]
        print(
            f"retreat from {r['pose'][:3]} m: {r['retreats']} of {r['runs']} run(s) retreated; "
            f"released (plant tension <= t_min + {r['tolerance']:g} N) in {r['released']}, "
            f"time_to_release max {_fmt(ttr['max'])} s (n = {ttr['n']}); hand force under "
            f"f_adm/2 in {r['under_half_f_adm']}, time_to_half_f_adm max "
            f"{_fmt(half['max'])} s (n = {half['n']}); final hand force max "
            f"{_fmt(r['final_hand_force_max'], '.2f')} N"
        )
    for f in s.get("files", []):
        print(f"wrote {f}")
