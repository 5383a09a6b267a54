"""A released cable is wound back onto its path before it is restored
(docs/control.md#wind-in), on the realistic plant: the rescue campaign's pinch 29.

A hand holds cable 6 pressed (outside RSFW_6); the retreat frees it; the drum, backdrivable
while released, is left 176 mm off its path. Restored by the fall's corrector at once,
that slack was wound in at up to 4 m/s at the torque limit and the cable snapped taut at
107 N (t_max 80 N), a tension the run without reaction never reaches.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from cdpr_ws.control import Controller, ControllerConfig
from cdpr_ws.experiments import (
    RELEASE_POSE,
    TRAP_TIME,
    Bench,
    BenchConfig,
    pinch_plan,
    pinch_run,
)
from cdpr_ws.sim import PlantConfig, mismatch_preset
from cdpr_ws.trajectory import Hold


@pytest.fixture(scope="module")
def pinch_29(craft):
    """The campaign's pinch 29 (studies/rescue_campaign.py: cable 6, outside RSFW_6, a
    held hand) under the retreat, on the realistic plant."""
    plant = replace(PlantConfig(), **mismatch_preset("realistic"))
    bench = Bench(craft, BenchConfig(plant=plant, retreat=True))
    iso = Controller(craft, Hold(RELEASE_POSE), ControllerConfig(reaction="release"))
    plan = pinch_plan(craft, 29, cable=6, inside=False, kind="held")
    assert plan is not None
    return pinch_run({"retreat": bench}, iso, 29, plan)


def test_the_freed_hand_s_cable_is_restored_without_a_snap(pinch_29):
    """The retreat frees the hand, and from the flag to the end of the run, which ends
    once the release is over (the wind-in and the fall included, before the 3 s trap),
    no tension passes t_max."""
    r = pinch_29["reactions"]["retreat"]
    assert pinch_29["dangerous"]
    assert r["released_cables"] == [6] and not r["wrong_release"]
    assert math.isfinite(r["time_to_free"]) and r["time_to_free"] <= 3.0
    assert r["end"] < r["t_detect"] + TRAP_TIME - 0.1  # ended by the release's end
    assert r["final_mode"] != "release"
    assert r["reaction_excess"] <= 0.0  # no tension over t_max from the flag on
    assert not r["over_t_max_by_reaction"]
    assert np.isfinite(r["reaction_excess"])
