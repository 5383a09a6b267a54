"""studies/isolation_pinches.py: what it counts, leaves out and reports (issue 22 §2)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
RULES = ("wrench_length", "wrench", "residual")


def _script():
    sys.path.insert(0, str(ROOT / "studies"))
    path = ROOT / "studies" / "isolation_pinches.py"
    spec = importlib.util.spec_from_file_location("isolation_pinches_under_test", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _row(cable, picks, rank=1, kind="obstacle", region="inside", force=8.0):
    return {
        "cable": cable,
        "kind": kind,
        "region": region,
        "force_at_flag": force,
        "rank": rank,
        "picks": {name: list(p) for name, p in zip(RULES, picks, strict=True)},
    }


def test_summary_counts_right_picks_per_rule_and_offset_and_leaves_out_by_reason():
    mod = _script()
    rows = [
        _row(1, ([1] * 6, [5] * 6, [5] * 6)),
        _row(2, ([6, 6, 2, 2, 2, 2], [2] * 6, [6] * 6), rank=2, kind="held"),
        _row(3, ([7] * 6, [7] * 6, [3] * 6), rank=3, region="outside", force=12.0),
        {"cable": 4, "excluded": "never flagged"},
        {"cable": 5, "excluded": "flagged before the hand came"},
        {"cable": 6, "excluded": "never flagged"},
    ]
    s = mod.summarise(rows, RULES)
    assert s["n"] == 3 and s["pinches"] == 6
    assert s["excluded"] == {"never flagged": 2, "flagged before the hand came": 1}
    assert s["right"]["wrench_length"] == [1, 1, 2, 2, 2, 2]
    assert s["right"]["wrench"] == [1] * 6
    assert s["right"]["residual"] == [1] * 6
    assert s["top2"] == 2 and s["top3"] == 3
    assert s["groups"]["held inside"] == {"n": 1, "wrench_length": 0, "wrench": 1, "residual": 0}
    conf = s["confusion"]
    assert conf[0][0] == 1 and conf[1][5] == 1 and conf[2][6] == 1
    assert sum(map(sum, conf)) == 3
    assert s["force_at_flag_median"] == 8.0
    text = mod.markdown(s, "python3 studies/isolation_pinches.py --pinches 6")
    assert "**n = 3** counted; left out: 2 never flagged, 1 flagged before the hand came" in text
    assert "| `wrench_length` | 1 (33.3 %) | 1 (33.3 %) | 2 (66.7 %) |" in text
    assert "one of the two smallest in 2 (66.7 %)" in text


def test_unknown_rule_is_refused_with_the_known_ones(capsys):
    mod = _script()
    with pytest.raises(SystemExit) as exc:
        mod.main(["--rules", "wrench,largest", "--pinches", "1"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "--rules: unknown largest" in err and "wrench_length" in err
