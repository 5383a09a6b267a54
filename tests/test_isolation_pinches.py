"""studies/isolation_pinches.py: what it counts, leaves out and reports (issue 22 §2)."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from .study_loader import load_study

ROOT = Path(__file__).resolve().parents[1]
RULES = ("wrench_length", "wrench", "residual")


def _script():
    return load_study("isolation_pinches")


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


def _chi(low: dict[int, float], rest: float = 50.0) -> list[float]:
    """8 misfits, ``rest`` but for cable -> value in ``low``."""
    return [low.get(j, rest) for j in range(1, 9)]


def _amb_row(cable, chi, chi50="same"):
    named = min(range(8), key=chi.__getitem__) + 1
    row = _row(cable, ([named] * 6, [cable] * 6, [cable] * 6))
    row["misfits"] = chi
    row["misfits_50ms"] = chi if chi50 == "same" else chi50
    return row


def _amb_rows():
    return [
        _amb_row(1, _chi({1: 1.0, 2: 3.0})),  # right, rho 3 (not < 3)
        _amb_row(2, _chi({2: 1.0, 6: 1.04})),  # right, rho 1.04
        # wrong: the partner 7 named, the touched 3 runner-up, rho 1.15; right at +50 ms
        _amb_row(3, _chi({7: 1.0, 3: 1.15}), _chi({3: 1.0, 7: 1.5})),
        _amb_row(4, _chi({1: 2.0, 6: 5.0, 4: 9.0})),  # wrong, rho 2.5, touched 3rd
        _amb_row(5, _chi({5: 4.0, 1: 5.0}), None),  # right, rho 1.25; no +50 ms
        {**_row(6, ([6] * 6,) * 3)},  # recorded before the misfits were
        {"cable": 7, "excluded": "never flagged"},
    ]


def test_ambiguity_counts_rho_of_right_and_wrong_picks_per_threshold():
    mod = _script()
    rows = _amb_rows()
    kept = [r for r in rows if not r.get("excluded")]
    a = mod.ambiguity(kept, "misfits", (1.05, 1.2, 1.3, 3.0))
    assert (a["n"], a["missing"], a["right"], a["wrong"]) == (5, 1, 3, 2)
    assert a["wrong_partner"] == 1 and a["wrong_runner_up"] == 1
    assert (a["agree"], a["checked"]) == (5, 5)
    q = dict(zip(a["quantiles"], a["rho_right"], strict=True))
    assert q[0.0] == pytest.approx(1.04) and q[0.5] == pytest.approx(1.25) and q[1.0] == 3.0
    assert a["rho_wrong"][0] == pytest.approx(1.15) and a["rho_wrong"][-1] == 2.5
    cols = ("ambiguous", "wrong_ambiguous", "right_ambiguous", "wrong_confident",
            "runner_up_ambiguous")  # fmt: skip
    got = {t["R"]: tuple(t[c] for c in cols) for t in a["table"]}
    assert got == {
        1.05: (1, 0, 1, 2, 0),
        1.2: (2, 1, 1, 1, 1),
        1.3: (3, 1, 2, 1, 1),
        3.0: (4, 2, 2, 0, 1),  # rho = 3 is not below R = 3
    }
    text = mod.ambiguity_markdown(a)
    assert "**n = 5** (1 kept pinches without them left out): 3 right, 2 wrong" in text
    assert "| 1.2 | 2 (40.0 %) | 1 (50.0 %) | 1 (33.3 %) | 1 (50.0 %) | 1 (50.0 %) |" in text
    assert "| 1.05 | 1 (20.0 %) | 0 (0.0 %) | 1 (33.3 %) | 2 (100.0 %) | 0 (0.0 %) |" in text


def test_ambiguity_at_50ms_uses_the_later_misfits_and_is_in_the_report():
    mod = _script()
    s = mod.summarise(_amb_rows(), RULES)
    first, late = s["ambiguity"]
    assert first["key"] == "misfits" and late["key"] == "misfits_50ms"
    assert (late["n"], late["missing"], late["right"], late["wrong"]) == (4, 2, 3, 1)
    # the recorded +50 ms pick of cable 3's pinch is the first flag's (7): not the argmin
    assert (late["agree"], late["checked"]) == (3, 4)
    r12 = next(t for t in late["table"] if t["R"] == 1.2)
    assert (r12["ambiguous"], r12["wrong_ambiguous"], r12["wrong_confident"]) == (1, 0, 1)
    text = mod.markdown(s, "python3 studies/isolation_pinches.py")
    assert "pick at the first flag" in text and "pick at +50 ms" in text
    assert mod.rho([2.0, 0.0, 5.0]) == float("inf") and mod.rho([4.0, 2.0, 3.0]) == 1.5


class _FakeIso:
    """A controller whose misfits are the tension estimate it is given."""

    def __init__(self):
        self.config = type("C", (), {"dt": 0.001, "isolation_time": 0.02})()
        self._isolation = lambda x, tau, q, tm, acc: np.asarray(tau, dtype=float).copy()

    def isolate(self, x, tau, q, tm, acc):
        return int(np.argmin(self._isolation(x, tau, q, tm, acc))) + 1


def test_misfits_are_the_causal_lowpass_the_picks_see_and_none_past_the_end():
    from cdpr_ws.experiments import isolation_picks

    mod = _script()
    rng = np.random.default_rng(3)
    n = 80
    res = SimpleNamespace(
        t=np.arange(n) * 1e-3,
        tau=np.zeros((n, 8)),
        tau_ff=rng.uniform(20, 40, (n, 8)),
        tau_measured=rng.uniform(20, 40, (n, 8)),
        q_measured=np.zeros((n, 8)),
        x_d=np.zeros((n, 6)),
    )
    iso = _FakeIso()
    chi, late, past = mod._misfits(iso, res, [20, 70, 90])
    gain = 1.0 - np.exp(-0.001 / 0.02)
    r = np.zeros(8)
    for i in range(21):
        r += gain * (res.tau_measured[i] - res.tau_ff[i] - r)
    assert chi == pytest.approx(res.tau_ff[20] + r)  # only samples up to the row
    assert past is None
    picks = isolation_picks(iso, res, 20, 50, 2)
    assert picks == [int(np.argmin(chi)) + 1, int(np.argmin(late)) + 1]
