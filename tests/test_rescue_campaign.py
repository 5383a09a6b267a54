"""studies/rescue_campaign.py: its plan, what it counts and leaves out, the confusion
table, the report from a runs.jsonl and the docs block (issue 22 §1, §2)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from .study_loader import load_study

ROOT = Path(__file__).resolve().parents[1]


def _script():
    return load_study("rescue_campaign")


def _reaction(cable, below=0.1, free=0.5, released=(), left=False, over=False):
    return {
        "cable": cable,
        "detected": True,
        "time_to_below_f_adm": below,
        "time_to_free": free,
        "released_cables": list(released),
        "left_sfw": left,
        "over_t_max_by_reaction": over,
    }


def _pinch(i, cable, region="inside", kind="obstacle", picks=(1,), **kw):
    row = {
        "seed": i,
        "cable": cable,
        "region": region,
        "kind": kind,
        "dangerous": True,
        "flag_before_contact": False,
        "isolation": {"t_flag": 1.0, "offsets": [0.0, 0.05][: len(picks)], "picks": list(picks)},
        "reactions": {
            "stop": _reaction(cable, below=2.0, free=None),
            "release": _reaction(cable, released=[picks[0]]),
            "retreat": _reaction(cable, released=[cable], over=True),
        },
        "task_cpu": 10.0,
    }
    row.update(kw)
    return row


def test_the_plan_covers_every_cable_both_regions_and_both_kinds_in_32_pinches():
    sc = _script()
    plans = [sc.pinch_plan(i) for i in range(32)]
    combos = {(p["cable"], p["inside"], p["kind"]) for p in plans}
    assert len(combos) == 32  # 8 cables x inside/outside x obstacle/held, each once


def test_split_leaves_out_by_reason_and_counts_the_rest():
    sc = _script()
    rows = [
        _pinch(0, 1, picks=(1, 1)),
        _pinch(1, 2, picks=(5, 2)),
        _pinch(2, 3, dangerous=False),
        _pinch(3, 4, flag_before_contact=True, dangerous=False),  # one reason only
        {"seed": 4, "cable": 5, "excluded": "no pose found"},
    ]
    counted, excluded = sc.split(rows)
    assert [r["seed"] for r in counted] == [0, 1]
    assert excluded == {
        "no pose found": 1,
        "a flag before the hand came (false alarm)": 1,
        "not dangerous (≤ f_adm without reaction)": 1,
    }
    stop = sc.counts_of(counted, "stop")
    assert (stop["n"], stop["force_below_f_adm_0_5s"], stop["freed_3s"]) == (2, 0, 0)
    rel = sc.counts_of(counted, "release")
    assert (rel["freed_3s"], rel["wrong_cable"]) == (2, 1)  # pinch 1 released cable 5
    ret = sc.counts_of(counted, "retreat")
    assert (ret["wrong_cable"], ret["over_t_max_by_reaction"]) == (0, 2)


def test_confusion_table_rows_are_touched_columns_picked():
    sc = _script()
    rows = [_pinch(0, 1, picks=(1, 1)), _pinch(1, 2, picks=(5, 2)), _pinch(2, 2, picks=(2, 3))]
    rows.append(_pinch(3, 3, isolation=None))
    c = sc.confusion(rows)
    assert c["n"] == 3 and c["excluded"] == {"no flag": 1}
    assert c["table"][0][0] == 1 and c["table"][1][4] == 1 and c["table"][1][1] == 1
    assert sum(map(sum, c["table"])) == 3
    assert (c["right_at_flag"], c["right_at_50ms"], c["right_throughout"]) == (2, 2, 1)
    assert (c["n_loop"], c["loop_agrees"]) == (3, 3)  # the release's cable is picks[0]
    assert c["renames"] == 0 and c["renamed_pinches"] == 0


def test_the_retreat_s_renames_are_counted_to_and_away_from_the_touched_cable():
    sc = _script()
    rows = [_pinch(i, 2) for i in range(3)]
    rows[0]["reactions"]["retreat"]["renamed"] = [[0.9, 6, 2]]  # to the touched cable
    rows[1]["reactions"]["retreat"]["renamed"] = [[0.9, 2, 6], [0.95, 6, 3]]  # away, then
    c = sc.confusion(rows)
    assert (c["renames"], c["renamed_pinches"]) == (3, 2)
    assert (c["renames_to_touched"], c["renames_from_touched"]) == (1, 1)


def test_report_rebuilds_the_tables_from_runs_jsonl_and_writes_the_docs_block(
    tmp_path, monkeypatch, capsys
):
    sc = _script()
    out = tmp_path / "out"
    out.mkdir()
    rows = [_pinch(i, 1 + i % 8, region=("inside", "outside")[i % 2]) for i in range(4)]
    lines = [
        json.dumps({"task": ["pinch", "realistic", i], "result": r}) for i, r in enumerate(rows)
    ]
    (out / "runs.jsonl").write_text("\n".join(lines) + '\n{"task": ["pinch", "re')  # a cut line
    doc = tmp_path / "docs" / "release.md"
    doc.parent.mkdir()
    doc.write_text("a\n<!-- rescue-campaign:begin -->\nold\n<!-- rescue-campaign:end -->\nb\n")
    monkeypatch.chdir(tmp_path)
    assert sc.main(["--pinches", "4", "--out", str(out), "--report", "--docs"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["n"] == 4 and summary["meta"]["done"] == 4
    assert summary["reactions"]["retreat"]["over_t_max_by_reaction"] == 4
    assert summary["by_region"]["outside"]["stop"]["n"] == 2
    assert summary["meta"]["cpu_per_pinch"] == pytest.approx(10.0)
    text = doc.read_text()
    assert "old" not in text and text.startswith("a\n") and text.endswith("end -->\nb\n")
    assert "| retreat | 4 | 4 | 4 | 0 | 0 | 4 | 0 |" in text
    assert "| touched \\ picked |" in text and (out / "report.md").read_text() in text
    # --report did not run the campaign: no made-up wall time in the header
    assert "wall time not known" in text and "0.0 min" not in text
    assert summary["meta"]["wall_time"] is None


def _write_runs(path, rows):
    path.mkdir(parents=True)
    lines = [json.dumps({"task": ["pinch", "realistic", r["seed"]], "result": r}) for r in rows]
    (path / "runs.jsonl").write_text("\n".join(lines) + "\n")


def test_compare_counts_before_and_after_on_the_pinches_both_judge_alike(tmp_path, capsys):
    """--compare: the counts of BEFORE -> --out per reaction --out ran, over the pinches
    BEFORE counts; a pinch --out judges differently (not dangerous there) is left out of
    both sides, and one --out did not run is not compared."""
    sc = _script()
    before = [_pinch(i, 1 + i % 8) for i in range(5)]
    before[4]["dangerous"] = False  # not counted by BEFORE
    after = [_pinch(i, 1 + i % 8) for i in range(4)]  # (pinch 4 not run after)
    for r in after:
        del r["reactions"]["stop"]
        r["reactions"]["retreat"]["over_t_max_by_reaction"] = False
    after[1]["reactions"]["retreat"]["over_t_max_by_reaction"] = True
    after[2]["dangerous"] = False  # judged differently: out of both sides
    _write_runs(tmp_path / "b", before)
    _write_runs(tmp_path / "a", after)
    assert sc.main(["--out", str(tmp_path / "a"), "--compare", str(tmp_path / "b")]) == 0
    text = capsys.readouterr().out
    assert "**n = 3**" in text and "judged differently by the two runs: 1" in text
    assert "of the 4 pinches both ran" in text
    assert "| retreat | 3 → 3 | 3 → 3 | 0 → 0 | 0 → 0 | 3 → 1 | 0 → 0 |" in text
    assert "| release | 3 → 3 |" in text and "| stop |" not in text


def test_compare_counts_the_hands_still_pressed_at_the_run_s_end(tmp_path, capsys):
    """The last column: pinches whose hand force is above f_adm (19.95 N, CRAFT's cable)
    when the reaction's run ends, before and after."""
    sc = _script()
    before = [_pinch(i, 1 + i % 8) for i in range(3)]
    after = [_pinch(i, 1 + i % 8) for i in range(3)]
    for rows, forces in ((before, (30.0, 19.0, None)), (after, (30.0, 0.0, 25.0))):
        for r, f in zip(rows, forces, strict=True):
            for name in r["reactions"]:
                r["reactions"][name]["final_hand_force"] = f
    _write_runs(tmp_path / "b", before)
    _write_runs(tmp_path / "a", after)
    assert sc.main(["--out", str(tmp_path / "a"), "--compare", str(tmp_path / "b")]) == 0
    text = capsys.readouterr().out
    assert "> f_adm (19.95 N) at the run's end |" in text
    assert "| retreat | 3 → 3 | 3 → 3 | 0 → 0 | 0 → 0 | 3 → 3 | 1 → 2 |" in text


def test_compare_writes_the_docs_block_it_is_told(tmp_path, monkeypatch, capsys):
    """--compare --docs --block NAME writes the table between NAME's markers of
    docs/release.md and leaves the other blocks alone; a block it lacks is an error."""
    sc = _script()
    runs = [_pinch(i, 1 + i % 8) for i in range(3)]
    _write_runs(tmp_path / "b", runs)
    _write_runs(tmp_path / "a", runs)
    (tmp_path / "docs").mkdir()
    doc = tmp_path / "docs" / "release.md"
    old = "<!-- rescue-compare:begin -->\nOLD\n<!-- rescue-compare:end -->\n"
    doc.write_text(old + "<!-- other:begin -->\n<!-- other:end -->\n")
    monkeypatch.chdir(tmp_path)
    argv = ["--out", "a", "--compare", "b", "--docs", "--block", "other"]
    assert sc.main(argv) == 0
    text = doc.read_text()
    assert text.startswith(old)
    block = text.split("<!-- other:begin -->")[1].split("<!-- other:end -->")[0]
    assert "**n = 3**" in block and "| retreat | 3 → 3 |" in block
    with pytest.raises(SystemExit, match="no <!-- missing:begin -->"):
        sc.main([*argv[:-1], "missing"])
    capsys.readouterr()


def test_docs_release_md_has_the_campaign_s_markers():
    text = (ROOT / "docs" / "release.md").read_text()
    assert text.count("<!-- rescue-campaign:begin -->") == 1
    assert text.count("<!-- rescue-campaign:end -->") == 1
    assert "studies/rescue_campaign.py" in text


def test_docs_release_md_has_the_compare_markers_with_a_generated_table():
    text = (ROOT / "docs" / "release.md").read_text()
    assert text.count("<!-- rescue-compare:begin -->") == 1
    assert text.count("<!-- rescue-compare:end -->") == 1
    block = text.split("<!-- rescue-compare:begin -->")[1].split("<!-- rescue-compare:end -->")[0]
    assert "--compare out/rescue_campaign" in block and "| retreat |" in block


def test_a_bad_reaction_is_one_line_and_exit_2(capsys):
    with pytest.raises(SystemExit) as e:
        _script().main(["--reactions", "stop,hover", "--report"])
    assert e.value.code == 2 and "unknown hover" in capsys.readouterr().err


def test_the_isolation_table_names_the_rule_the_pinches_ran_with():
    """The rule recorded per pinch heads the isolation table; pinches from before it was
    recorded are named by the default at report time, and say so."""
    sc = _script()
    rows = [_pinch(i, 1 + i % 8, isolation_rule="wrench") for i in range(3)]
    assert sc._isolation_rule(rows) == "wrench"
    mixed = [*rows, _pinch(9, 2)]
    assert sc._isolation_rule(mixed) == "wrench / wrench_length, the default at report time"


@pytest.mark.parametrize(
    ("argv", "says"),
    [
        (["--pinches", "3", "--only", "1,5"], "indices must be in 0..2"),
        (["--only", "a,b"], "expected comma-separated pinch indices"),
        (["--controller", "no_such_field=1"], "expected KEY=VALUE with a ControllerConfig"),
    ],
)
def test_bad_only_or_controller_is_one_line_and_exit_2(argv, says, capsys):
    with pytest.raises(SystemExit) as e:
        _script().main([*argv, "--report"])
    assert e.value.code == 2 and says in capsys.readouterr().err


def test_only_runs_the_pinches_it_names_with_the_overrides(tmp_path, monkeypatch):
    """--only I,J and --controller KEY=VALUE: the tasks handed to the pool are those
    pinches, each carrying the ControllerConfig override to its benches."""
    sc = _script()
    seen = []
    monkeypatch.setattr(sc.sc, "run_pool", lambda path, todo, work, jobs, what: seen.extend(todo))
    monkeypatch.setattr(sc, "report", lambda *a: {})
    argv = ["--pinches", "8", "--only", "5,2,5", "--controller", "still_pressed_time=0",
            "--out", str(tmp_path), "--reactions", "retreat"]  # fmt: skip
    assert sc.main(argv) == 0
    assert [t[2] for t in seen] == [2, 5]
    assert all(t[5] == (("still_pressed_time", 0),) and t[4] == ("retreat",) for t in seen)


def test_a_resume_with_other_controller_overrides_is_refused(tmp_path, monkeypatch):
    """Finished pinches record their --controller; a resume into the same --out with
    other overrides stops with a message, before running anything."""
    sc = _script()
    rows = [_pinch(i, 1 + i % 8) for i in range(2)]
    for r in rows:
        r["controller"] = {"still_pressed_time": 0}
    _write_runs(tmp_path / "c", rows)
    monkeypatch.setattr(sc.sc, "run_pool", lambda *a: pytest.fail("ran"))
    with pytest.raises(SystemExit, match=r"pinch 0 \(and 1 more\) ran with --controller"):
        sc.main(["--pinches", "4", "--out", str(tmp_path / "c")])
