"""Issue 9 acceptance: the paper13 protocol end to end on the simulated rig (CLI), and
calibration on its log recovering the simulated rig's known true parameters."""

import csv
import json
import math

import numpy as np
import pytest
import tolerances_exp as tol

from hardware.plants import TruthPerturbation
from tacter_ctrl.cli.main import main
from tacter_ctrl.experiments.calibration import calibrate, format_parameters
from tacter_ctrl.experiments.records import load_recording
from tacter_ctrl.robot_file import load_robot


@pytest.fixture(scope="module")
def robot():
    return load_robot(None)


def _protocol(out, *extra):
    rc = main(["experiment", "--protocol", "paper13", "--rig", "sim", "--sim-dt-ms", "10",
               *extra, "--sim-ideal-sensors", "--seed", "5", "-o", str(out)])
    assert rc == 0
    return out


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """The whole protocol through the CLI (13 configurations, the paper's 15 steps): 30-60 s
    of simulation, so the tests that need it (the table of every group, calibration) are in
    the slow tier; the default run has the three-configuration run below."""
    return _protocol(tmp_path_factory.mktemp("paper13"))


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    """Three configurations (outer straight, outer bent, inner alone), 12 steps."""
    return _protocol(tmp_path_factory.mktemp("paper13_short"), "--configs",
                     "OS-IF-L,OB-IF-R,IO-L", "--steps", "12")


@pytest.mark.integration
def test_short_protocol_writes_table_plot_log_and_stops(short_run):
    text = (short_run / "validation_table.txt").read_text()
    assert "Outer Straight" in text and "Outer Bent" in text and "Inner robot alone" in text
    rows = list(csv.DictReader((short_run / "validation_table.csv").open()))
    groups = {(r["outer"], r["inner"]): r for r in rows}
    for key in (("OS", "IF"), ("OB", "IF")):
        g = groups[key]
        assert int(g["poses"]) >= 5
        assert 0 < float(g["mean_mm"]) <= float(g["max_mm"]) < 20
    png = short_run / "tip_paths.png"
    assert png.stat().st_size > 10_000 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    summary = json.loads((short_run / "summary.json").read_text())
    stops = summary["stops"]
    outer = [s for s in stops if s["axis"] == "outer"]
    assert len(outer) == 1 and len(stops) == 1 + 3
    assert outer[0]["reason"] == "tension ceiling" and 0 < outer[0]["reached_mm"] < 7.0
    assert outer[0]["tension_n"] < 7.7
    assert (short_run / "experiment_steps.json").is_file()
    rec = load_recording(short_run / "experiment.mcap", load_robot(None))
    assert {st.config for st in rec.steps} == {"OS-IF-L", "OB-IF-R", "IO-L"}
    assert len(rec.steps) >= sum(int(r["poses"]) for r in rows)   # + start and unload steps


@pytest.mark.parametrize("steps", [3, pytest.param(4, marks=pytest.mark.slow), 8])
def test_outer_bent_series_recovers_from_the_ceiling_stop(tmp_path, steps):
    # Issue 13: with 3 or 4 steps the first outer step passes the ceiling (~1.1 mm) and the
    # rig's predictive stop trips; the runner clears it and backs the tendon off, which used
    # to re-trip the ceiling and end the run in a TENSION_LIMIT hold (exit 2). With 8 steps
    # the runner's own prediction (from the released pose and the first step) stops first.
    # (4 steps takes the path of 3, so it is in the slow tier.)
    out = _protocol(tmp_path / "out", "--configs", "OB-IF-R", "--steps", str(steps),
                   "--no-unload")
    stops = {s["axis"]: s for s in json.loads((out / "summary.json").read_text())["stops"]}
    assert set(stops) == {"outer", "inner_right"}
    assert stops["outer"]["reached_mm"] < 7.0 / steps * 2
    if steps == 8:
        assert stops["outer"]["reason"] == "tension ceiling" and stops["outer"]["steps"] == 1
    assert stops["inner_right"]["steps"] >= 1


@pytest.fixture(scope="module")
def result(run_dir, robot):
    rec = load_recording(run_dir / "experiment.mcap", robot)
    return calibrate([rec], robot)


