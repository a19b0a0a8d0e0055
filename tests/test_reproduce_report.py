"""The `crane reproduce` report: its table, exit codes and files (the scenarios themselves
are tested in test_adaptive.py and test_anti_swing.py)."""

import json

import numpy as np

from runtime.experiments import reproduce


def test_unknown_scenario_is_refused_by_name(capsys):
    assert reproduce.main(["C9"]) == 2
    assert "C9" in capsys.readouterr().err


def test_table_json_and_exit_code_follow_the_rows(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rows = {
        "P": lambda: reproduce.Row("P row", "seed says", "we say", True),
        "F": lambda: reproduce.Row("F row", "seed says", "we say", False),
    }
    monkeypatch.setattr(reproduce, "SCENARIOS", rows)
    assert reproduce.main(["P"]) == 0
    assert reproduce.main(["P", "F"]) == 1
    saved = json.loads((tmp_path / "runs/reproduce/results.json").read_text())
    assert [(r["scenario"], r["passed"]) for r in saved] == [("P row", True), ("F row", False)]


def test_plots_are_written_as_png(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    path = reproduce._plot("x", "title", {"a": (np.sin(np.arange(300) / 30), "panel")}, "mrad")
    assert (tmp_path / path).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_random_paths_are_seeded_and_stay_in_the_surveyed_workspace():
    a = [reproduce.random_path(np.random.default_rng(7), planar=False) for _ in range(2)]
    assert a[0] == a[1]
    planar = reproduce.random_path(np.random.default_rng(7), planar=True)
    assert all(p[0] == 0.0 for p in planar)
    for slew, main, knuckle in a[0][:-1]:
        for name, value in (("slew", slew), ("main", main), ("knuckle", knuckle)):
            lo, hi = reproduce.SURVEY_RANGES[name]
            assert lo <= value <= hi
    home = reproduce.start_of("reproduce_c2")  # back to the scenario's start pose
    assert a[0][-1] == [home[k] for k in ("slew", "main", "knuckle")]


def test_survey_refuses_a_count_below_one_and_writes_nothing(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert reproduce.main(["--survey", "0"]) == 2
    assert "--survey" in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()


def test_survey_anti_swing_lowers_the_swing_on_random_paths(tmp_path, monkeypatch, capsys):
    """On a seeded random path each, the 2D and the 3D anti-swing lower every swing angle's
    RMS, the forced-swing floor lies below the uncontrolled swing, and the rows are saved."""
    monkeypatch.chdir(tmp_path)
    assert reproduce.main(["--survey", "1", "--seed", "3", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["controller"] for r in rows] == ["anti_swing_2d", "anti_swing_3d_pf"]
    for row in rows:
        for angle in ("alpha", "beta") if row["controller"] == "anti_swing_3d_pf" else ("alpha",):
            a = row[angle]
            assert a["ours_mrad"] < 0.8 * a["none_mrad"], (row["points"], angle)
            assert a["floor_mrad"] < a["none_mrad"]
    assert json.loads((tmp_path / "runs/reproduce/survey.json").read_text()) == rows
