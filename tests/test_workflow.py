"""The workflow API (``import tacter_ctrl as tc``): the five-line notebook flow, cheap import,
``import tacter``, bad input at the front door."""

import json
import os
import stat
import subprocess
import sys

import numpy as np
import pytest
from tolerances_ctrl import CLOSED_LOOP_MAX_M, CLOSED_LOOP_MEAN_M

import tacter_ctrl as tc
from tacter_ctrl.errors import InputError


def _near_target(sc, depth_m=36e-3):
    """A point ``depth_m`` along the entry axis: a short plan (a fast default-run flow)."""
    pose = sc.entry.base_pose(0.0, 0.0)
    return pose[:3, 3] + depth_m * pose[:3, 2]


@pytest.mark.integration
def test_notebook_flow_open_loop(tmp_path):
    """The five lines end to end (a short plan, open loop, a 5 ms rig step: the default run's
    version; closed loop to the sphenoid ostium is the slow test below)."""
    sc = tc.load_scenario("typical")
    plan = tc.plan_to(sc, _near_target(sc), time_limit=1.0)
    ex = tc.execute(plan, rig="sim", closed_loop=False, rig_options={"dt": 5e-3})
    rep = tc.report(plan, ex)
    fig = rep.plot()
    assert plan.success and ex.completed and not ex.closed_loop and rep.success
    assert len(fig.axes) == 2
    # the execution is reported in the scenario's anatomy frame, as the plan
    np.testing.assert_allclose(ex.tip_planned, plan.trajectory.tip)
    assert np.isfinite(ex.errors).all() and ex.truth == "true tip"
    assert ex.ticks > 0 and len(ex.t) == len(plan.trajectory.t)
    files = rep.write(tmp_path / "report")
    doc = json.loads((tmp_path / "report" / "report.json").read_text())
    assert doc["execution"] == json.loads(json.dumps(rep.to_json()["execution"]))
    assert doc["plan"]["target"] == "point" and set(files) >= {"plan", "report_json"}
    # every file of the folder honours the umask (mkstemp's 0600 did not)
    umask = os.umask(0)
    os.umask(umask)
    for kind, path in files.items():
        assert stat.S_IMODE(os.stat(path).st_mode) == 0o666 & ~umask, kind
    # a new part of the report is one more section: its file and its numbers by name
    from tacter_ctrl.workflow.report import EXECUTION_SECTIONS, Section, write_report

    def probe(ctx):
        path = ctx.folder / "probe.txt"
        path.write_text(str(len(ctx.execution.t)))
        return {"probe": str(path)}, {"samples": len(ctx.execution.t),
                                      "snapshots": len(ctx.snapshots)}

    more = write_report(tmp_path / "more", rep.plan_result, rep.problem, ex,
                        sections=EXECUTION_SECTIONS + (Section("probe", probe),))
    doc = json.loads((tmp_path / "more" / "report.json").read_text())
    assert doc["probe"]["samples"] == len(ex.t) and "probe_s" in doc["report"]
    assert doc["execution"]["completed"] is True and set(more) == {
        "plan", "probe", "report_json", "executed_clearance_png"}
    # the executed body's clearance (the true robot of the simulated rig) per structure: near
    # the planned closest approach, by no more than the run's largest tip error
    ec = doc["executed_clearance"]
    assert ec["source"] == "true robot (simulation)" and ec["samples"] >= 2
    planned = doc["plan"]["clearance"]["structures"]
    for name, c in ec["structures"].items():
        if c["role"] == "critical" and not planned[name]["clearance_lower_bound"]:
            assert abs(c["min_clearance_mm"] - planned[name]["clearance_mm"]) <= \
                ex.max_error * 1e3 + 0.5, name


