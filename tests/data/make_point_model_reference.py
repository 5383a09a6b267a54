"""Write ``point_model_reference.npz``: the point model's numbers before pulleys existed.

Run it on the commit before the pulley model (the checkout of that commit first on the
path), so ``tests/test_pulleys.py::test_no_pulleys_unchanged`` can check that a robot
without pulleys still gives the same bits::

    git archive <commit> | tar -x -C SOMEWHERE
    cd SOMEWHERE && python3 tests/data/make_point_model_reference.py OUT.npz

It stores, for CRAFT and the asymmetric test robot, at 12 fixed random poses: W, w_g,
the lengths, u, the TDA outputs (tau_p, N, err), dW/dx (interpreted CasADi, no code
generation) and the robot's digest.
"""

from __future__ import annotations

import sys

import numpy as np

from cdpr_ws.model import Model
from cdpr_ws.robot import load_robot
from tests.conftest import asymmetric_robot, random_poses


def main(out: str) -> None:
    arrays: dict[str, np.ndarray] = {}
    for robot, seed in ((load_robot("craft"), 221), (asymmetric_robot(), 222)):
        poses = random_poses(robot, 12, seed=seed, angle=0.3)
        model = Model(robot)
        s = model.statics(poses)
        _, _, tau_p, nb, err = model.tda(poses)
        name = robot.name
        arrays.update(
            {
                f"{name}_poses": poses,
                f"{name}_W": s.W,
                f"{name}_w_g": s.w_g,
                f"{name}_lengths": s.lengths,
                f"{name}_u": s.u,
                f"{name}_tda_tau_p": tau_p,
                f"{name}_tda_N": nb,
                f"{name}_tda_err": err,
                f"{name}_dW": model.wrench_jacobian(poses),
                f"{name}_digest": np.array(robot.digest()),
            }
        )
    np.savez_compressed(out, **arrays)


if __name__ == "__main__":
    main(sys.argv[1])