@pytest.mark.slow
@pytest.mark.integration
def test_protocol_writes_table_plot_and_log(run_dir):
    text = (run_dir / "validation_table.txt").read_text()
    assert "Outer Straight" in text and "Outer Bent" in text and "Inner robot alone" in text
    rows = list(csv.DictReader((run_dir / "validation_table.csv").open()))
    groups = {(r["outer"], r["inner"]): r for r in rows}
    for o in ("OS", "OB"):
        for i in ("IN", "IH", "IF"):
            g = groups[(o, i)]
            assert int(g["poses"]) >= 8
            assert 0 < float(g["mean_mm"]) <= float(g["max_mm"]) < 20
    # translated farther out, the nominal model (inner E 30 % off) is worse: the paper's trend
    assert float(groups[("OS", "IF")]["mean_mm"]) > float(groups[("OS", "IN")]["mean_mm"])
    png = run_dir / "tip_paths.png"
    assert png.stat().st_size > 10_000 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    summary = json.loads((run_dir / "summary.json").read_text())
    stops = summary["stops"]
    outer = [s for s in stops if s["axis"] == "outer"]
    assert len(outer) == 6 and len(stops) == 6 + 13
    for s in outer:      # 7 mm is out of reach under the 7.7 N ceiling; said so
        assert s["reason"] == "tension ceiling" and 0 < s["reached_mm"] < 7.0
        assert s["tension_n"] < 7.7
    assert "tension ceiling" in text and any("29.90" in n for n in summary["notes"])
    assert (run_dir / "experiment_steps.json").is_file()


@pytest.mark.slow
def test_calibration_recovers_the_true_parameters(result, robot):
    print(format_parameters(result))
    truth = TruthPerturbation()
    es, os_ = dict(truth.youngs_modulus_scale), dict(truth.tendon_offset_scale)
    for name in ("inner",):
        assert result.value(f"youngs_modulus.{name}") == pytest.approx(es[name],
                                                                       rel=tol.INNER_REL)
    for name in ("inner_left", "inner_right"):
        assert result.value(f"tendon_offset.{name}") == pytest.approx(os_[name],
                                                                      rel=tol.INNER_REL)
        assert abs(result.value(f"tendon_compliance.{name}") - 25e-6) < tol.INNER_COMPLIANCE
        assert abs(result.value(f"friction.{name}") - 0.06) < tol.FRICTION
    for k, ax in enumerate("xyz"):
        assert abs(result.value(f"base_offset.{ax}") - truth.base_offset[k]) < tol.BASE_OFFSET
    assert abs(result.value("base_roll") - truth.base_roll) < tol.BASE_ANGLE
    for k, ax in enumerate("xy"):
        assert abs(result.value(f"base_tilt.{ax}") - truth.base_tilt[k]) < tol.BASE_ANGLE
    # weakly identified outer robot: consistent with its own uncertainty
    for name, true in (("youngs_modulus.outer", es["outer"]),
                       ("tendon_offset.outer", os_["outer"]),
                       ("tendon_compliance.outer", 25e-6)):
        assert abs(result.value(name) - true) <= tol.K_SIGMA * result.std(name), name
    assert np.all(result.std_errors > 0) and np.all(np.isfinite(result.covariance))
    assert result.success


@pytest.mark.slow
def test_calibration_cuts_held_out_error(result):
    assert set(result.test).isdisjoint(result.train) and len(result.test) == 6
    before, after = result.before.overall_mean, result.after.overall_mean
    assert before > tol.MIN_BEFORE
    assert result.held_out_reduction >= tol.MIN_REDUCTION, (before, after)
    for key, g in result.before.groups.items():
        assert result.after.groups[key].mean < g.mean


@pytest.mark.slow
def test_calibrate_cli_writes_a_loadable_robot(run_dir, tmp_path, capsys):
    out = tmp_path / "robot_calibrated.yaml"
    rc = main(["calibrate", "--data", str(run_dir / "experiment.mcap"), "--params",
               "youngs_modulus.inner,tendon_offset,base_offset,base_roll,base_tilt,friction",
               "-o", str(out)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "Before calibration (held-out poses" in text and "After calibration" in text
    cal = load_robot(out)
    assert cal.tubes[1].youngs_modulus == pytest.approx(70e9, rel=tol.INNER_REL)
    assert cal.tubes[0].youngs_modulus == load_robot(None).tubes[0].youngs_modulus
    assert cal.tendons[1].offset == pytest.approx(0.725e-3 * 1.06, rel=tol.INNER_REL)
    side = json.loads(out.with_name("robot_calibrated.calibration.json").read_text())
    roll = side["parameters"]["base_roll"]
    assert roll["unit"] == "deg" and abs(roll["value"] - 1.5) < math.degrees(tol.BASE_ANGLE)
    assert not list(tmp_path.glob(".*.tmp"))


@pytest.mark.slow
def test_calibrate_cli_bad_parameter(run_dir, tmp_path, capsys):
    rc = main(["calibrate", "--data", str(run_dir), "--params", "stiffness", "-o",
               str(tmp_path / "x.yaml")])
    assert rc == 2
    err = capsys.readouterr().err
    assert "unknown parameter 'stiffness'" in err and "youngs_modulus" in err
    assert not (tmp_path / "x.yaml").exists()
