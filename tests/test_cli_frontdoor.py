"""The CLI as a new user tries it (issue 15): negative vectors, a target in metres by
mistake, ``ik --free base_insertion``. Subprocesses with the exact input."""

import json
import os
import subprocess
import sys

import pytest

from tacter_ctrl.cli.args import NEGATIVE_VECTOR, units_hint


def tacter(*args, timeout=120):
    env = {**os.environ, "TACTER_CODEGEN": "0"}
    return subprocess.run([sys.executable, "-m", "tacter_ctrl.cli.main", *args],
                          capture_output=True, text=True, timeout=timeout, env=env)


def test_ik_negative_target_parses():
    r = tacter("ik", "--target", "-5,0,50", "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["target_mm"] == [-5.0, 0.0, 50.0] and d["reachable"]
    assert "Traceback" not in r.stderr


def test_target_in_metres_gets_a_units_hint():
    r = tacter("ik", "--target", "0.002,0,0.05")
    assert r.returncode == 1                       # unreachable as given, not an error
    assert "Traceback" not in r.stderr
    assert "every component is below 1 mm" in r.stderr and "--target 2,0,50" in r.stderr


@pytest.mark.parametrize("extra", [(), ("--insertion-range", "0,40")])
def test_ik_free_base_insertion_is_sane_and_quiet(extra):
    r = tacter("ik", "--target", "0,0,50", "--free", "base_insertion", *extra, "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["reachable"] and abs(d["base_insertion_mm"] - 20.0) < 1e-6
    assert 0 < d["iterations"] < 1000 and d["starts"] >= 1
    assert "CasADi" not in r.stderr and "WARNING" not in r.stderr, r.stderr


def test_ik_two_free_base_axes_is_quiet_and_says_unreachable():
    r = tacter("ik", "--target", "2,0,50", "--free", "base_insertion,base_roll", "--json")
    assert r.returncode == 1
    d = json.loads(r.stdout)
    assert not d["reachable"] and abs(d["tip_error_mm"] - 2.0) < 1e-3
    assert 0 <= d["iterations"] < 1000
    assert "CasADi" not in r.stderr and "WARNING" not in r.stderr, r.stderr


@pytest.mark.parametrize("text", ["-5,0,50", "-0.1,0,0", "-1e-3,2,3", "-5", "-.5,1"])
def test_negative_vector_pattern_matches_vectors(text):
    assert NEGATIVE_VECTOR.match(text)


@pytest.mark.parametrize("text", ["-x", "--json", "-o", "-5a", "-,1"])
def test_negative_vector_pattern_leaves_options(text):
    assert not NEGATIVE_VECTOR.match(text)


def test_execute_and_teleop_parsers_take_negative_values():
    from tacter_ctrl.cli.main import build_parser

    p = build_parser()
    a = p.parse_args(["teleop", "--insertion", "-5", "--translation", "-0.5"])
    assert a.insertion == -5.0 and a.translation == -0.5
    a = p.parse_args(["execute", "plan.json", "--seed", "-1", "--json"])
    assert a.seed == -1 and a.json


def test_units_hint_only_for_all_small_components():
    assert units_hint((0.002, 0, 0.05), "--target")
    assert units_hint((0, 0, 0), "--target") is None
    assert units_hint((-5, 0, 50), "--target") is None
    assert units_hint((0.5, 0.2, 1.0), "--target") is None


def test_version_and_negative_vectors_on_every_command(tmp_path):
    import tacter_ctrl

    r = subprocess.run([sys.executable, "-m", "tacter_ctrl.cli.main", "--version"],
                       capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 0 and r.stdout.strip() == f"tacter {tacter_ctrl.__version__}"
    r = subprocess.run([sys.executable, "-m", "tacter_ctrl.cli.main", "fk", "--tip-force",
                        "-0.01,0,0", "--json"], capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["tip_position_mm"][0] < 0      # pushed toward -x


# ------------------------------------------------------------- plans for another robot/scenario
def _tiny_plan(model, path, **hashes):
    """A three-sample plan (0.4 s, a small outer stroke) for the shipped robot and phantom,
    with the given content hashes (default: the true ones)."""
    import numpy as np

    from tacter_ctrl.anatomy import load_scenario, shipped_scenario
    from tacter_ctrl.plans import Plan, PlanStats, save_plan
    from tacter_ctrl.plans.build import trajectory_from_strokes
    from tacter_ctrl.plans.identity import robot_sha256, scenario_sha256

    sc_path = shipped_scenario("typical")
    strokes = np.zeros((3, model.n_t))
    strokes[:, 0] = [0.0, 5e-6, 1e-5]
    tr = trajectory_from_strokes(model, [0.0, 0.2, 0.4], strokes, np.zeros(3))
    true = {"robot_sha256": robot_sha256(model.robot.source),
            "scenario_sha256": scenario_sha256(load_scenario(sc_path))}
    plan = Plan(scenario=str(sc_path), target_name="point", target_point=tr.tip[-1],
                robot_file=str(model.robot.source), planner="test", seed=0, success=True,
                stats=PlanStats(), trajectory=tr, **{**true, **hashes})
    save_plan(plan, path)
    return path


@pytest.mark.parametrize("field, what", [("robot_sha256", "robot file"),
                                         ("scenario_sha256", "scenario")])
def test_execute_refuses_a_plan_for_another_robot_or_scenario(model, tmp_path, field, what):
    plan = _tiny_plan(model, tmp_path / "plan.json", **{field: "0" * 64})
    r = tacter("execute", str(plan), "--open-loop", "--no-tracker")
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert f"the plan was made for another {what}" in r.stderr
    assert "sha256 000000000000" in r.stderr and "--force" in r.stderr


def test_execute_force_runs_it_with_a_warning(model, tmp_path):
    plan = _tiny_plan(model, tmp_path / "plan.json", robot_sha256="0" * 64)
    r = tacter("execute", str(plan), "--open-loop", "--no-tracker", "--force", "--json")
    assert r.returncode == 0, r.stderr
    assert "warning: the plan was made for another robot file" in r.stderr
    assert "running it anyway (--force)" in r.stderr and json.loads(r.stdout)["completed"]


def test_a_plan_file_from_before_the_hashes_loads_and_is_not_refused(model, tmp_path):
    from tacter_ctrl.plans import load_plan
    from tacter_ctrl.plans.identity import check_plan_matches

    path = _tiny_plan(model, tmp_path / "plan.json")
    doc = json.loads(path.read_text())
    assert doc["robot_file_sha256"] == load_plan(path).robot_sha256 is not None
    del doc["robot_file_sha256"], doc["scenario_sha256"]     # as older tacter wrote it
    path.write_text(json.dumps(doc))
    old = load_plan(path)
    assert old.robot_sha256 is None and old.scenario_sha256 is None
    said = []
    check_plan_matches(old, robot_path=model.robot.source, warn=said.append)
    assert said == [f"the plan stores no robot file hash (written by an older tacter): not "
                    f"checked against {model.robot.source}"]
    doc["robot_file_sha256"] = "not-a-hash"
    path.write_text(json.dumps(doc))
    with pytest.raises(Exception, match="robot_file_sha256: expected a SHA-256 hex digest"):
        load_plan(path)