@pytest.mark.slow
def test_notebook_flow_closed_loop_matches_execute_plan(tmp_path):
    """``tc.run`` closed loop on the default phantom meets the closed-loop targets and gives the
    same figures as the lower-level path (``execute_plan`` on a rig built by hand)."""
    from hardware.rig_config import rig_config
    from hardware.sim_rig import SimulatedRig
    from hardware.sim_tracker import SimulatedTracker
    from tacter_ctrl.control.executor import execute_plan, plan_axis_targets

    rep = tc.run("typical", "sphenoid_ostium", folder=tmp_path / "run")
    ex = rep.execution
    assert rep.success and ex.closed_loop
    assert ex.mean_error <= CLOSED_LOOP_MEAN_M and ex.max_error <= CLOSED_LOOP_MAX_M
    assert (tmp_path / "run" / "report.json").is_file()
    pb = rep.problem
    robot = pb.model.robot
    cfg = rig_config(robot)
    start, _ = plan_axis_targets(rep.plan.trajectory, cfg)
    with SimulatedRig(robot, cfg, seed=0, initial_positions=dict(
            zip(cfg.axis_names, start[0], strict=True))) as rig, \
            SimulatedTracker(rig, seed=1) as tr:
        ref = execute_plan(rep.plan, rig, pb.model, tracker=tr, scenario=pb.scenario)
    np.testing.assert_array_equal(ex.errors, ref.errors)
    # a plan loaded from its file reports the same plan numbers (problem rebuilt)
    again = tc.report(tc.load_plan(tmp_path / "run" / "plan.json"))
    assert again.to_json()["plan"]["path_length_tip_mm"] == pytest.approx(
        rep.to_json()["plan"]["path_length_tip_mm"], abs=1e-3)
    assert again.execution is None


def test_import_is_cheap_and_tacter_alias():
    code = ("import sys, tacter_ctrl, tacter; "
            "heavy = [m for m in ('numpy', 'casadi', 'ompl', 'trimesh', 'planners', 'hardware')"
            " if m in sys.modules]; "
            "assert not heavy, heavy; "
            "from tacter_ctrl.workflow import plan_to, run; "
            "assert tacter.plan_to is plan_to and tacter_ctrl.run is run; "
            "assert 'plan_to' in dir(tacter) and tacter.__version__ == tacter_ctrl.__version__; "
            "print('ok')")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr
    with pytest.raises(AttributeError, match="no attribute"):
        tc.not_a_name  # noqa: B018


def test_front_door_errors_name_the_problem(tmp_path):
    import yaml

    from tacter_ctrl.robot_file import default_robot_path

    doc = yaml.safe_load(default_robot_path().read_text())
    doc["rig"]["gear_ration"] = doc["rig"].pop("gear_ratio")       # a misspelled rig key
    bad = tmp_path / "robot.yaml"
    bad.write_text(yaml.safe_dump(doc))
    with pytest.raises(tc.TacterError, match="gear_ratio|gear_ration"):
        tc.load_robot(bad)
    with pytest.raises(InputError, match="not a shipped scenario.*typical"):
        tc.load_scenario("nowhere")
    with pytest.raises(InputError, match=r"shape \(3,\)"):
        tc.plan_to("typical", [0.0, 0.0])
    with pytest.raises(InputError, match="tolerance"):
        tc.plan_to("typical", "sphenoid_ostium", tolerance=0.0)
    from types import SimpleNamespace

    failed = SimpleNamespace(success=False, reason="timeout", trajectory=None)
    with pytest.raises(InputError, match="did not succeed.*timeout"):
        tc.execute(failed)
    planned = SimpleNamespace(success=True, trajectory=object())   # specs fail before use
    with pytest.raises(tc.TacterError, match="rig 'usb'"):
        tc.execute(planned, rig="usb")
    with pytest.raises(tc.TacterError, match="tracker 'aurora'"):
        tc.execute(planned, rig="sim", tracker="aurora")
    with pytest.raises(InputError, match="needs a tracker"):
        tc.execute(planned, rig="sim", tracker="none", closed_loop=True)
