"""Robot files: the shipped robot, and clear errors for bad ones (CLI: no traceback)."""

import copy
import subprocess
import sys

import pytest
import yaml

from tacter_ctrl.errors import RobotFileError
from tacter_ctrl.robot_file import default_robot_path, load_robot, robot_from_dict

MM = 1e-3


@pytest.fixture
def raw():
    return yaml.safe_load(default_robot_path().read_text())


def test_shipped_robot_has_the_paper_values(raw):
    robot = load_robot()
    outer, inner = robot.tubes
    assert robot.tendon_names == ("outer", "inner_left", "inner_right")
    assert outer.section.outer_radius == pytest.approx(1.97 * MM)
    assert outer.youngs_modulus == pytest.approx(84e9)
    assert inner.youngs_modulus == pytest.approx(100e9)
    assert inner.translation == pytest.approx((0.0, 30 * MM))
    assert robot.tendons[1].offset == pytest.approx(0.725 * MM)
    assert robot.tendons[0].max_stroke == pytest.approx(7 * MM)
    assert robot.tendons[1].max_stroke == pytest.approx(4 * MM)
    assert any("ASSUMPTION" in a for a in robot.assumptions)
    assert robot.rig["gear_ratio"] == pytest.approx(297.92)


def mutate(raw, path, value, delete=False):
    data = copy.deepcopy(raw)
    node = data
    for key in path[:-1]:
        node = node[key]
    if delete:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return data


@pytest.mark.parametrize("path,value,delete,field,words", [
    (("tubes", 0, "length_mm"), None, True, "tubes[0].length_mm", "missing"),
    (("tubes", 1, "length_mm"), -5, False, "tubes[1].length_mm", "> 0"),
    (("tubes", 0, "section", "notch_depth_mm"), 4.5, False, "tubes[0].section.notch_depth_mm",
     "deeper than the tube"),
    (("tubes", 0, "section", "type"), "hexagon", False, "tubes[0].section.type",
     "unknown section type"),
    (("tubes", 1, "tendons", 0, "offset_mm"), 2.0, False, "tubes[1].tendons[0].offset_mm",
     "outside the section"),
    (("tubes", 1, "translation_mm"), [0, 45], False, "tubes[1].length_mm", "maximum reach"),
    (("tubes", 0, "youngs_modulus_gpa"), "stiff", False, "tubes[0].youngs_modulus_gpa",
     "number"),
    (("tubes", 0, "colour"), "red", False, "tubes[0].colour", "unknown key"),
    (("tubes", 1, "tendons", 1, "end_mm"), 70, False, "tubes[1].tendons[1].end_mm",
     "beyond"),
])
def test_bad_robot_files_name_the_field(raw, path, value, delete, field, words):
    with pytest.raises(RobotFileError) as err:
        robot_from_dict(mutate(raw, path, value, delete), source="bad.yaml")
    assert err.value.field == field
    assert words in str(err.value)
    assert str(err.value).startswith("bad.yaml: ")


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "tacter_ctrl.cli.main", *args],
                          capture_output=True, text=True, timeout=120)


def test_cli_reports_bad_files_and_names_without_traceback(tmp_path, raw):
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(mutate(raw, ("tubes", 0, "section", "type"), "hexagon")))
    for args, words in [(("--robot", str(bad)), "unknown section type"),
                        (("--robot", str(tmp_path / "none.yaml")), "file not found"),
                        (("--tension", "middle=2"), "unknown tendon 'middle'"),
                        (("--translation", "inner=45"), "outside its range"),
                        (("--tension", "outer"), "expected NAME=VALUE"),
                        (("--tip-force", "1,2"), "three"),
                        (("--tension", "outer=-1"), "cannot push")]:
        proc = run_cli("fk", *args)
        assert proc.returncode == 2, (args, proc.stderr)
        assert words in proc.stderr, (args, proc.stderr)
        assert "Traceback" not in proc.stderr
    bad.write_text("tubes: [unclosed")
    proc = run_cli("fk", "--robot", str(bad))
    assert proc.returncode == 2 and "not valid YAML" in proc.stderr
