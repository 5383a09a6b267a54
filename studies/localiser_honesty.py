"""Is the localiser's confidence honest under model error? (issue 22 §8)

The estimate's covariance once held the sensor noise alone (the Cramer-Rao bound). A
robot's cable ES is known to +/-30 % (the realistic plant's per-cable spread), and a
hand's glove rubs on the cable. This study draws contacts with those errors in the data
and counts the confident estimates that are wrong (|x_hat - x| > x_tol or
|f_hat - f| > f_tol), for the estimate without model error (``ModelError.none()``, the
code before) and with the default :class:`cdpr_ws.localisation.ModelError`.

The data, per draw (independent of the estimator's code: the forward contact model
:func:`cdpr_ws.localisation.contact_state` at the TRUE ES, then the sensors):

* the true ES = ES (1 + d), d uniform in +/-30 % (scenario ``es30``), or d = -10 %
  (``es-10``: the issue's case);
* the winch holds the unstretched length L0 = L_true / (1 + tau_k / ES_true); the
  encoder's path length is L0 (1 + tau_m / ES) with the nominal ES, either untared or
  tared at the pre-contact state (the straight cable at tau0_k, as the ``localised``
  detector does);
* the touched cable's sensor reads tau_k (1 + c), c uniform with std
  :data:`cdpr_ws.localisation.CONTACT_REL_STD` (friction at the contact: the two
  segments' tensions differ), in the ``friction`` scenarios;
* the paper's +/-2 N uniform tension noise and the encoder's quantisation, of an
  ``avg``-sample mean.

Poses: the centre and 12 poses of the paper's circle (z = 1.3 m, radius 0.5 m); every
cable; the contact fraction uniform over the cable's reachable band (heights 0.5-2 m,
0.1 m end margin), the hand force uniform in 0.2-2 f_adm. Both ES values of CRAFT are
run: the calibrated 625 N (the contact model's, the batch default) and the axial 1e4 N
(the simulated plant's winch). Writes ``--out`` (default out/localiser_honesty)
``summary.json`` and ``table.md``; ``--docs`` pastes the table into docs/collision.md.

Usage::

    python3 studies/localiser_honesty.py --draws 20 --docs
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import stop_campaign as sc  # markers, atomic writes
from contact_localisation import circle_poses  # the centre and the paper circle

from cdpr_ws import load_robot
from cdpr_ws.collision import admissible_force, contact_ranges
from cdpr_ws.io import atomic_open
from cdpr_ws.localisation import (
    CONTACT_REL_STD,
    ModelError,
    SensorNoise,
    contact_state,
    estimate_contact,
)
from cdpr_ws.model import get_model

DOCS = ("docs/collision.md", "localiser-honesty")
SCENARIOS = {
    # name: (ES error draw, tared, friction)
    "es-10, untared": ("fixed", False, False),
    "es30, untared": ("uniform", False, False),
    "es30, tared": ("uniform", True, False),
    "es30 + friction, tared": ("uniform", True, True),
}
AVERAGES = (1, 16, 64)


def measure(robot, pose, cable, x, f, es_nom, d_es, tared, friction, avg, rng):
    """One batch of draws at one pose and cable: the estimator's inputs, and the truth."""
    k = cable - 1
    es_true = es_nom * (1.0 + d_es)
    st = contact_state(robot, pose, cable, x, f, es=es_true)
    n = x.shape[0]
    noise = SensorNoise.for_robot(robot, es=es_nom).averaged(avg)
    s = float(noise.tension_std) * math.sqrt(3.0)
    tau = st.tau + rng.uniform(-s, s, (n, robot.m))
    if friction:
        c = rng.uniform(-1.0, 1.0, n) * CONTACT_REL_STD * math.sqrt(3.0)
        tau[:, k] += st.tau[:, k] * c
    l0 = st.path_length / (1.0 + st.tau[:, k] / es_true)  # what the winch holds
    lengths = np.array(st.lengths, dtype=float)  # (n, m); only cable k's is used
    l_enc = l0 * (1.0 + tau[:, k] / es_nom)
    tare = None
    if tared:  # the tare, at the pre-contact straight cable: its encoder error removed
        straight = float(get_model(robot).cable_lengths(pose)[0, k])  # |A_k B_k|
        tau0 = float(st.tau0[k])
        l_enc = l_enc - (l0 * (1.0 + tau0 / es_nom) - straight)
        tare = np.full(n, tau0)
    q = noise.encoder_step
    l_enc = l_enc + rng.uniform(-q / 2, q / 2, n)
    lengths[:, k] = l_enc
    return tau, lengths, noise, tare


