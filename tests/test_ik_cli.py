"""``tacter ik`` and ``tacter workspace`` end to end (in-process, through the dispatcher)."""

import csv
import json

import numpy as np
import pytest

from tacter_ctrl.cli.main import main

KEYS = {"reachable", "tip_error_mm", "tip_position_mm", "tensions_n", "translations_mm",
        "rotations_deg", "base_insertion_mm", "base_roll_deg", "solve_time_ms", "iterations"}


def test_ik_json_round_trip(capsys, model):
    act = model.actuation(tensions={"outer": 3.0, "inner_right": 2.0},
                          translations={"inner": 0.02}, base_roll=0.8)
    tip = model.solve(act, nodes=False).tip_position * 1e3
    # negative first value: pass as --target=X,Y,Z so argparse does not read it as a flag
    rc = main(["ik", "--target=" + ",".join(f"{v:.9f}" for v in tip), "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert KEYS <= set(out)
    assert out["reachable"] is True
    assert out["tip_error_mm"] < 1e-5
    t = out["tensions_n"]
    got = model.actuation(tensions=t,
                          translations={"inner": out["translations_mm"]["inner"] * 1e-3},
                          base_roll=np.radians(out["base_roll_deg"]))
    assert np.allclose(model.solve(got, nodes=False).tip_position * 1e3, tip, atol=1e-5)
    assert min(t["inner_left"], t["inner_right"]) == 0.0


def test_ik_unreachable_exit_1(capsys):
    rc = main(["ik", "--target", "0,0,-20", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 1
    assert out["reachable"] is False
    assert out["tip_error_mm"] > 40


def test_ik_free_subset_and_direction(capsys):
    rc = main(["ik", "--target", "3,0,50", "--free", "tensions,translations",
               "--direction", "0,0,1", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and out["base_roll_deg"] == 0.0
    assert "direction_error_deg" in out


@pytest.mark.parametrize("argv, match", [
    (["ik", "--target", "nan,0,40"], "--target"),
    (["ik", "--target", "1,2"], "--target"),
    (["ik", "--target", "1,0,40", "--free", "tensions,elbow"], "unknown input 'elbow'"),
    (["ik", "--target", "1,0,40", "--insertion-range", "5,0"], "contradictory"),
])
def test_ik_bad_input_exit_2(capsys, argv, match):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert match in err and "Traceback" not in err


def test_workspace_writes_csv_and_plots(tmp_path, capsys):
    rc = main(["workspace", "-o", str(tmp_path), "--samples", "2000"])
    assert rc == 0
    printed = capsys.readouterr().out
    for name in ("workspace_points.csv", "workspace_plane.png", "workspace_3d.png"):
        f = tmp_path / name
        assert f.is_file() and f.stat().st_size > 1000
        assert str(f) in printed
    with open(tmp_path / "workspace_points.csv") as fh:
        rows = list(csv.DictReader(fh))
    sets = {r["set"] for r in rows}
    assert sets == {"plane", "roll"}
    z = np.array([float(r["z_mm"]) for r in rows])
    y_plane = np.array([float(r["y_mm"]) for r in rows if r["set"] == "plane"])
    assert np.all(np.abs(y_plane) < 1e-9)
    assert 20 < z.min() and z.max() <= 90.0 + 1e-6  # tip within the robot's reach
    assert "inner_translation_mm" in rows[0]  # the plan file's column key
    with open(tmp_path / "workspace_points.csv", "rb") as fh:
        assert fh.read(4) == b"set,"
