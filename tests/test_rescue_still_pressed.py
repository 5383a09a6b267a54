"""A hand that a wrong release left pressed is seen and freed (docs/control.md#still-pressed):
one pinch of the rescue campaign, closed loop on the realistic plant (not the
controller's model), with and without the ``restored`` state's still-pressed rule.

Pinch 152 of the campaign (seed 152): a held hand on cable 1, the contact pose outside
RSFW_1. The isolation names cable 5 (cable 1's length partner); the hold pose is inside
RSFW_5, so cable 5 is released in place, and the hand stays. Without the rule the
detector re-arms with the hand in its baseline and the hand is never freed; with it,
cable 1 is released in turn, along its planned retreat, and the hand is freed.
"""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from cdpr_ws.control import Controller, ControllerConfig
from cdpr_ws.experiments import RELEASE_POSE, Bench, BenchConfig, pinch_plan, pinch_run
from cdpr_ws.sim import PlantConfig, mismatch_preset
from cdpr_ws.trajectory import Hold

SEED = 152


@pytest.fixture(scope="module")
def runs(craft):
    plant = replace(PlantConfig(), **mismatch_preset("realistic"))
    plan = pinch_plan(craft, SEED, cable=1, inside=False, kind="held")
    assert plan is not None
    iso = Controller(craft, Hold(RELEASE_POSE), ControllerConfig(reaction="release"))
    out = {}
    for name, extra in (("rule", None), ("off", {"still_pressed_time": 0.0})):
        bench = Bench(craft, BenchConfig(plant=plant, retreat=True, controller=extra))
        out[name] = pinch_run({"retreat": bench}, iso, SEED, plan)
    out["f_adm"] = bench.f_adm
    return out


def test_the_pinch_is_dangerous_and_the_first_release_wrong(runs):
    for r in (runs["rule"], runs["off"]):
        assert r["dangerous"]
        assert r["reactions"]["retreat"]["released_cables"][0] == 5


def test_without_the_rule_the_hand_stays_pressed(runs):
    o = runs["off"]["reactions"]["retreat"]
    assert o["released_cables"] == [5]
    assert math.isnan(o["time_to_free"])  # never freed
    assert o["final_hand_force"] > 2.0 * runs["f_adm"]


def test_with_the_rule_the_right_cable_is_released_and_the_hand_freed(runs):
    o = runs["rule"]["reactions"]["retreat"]
    assert o["released_cables"] == [5, 1]
    assert o["time_to_free"] < 3.0
    assert o["final_hand_force"] < 1.0
    assert not o["over_t_max_by_reaction"] and not o["left_sfw"]
