"""studies/rescue_compare.py: the rescue counts from a simulate JSON, by their definition."""

from __future__ import annotations

import json

import pytest

from .study_loader import load_study


def _script():
    return load_study("rescue_compare")


def _run(seed, half, final, cables, peak, cable=1):
    return {
        "seed": seed,
        "cable": cable,
        "time_to_half_f_adm": half,
        "final_hand_force": final,
        "released_cables": cables,
        "max_hand_force": peak,
    }


def test_counts_follow_their_definitions():
    data = {
        "f_adm": 20.0,
        "outcomes": [
            _run(0, 0.5, 0.99, [1], 19.0),  # within 0.5 s (inclusive), freed, below f_adm
            _run(1, 0.51, 1.0, [1], 20.5),  # within 1 s only; 1.0 N is not freed
            _run(2, float("nan"), 0.0, [5], 30.0),  # never under f_adm/2; another cable
            _run(3, None, 2.0, [], 10.0),  # no release at all is not another cable
        ],
    }
    c = _script().counts(data)
    assert (c["n"], c["half_0_5s"], c["half_1s"], c["freed_end"]) == (4, 1, 2, 2)
    assert (c["wrong_cable"], c["above_f_adm"], c["max_force"]) == (1, 2, 30.0)
    assert c["below_f_adm_0_5s"] is None and c["freed_3s"] is None  # an older JSON


def test_the_rescue_figure_s_counts_where_the_runs_have_its_times():
    runs = [_run(0, 0.5, 0.5, [1], 19.0), _run(1, 0.9, 5.0, [1, 4], 25.0)]
    runs[0].update(time_to_below_f_adm=0.5, time_to_free=2.9, detected=True)
    runs[1].update(time_to_below_f_adm=0.6, time_to_free=None, detected=True)
    c = _script().counts({"f_adm": 20.0, "outcomes": runs})
    assert (c["below_f_adm_0_5s"], c["freed_3s"], c["wrong_cable"]) == (1, 1, 1)
    assert "| 1 | 1 |" in _script().table([("x", c)])


def test_files_with_other_seeds_are_refused(tmp_path, capsys):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    a.write_text(json.dumps({"f_adm": 20.0, "outcomes": [_run(0, 0.1, 0.0, [1], 5.0)]}))
    b.write_text(json.dumps({"f_adm": 20.0, "outcomes": [_run(1, 0.1, 0.0, [1], 5.0)]}))
    with pytest.raises(SystemExit) as e:
        _script().main([f"before={a}", f"after={b}"])
    assert e.value.code == 2 and "different seeds" in capsys.readouterr().err