def run(args) -> dict:
    robot = load_robot("craft")
    f_adm = float(admissible_force(cable_diameter=robot.cable.diameter))
    rng = np.random.default_rng(args.seed)
    poses = circle_poses(robot)
    rows = []
    for es_name, es_nom in (("625 N", float(robot.cable.es_calibrated)),
                            ("1e4 N", float(robot.cable.es_axial))):  # fmt: skip
        for scen, (draw, tared, friction) in SCENARIOS.items():
            for avg in AVERAGES:
                tally = {"none": [0, 0, 0], "default": [0, 0, 0]}  # n, confident, wrong
                for pose in poses:
                    cr = contact_ranges(robot, pose, z_band=(0.5, 2.0), end_margin=0.1)
                    for cable in range(1, robot.m + 1):
                        if not cr.reachable[cable - 1]:
                            continue
                        for _ in range(args.draws):
                            d_es = -0.1 if draw == "fixed" else float(rng.uniform(-0.3, 0.3))
                            n = args.batch
                            x = rng.uniform(cr.x_min[cable - 1], cr.x_max[cable - 1], n)
                            f = rng.uniform(0.2, 2.0, n) * f_adm
                            tau, lengths, noise, tare = measure(
                                robot, pose, cable, x, f, es_nom, d_es, tared, friction, avg, rng
                            )
                            for name, me in (("none", ModelError.none()), ("default", None)):
                                est = estimate_contact(
                                    robot, pose, tau, lengths, cable, noise=noise,
                                    model_error=me, tare_tension=tare,
                                )  # fmt: skip
                                wrong = ~(np.abs(est.x - x) <= est.x_tol) | ~(
                                    np.abs(est.f - f) <= est.f_tol
                                )
                                t = tally[name]
                                t[0] += n
                                t[1] += int(np.sum(est.confident))
                                t[2] += int(np.sum(est.confident & wrong))
                rows.append({"es": es_name, "scenario": scen, "avg": avg,
                             **{f"{k}_{j}": v[i] for k, v in tally.items()
                                for i, j in enumerate(("n", "confident", "wrong"))}})  # fmt: skip
                print(rows[-1], flush=True)
    return {"f_adm_N": f_adm, "draws": args.draws, "batch": args.batch, "seed": args.seed,
            "contact_rel_std": CONTACT_REL_STD, "rows": rows}  # fmt: skip


def markdown(summary: dict) -> str:
    cmd = (f"`python3 studies/localiser_honesty.py --draws {summary['draws']} "
           f"--batch {summary['batch']} --seed {summary['seed']} --docs`")  # fmt: skip
    lines = [
        f"{cmd}: per row, n estimates (13 poses, every reachable cable, "
        f"{summary['draws']} ES draws of {summary['batch']} contacts each); "
        "confident / confident and wrong (|x̂ − x| > 0.1 or |f̂ − f| > f_adm/4).",
        "",
        "| ES | data | samples averaged | n | sensor noise only: confident | … wrong "
        "| with the model error: confident | … wrong |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in summary["rows"]:
        lines.append(
            f"| {r['es']} | {r['scenario']} | {r['avg']} | {r['none_n']:,} | "
            f"{r['none_confident']:,} | {r['none_wrong']:,} | {r['default_confident']:,} | "
            f"**{r['default_wrong']:,}** |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--draws", type=int, default=20, help="ES draws per pose and cable")
    p.add_argument("--batch", type=int, default=8, help="contacts per ES draw")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="out/localiser_honesty")
    p.add_argument("--docs", action="store_true", help="paste the table into docs/collision.md")
    args = p.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    summary = run(args)
    with atomic_open(out / "summary.json", "w") as fh:
        json.dump(summary, fh, indent=1)
    table = markdown(summary)
    with atomic_open(out / "table.md", "w") as fh:
        fh.write(table + "\n")
    print(table)
    if args.docs:
        sc._write_block(Path(DOCS[0]), DOCS[1], table + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
