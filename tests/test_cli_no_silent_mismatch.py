"""The CLI says what is wrong (issue 15 item 6): each case a subprocess with the exact input.

Misspelled rig key on a command that never drives a rig, a file that is not a log, scenario
check on a folder and as JSON, workspace as JSON, the first build of a distance grid
announced, output files with the umask's mode. Small synthetic scenes, so each is a CLI
start-up and little more."""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys
from pathlib import Path

from anatomy_fixtures import write_scene

ROOT = Path(__file__).resolve().parents[1]
ROBOT = ROOT / "scenarios" / "robots" / "tacter.yaml"


def tacter(*args, env=None, timeout=120):
    env = {**os.environ, "TACTER_CODEGEN": "0", **(env or {})}
    return subprocess.run([sys.executable, "-m", "tacter_ctrl.cli.main", *args],
                          capture_output=True, text=True, timeout=timeout, env=env)


def test_fk_refuses_a_misspelled_rig_key_and_names_the_right_one(tmp_path):
    bad = tmp_path / "robot.yaml"
    text = ROBOT.read_text()
    assert "  gear_ratio: 297.92" in text
    bad.write_text(text.replace("  gear_ratio: 297.92", "  gear_ratoi: 297.92"))
    r = tacter("fk", "--robot", str(bad))
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert "rig.gear_ratoi: unknown key; did you mean gear_ratio?" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_log_show_on_a_file_that_is_not_a_log(tmp_path):
    r = tacter("log", "show", str(ROBOT))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert f"{ROBOT}: not an mcap log" in r.stderr


def test_scenario_check_takes_a_folder_and_prints_json(tmp_path):
    write_scene(tmp_path / "scene")
    r = tacter("scenario", "check", str(tmp_path / "scene"), "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["ok"] and d["name"] == "test" and d["source"].endswith("scenario.yaml")
    by = {s["name"]: s for s in d["structures"]}
    assert by["ball"]["role"] == "critical" and by["cavity"]["watertight"]
    # the ball is a 4 mm sphere at (10, -30, 20): its box, and the goal 20.6 mm from its centre
    assert abs(by["ball"]["bounds_mm"][0][0] - 6.0) < 0.05
    (goal,) = d["targets"]
    assert goal["nearest_critical"] == "ball" and goal["in_free_space"]
    assert abs(goal["nearest_critical_mm"] - (20.0 ** 2 + 0.0) ** 0.5 + 4.0) < 0.2
    # a folder without scenario.yaml says so
    r = tacter("scenario", "check", str(tmp_path))
    assert r.returncode == 2 and "the folder has no scenario.yaml" in r.stderr


def test_first_grid_build_is_announced_then_loaded_quietly(tmp_path):
    scene = write_scene(tmp_path / "scene", cavity=((0, -20, 0), (10, 0, 10)),
                        sphere=((5, -10, 5), 2),
                        targets=[{"name": "goal", "point_mm": [5, -17, 5]}])
    env = {"TACTER_CACHE_DIR": str(tmp_path / "cache")}
    r = tacter("scenario", "check", str(scene), "--grids", "--json", env=env)
    assert r.returncode == 0, r.stderr
    said = [ln for ln in r.stderr.splitlines() if "building the distance grid" in ln]
    assert len(said) == 2 and all(ln.startswith("tacter scenario: ") for ln in said), r.stderr
    assert {g["source"] for g in json.loads(r.stdout)["grids"].values()} == {"built"}
    r = tacter("scenario", "check", str(scene), "--grids", "--json", env=env)
    assert r.returncode == 0 and "building" not in r.stderr
    assert {g["source"] for g in json.loads(r.stdout)["grids"].values()} == {"cache"}


def test_workspace_json_and_files_with_the_umask_mode(tmp_path):
    r = tacter("workspace", "-o", str(tmp_path / "ws"), "--samples", "60", "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["robot"] == "tacter" and d["samples"] == 60
    plane = d["sets"]["plane"]
    assert 0 < plane["points"] <= 60 and plane["min_mm"][1] == plane["max_mm"][1] == 0.0
    assert 0 < plane["min_mm"][2] < plane["max_mm"][2] <= 90.0
    umask = os.umask(0)
    os.umask(umask)
    for path in d["files"].values():
        assert Path(path).is_file() and stat.S_IMODE(os.stat(path).st_mode) == 0o666 & ~umask


# ------------------------------------------------------------------------------------ teleop
def test_teleop_keys_in_the_readme_are_the_keys_the_ui_reads():
    import curses

    import numpy as np

    from tacter_ctrl.cli.cmd_teleop import _key_name, status_lines
    from tacter_ctrl.control.teleop import KEYMAP, KEYS_HELP, KeyboardInput

    readme = " ".join((ROOT / "README.md").read_text().split())
    assert KEYS_HELP in readme
    assert status_lines(None) == ["starting..."]
    # the arrows and PgUp/PgDn as curses reports them, and their letters, move the same way
    pairs = {curses.KEY_RIGHT: "d", curses.KEY_LEFT: "a", curses.KEY_UP: "w",
             curses.KEY_DOWN: "s", curses.KEY_PPAGE: "r", curses.KEY_NPAGE: "f"}
    for code, letter in pairs.items():
        name = _key_name(curses, code)
        assert name in KEYMAP and KEYMAP[name] == KEYMAP[letter], name
        pressed = [name]
        cmd = KeyboardInput(lambda p=pressed: [p.pop()] if p else [], speed=1e-3).poll(0.0)
        np.testing.assert_allclose(cmd.velocity, np.array(KEYMAP[letter]) * 1e-3)


def test_teleop_keyboard_without_a_terminal_is_one_line(tmp_path):
    env = {**os.environ, "TACTER_CODEGEN": "0"}
    r = subprocess.run([sys.executable, "-m", "tacter_ctrl.cli.main", "teleop"],
                       stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=120,
                       env=env)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert "the terminal UI needs a terminal" in r.stderr and "--input script:FILE" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_teleop_duration_to_the_tick_and_slicer_link_state_on_screen(tmp_path):
    import socket

    with socket.socket() as s:          # a loopback port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    f = tmp_path / "s.json"
    f.write_text(json.dumps([{"t0_s": 0, "t1_s": 5, "velocity_mm_s": [0.5, 0, 0]}]))
    r = tacter("teleop", "--input", f"script:{f}", "--duration", "0.37", "--igtl",
               f"127.0.0.1:{port}")
    assert r.returncode == 0, r.stderr[-2000:]
    assert f"Slicer NOT connected to 127.0.0.1:{port} (retrying)" in r.stdout, r.stdout
    from tacter_ctrl.control.teleop import TeleopOptions

    ran = float(r.stdout.split(" s of teleoperation")[0].rsplit("after ", 1)[1])
    assert abs(ran - 0.37) <= 1.0 / TeleopOptions().control_rate + 1e-9, r.stdout
    assert "(--duration 0.37)" in r.stdout
