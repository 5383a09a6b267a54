"""studies/bench_control.py's still-pressed kind (issue 21 §7): the loop it times is the
step that starts a second release from ``restored``, and nothing else."""

from __future__ import annotations

import numpy as np

from cdpr_ws.control import Controller, ControllerConfig
from cdpr_ws.experiments import RELEASE_POSE
from cdpr_ws.trajectory import Hold

from .study_loader import load_study


def test_the_still_start_loop_times_cable_2_s_release_from_restored(craft):
    bench = load_study("bench_control")
    assert "still_start" in dict(bench.KINDS)
    pose = np.array(RELEASE_POSE)
    ctrl = Controller(craft, Hold(pose), ControllerConfig(reaction="release", saturation_samples=0))
    seen = []
    ctrl.fsm.on_change = lambda a, e, b: seen.append((a, e, b))
    noise = np.random.default_rng(0).normal(0.0, 0.5, (4096, craft.m))
    stub = bench._forced(ctrl)
    got = bench._still_loop(ctrl, stub, bench._bent_sample(craft, pose, 0) + noise, 2, 50)
    assert len(got) == 2 and all(0.0 < g < 1.0 for g in got)  # two thread-CPU times [s]
    assert seen.count(("restored", "release", "release_decel")) == 2
    assert stub.press is None  # the bench's own detector decision is given back
