"""tacter plan / run / demo end to end (in process)."""

from __future__ import annotations

import json

import pytest

from tacter_ctrl.cli.main import main
from tacter_ctrl.plans import load_plan


def test_plan_cli_json(tmp_path, capsys):
    out = tmp_path / "plan.json"
    rc = main(["plan", "--scenario", "narrow", "--target", "sphenoid_ostium", "-o", str(out),
               "--seed", "3", "--json"])
    assert rc == 0
    s = json.loads(capsys.readouterr().out)
    assert s["success"] and s["verified"]
    for key in ("planning_time_s", "path_length_tip_mm", "min_clearance_mm",
                "follow_leader_deviation_mm"):
        assert key in s
    assert set(s["min_clearance_mm"]) == {"free_space", "wall", "critical"}
    assert load_plan(out).success


def test_plan_cli_point_target_and_errors(tmp_path, capsys):
    out = tmp_path / "p.json"
    assert main(["plan", "--scenario", "typical", "--target", "4.8,-59.891,31.844", "-o",
                 str(out)]) == 0
    assert "follow-the-leader deviation" in capsys.readouterr().out
    assert main(["plan", "--scenario", "typical", "--target", "nowhere", "-o", str(out)]) == 2
    assert "unknown target" in capsys.readouterr().err
    assert main(["plan", "--scenario", "typical", "--target", "500,0,0", "-o", str(out)]) == 2
    assert "outside the planning bounds" in capsys.readouterr().err
    rc = main(["plan", "--scenario", "typical", "--target", "prepontine_cistern", "-o",
               str(out)])
    assert rc == 1
    assert "unreachable" in capsys.readouterr().out


@pytest.mark.integration
def test_demo_end_to_end(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--fast", "-o", str(out)]) == 0
    text = capsys.readouterr()
    assert "report:" in text.out and str(out) in text.err
    for f in ("plan.json", "tip_path.png", "clearance.png", "actuators.png", "scene.glb",
              "report.json", "report.html"):
        assert (out / f).stat().st_size > 0, f
    rep = json.loads((out / "report.json").read_text())
    assert rep["plan"]["success"]
    assert "final_error_mm" in rep["execution"]


def _truncate(doc, n: int, k: int):
    """The plan file with every per-sample array cut to its first ``k`` of ``n`` samples."""
    if isinstance(doc, dict):
        return {key: _truncate(v, n, k) for key, v in doc.items()}
    if isinstance(doc, list) and len(doc) == n:
        return doc[:k]
    return doc


def _plan(tmp_path, capsys, fraction=1.0):
    out = tmp_path / "plan.json"
    assert main(["plan", "--scenario", "narrow", "--target", "sphenoid_ostium", "-o",
                 str(out), "--seed", "3"]) == 0
    capsys.readouterr()
    if fraction < 1:
        doc = json.loads(out.read_text())
        n = doc["trajectory"]["n_samples"]
        k = max(int(n * fraction), 2)
        doc = _truncate(doc, n, k)
        doc["trajectory"]["n_samples"] = k
        out.write_text(json.dumps(doc))
    return out


_REPORT_KEYS = ("final_error_mm", "mean_error_mm", "max_error_mm", "max_tick_error_mm",
                "slowdown", "duration_s", "closed_loop", "completed", "notes")


@pytest.mark.integration
def test_plan_then_execute_cli_contract(tmp_path, capsys):
    """``tacter plan`` then ``tacter execute plan.json --open-loop --json`` on the plan's
    first sixth: the JSON report's contract and the plan's scenario loaded for the run. (The
    closed loop through the CLI is the slow test below: its start hold alone is 1200 ticks;
    closed-loop accuracy in the default run: ``test_ctrl_execute.py``, the fixture in
    anatomy: ``test_ctrl_teleop.py``.)"""
    out = _plan(tmp_path, capsys, 1 / 6)
    assert main(["execute", str(out), "--open-loop", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    for key in _REPORT_KEYS:
        assert key in rep, key
    assert not rep["closed_loop"] and rep["completed"]
    assert rep["samples"] == json.loads(out.read_text())["trajectory"]["n_samples"]
    assert not any("could not be loaded" in n for n in rep["notes"])


@pytest.mark.slow
@pytest.mark.integration
def test_plan_then_execute_closed_loop_cli(tmp_path, capsys):
    """``tacter plan`` then ``tacter execute plan.json --closed-loop``: the JSON report's
    contract, the closed-loop targets, and the plan's anatomy in the loop (virtual fixture:
    the controller's clearance is finite)."""
    from tolerances_ctrl import CLOSED_LOOP_MAX_M, CLOSED_LOOP_MEAN_M

    out = _plan(tmp_path, capsys)
    assert main(["execute", str(out), "--closed-loop", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    for key in _REPORT_KEYS:
        assert key in rep, key
    assert rep["closed_loop"] and rep["completed"]
    assert rep["mean_error_mm"] <= CLOSED_LOOP_MEAN_M * 1e3, rep
    assert rep["max_error_mm"] <= CLOSED_LOOP_MAX_M * 1e3, rep
    assert not any("could not be loaded" in n for n in rep["notes"])
    assert any("start hold" in n for n in rep["notes"])
