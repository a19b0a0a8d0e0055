"""The `crane reproduce` report: its table, exit codes and files (the scenarios themselves
are tested in test_adaptive.py and test_anti_swing.py)."""

import json

import numpy as np

from runtime import reproduce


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
