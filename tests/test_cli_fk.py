"""``tacter fk`` output contract (JSON keys other programs rely on)."""

import json
import subprocess
import sys

import numpy as np
import pytest


def fk_json(*args):
    proc = subprocess.run([sys.executable, "-m", "tacter_ctrl.cli.main", "fk", "--json", *args],
                          capture_output=True, text=True, timeout=120, check=True)
    return json.loads(proc.stdout)


def test_json_keys_and_units(model):
    out = fk_json("--tension", "outer=3", "--tension", "inner_left=1", "--translation",
                  "inner=15")
    for key in ("tip_position_mm", "tip_rotation", "backbone_mm", "tensions_n",
                "tendon_strokes_mm", "converged", "iterations", "solve_time_ms"):
        assert key in out
    fk = model.solve(model.actuation({"outer": 3.0, "inner_left": 1.0}, {"inner": 0.015}))
    assert np.allclose(out["tip_position_mm"], fk.tip_position * 1e3, atol=1e-5)
    assert out["tensions_n"] == {"outer": 3.0, "inner_left": 1.0, "inner_right": 0.0}
    assert len(out["backbone_mm"]) >= 45  # at least one node per mm of the 45 mm body
    steps = np.diff(np.array(out["backbone_mm"]), axis=0)
    assert np.max(np.linalg.norm(steps, axis=1)) <= 1.0 + 1e-6
    assert out["converged"] is True


def test_strokes_in_tensions_out_round_trip():
    out = fk_json("--stroke", "inner_right=1.2", "--translation", "inner=25",
                  "--tip-force", "0.01,0,-0.02")
    assert out["tendon_strokes_mm"]["inner_right"] == pytest.approx(1.2, abs=1e-6)
    assert out["tensions_n"]["inner_right"] > 0
    assert out["tensions_n"]["inner_left"] == 0.0
    back = fk_json("--tension", f"inner_right={out['tensions_n']['inner_right']}",
                   "--translation", "inner=25", "--tip-force", "0.01,0,-0.02")
    assert back["tip_position_mm"] == pytest.approx(out["tip_position_mm"], abs=1e-5)


def test_summary_is_readable():
    proc = subprocess.run([sys.executable, "-m", "tacter_ctrl.cli.main", "fk", "--tension",
                           "outer=2"], capture_output=True, text=True, timeout=120, check=True)
    assert "tip position" in proc.stdout and "mm" in proc.stdout
