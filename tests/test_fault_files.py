"""Bad-file corpus (issue 19, findings 8-10): every hostile or careless robot, rig and scenario
file ends in one line naming the key and the fix, exit status 2, no traceback -- through the
CLI (a subprocess for the robot files, ``main()`` for the scenario files)."""

from __future__ import annotations

import dataclasses
import os
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from anatomy_fixtures import write_scene

from tacter_ctrl.anatomy import load_scenario
from tacter_ctrl.anatomy.errors import ScenarioError
from tacter_ctrl.cli.main import main
from tacter_ctrl.errors import RobotFileError
from tacter_ctrl.robot_file import default_robot_path, load_robot, robot_from_dict
from tacter_ctrl.yaml_io import MAX_DEPTH, Fields, load_yaml_file, parse_yaml

ROBOT_TEXT = default_robot_path().read_text()
#: Nine levels of nine aliases: 9**9 = 387 million strings once expanded.
BOMB = ['["lol","lol","lol","lol","lol","lol","lol","lol","lol"]'] + [
    "[" + ",".join([f"*{a}"] * 9) + "]" for a in "abcdefgh"]
#: A bad file must fail this fast (the unguarded loader ran 90 s into MemoryError).
FAST_S = 2.0


def _anchored(items):
    return [f"&{a} {v}" for a, v in zip("abcdefghi", items, strict=True)]


def _robot(tmp_path: Path, name: str, mutate) -> Path:
    d = yaml.safe_load(ROBOT_TEXT)
    mutate(d)
    p = tmp_path / name
    p.write_text(yaml.safe_dump(d, sort_keys=False))
    return p


def _one_line_error(rc, err, *needles):
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2, err
    assert len(lines) == 1 and "Traceback" not in err, err
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


# ------------------------------------------------------------------- robot files, subprocess
def test_bad_robot_files_through_the_cli(tmp_path, capsys):
    """Binary, deeply nested and alias-bomb robot files: `tacter fk` in a subprocess prints one
    line naming the problem and exits 2, fast; an absurd modulus and a bad rig value the same
    through ``main()``."""
    binary = tmp_path / "binary.yaml"
    binary.write_bytes(b"name: x\n\xff\xfe\x00\x9c" + bytes(range(256)))
    nested = tmp_path / "nested.yaml"
    nested.write_text("name: x\ntubes: " + "[" * 3000 + "]" * 3000 + "\n")
    bomb = tmp_path / "bomb.yaml"
    bomb.write_text(ROBOT_TEXT.replace(
        "assumptions:\n", "assumptions:\n  - " + "\n  - ".join(_anchored(BOMB)) + "\n", 1))
    cases = [(binary, ("not a text file", "0xff")),
             (bomb, ("aliases", "write the value out"))]
    exe = Path(sys.executable).with_name("tacter")
    for path, needles in cases:
        t0 = time.perf_counter()
        r = subprocess.run([str(exe), "fk", "--robot", str(path)], capture_output=True,
                           text=True, timeout=30)
        assert time.perf_counter() - t0 < 5 * FAST_S, path.name
        _one_line_error(r.returncode, r.stderr, str(path), *needles)
        assert r.stdout == ""
    e300 = _robot(tmp_path, "e300.yaml", lambda d: d["tubes"][1].update(youngs_modulus_gpa=1e300))
    rig = _robot(tmp_path, "rig.yaml",
                 lambda d: d["rig"]["safety"].update(heartbeat_timeout_ms=-5))
    for path, needles in ((nested, ("nested deeper than",)),
                          (e300, ("tubes[1].youngs_modulus_gpa", "above the limit 1200 GPa")),
                          (rig, ("rig.safety.heartbeat_timeout_ms", "> 0"))):
        rc = main(["fk", "--robot", str(path)])
        _one_line_error(rc, capsys.readouterr().err, str(path), *needles)


def test_bad_rig_block_refused_at_load_by_every_robot_command(tmp_path, capsys):
    """The rig block is parsed when the robot file is loaded, so also commands that never
    drive a rig refuse it (before: fk, ik and workspace ran with it)."""
    cases = {
        "rate.yaml": (lambda d: d["rig"].update(frame_rate_hz="fast"), "rig.frame_rate_hz"),
        "stroke.yaml": (lambda d: d["rig"].update(tendon_min_stroke_mm=1.0),
                        "rig.tendon_min_stroke_mm"),
        "axis.yaml": (lambda d: d["rig"].update(axes=["outer", "nope"]), "rig.axes"),
    }
    for name, (mutate, key) in cases.items():
        p = str(_robot(tmp_path, name, mutate))
        for argv in (["fk", "--robot", p], ["ik", "--robot", p, "--target", "0,0,80"],
                     ["workspace", "--robot", p, "-o", str(tmp_path / "ws")],
                     ["rig-emulator", "--pty", "--robot", p, "--duration", "0.1"]):
            rc = main(argv)
            _one_line_error(rc, capsys.readouterr().err, key)
    # outside the CLI the robot loader alone still accepts it (the rig layer parses it later)
    assert load_robot(p).rig["axes"] == ["outer", "nope"]


def test_loader_path_follows_the_rig_parser_on_rated_bounds(tmp_path, capsys):
    """Finding 9's rig values (a 1e9 ms watchdog, a 1e7 Hz frame rate, a -1e12 mm stroke)
    overflowed the wire's u16/i32 fields. The rated bounds live in hardware.rig_config; this
    checks the wiring: whatever the rig parser decides, every robot command decides the same
    at load -- refused as one line naming the key, or accepted."""
    from hardware.errors import RigConfigError
    from hardware.rig_config import rig_config

    cases = {"heartbeat_timeout_ms": lambda d: d["rig"]["safety"].update(
                 heartbeat_timeout_ms=1e9),
             "frame_rate_hz": lambda d: d["rig"].update(frame_rate_hz=1e7),
             "tendon_min_stroke_mm": lambda d: d["rig"].update(tendon_min_stroke_mm=-1e12)}
    for key, mutate in cases.items():
        p = _robot(tmp_path, f"{key}.yaml", mutate)
        try:
            rig_config(load_robot(p))
            refused = None
        except RigConfigError as exc:
            refused = str(exc)
        for argv in (["fk", "--robot", str(p)], ["ik", "--robot", str(p), "--target",
                                                   "1000,0,0"]):
            rc = main(argv)
            err = capsys.readouterr().err
            if refused is None:
                assert "rig." not in err, err
            else:
                _one_line_error(rc, err, key, refused)


# ------------------------------------------------------------------------- scenario files
def _scene(tmp_path: Path, name: str, mutate=None) -> Path:
    p = write_scene(tmp_path / name)
    if mutate is not None:
        doc = yaml.safe_load(p.read_text())
        mutate(doc)
        p.write_text(yaml.safe_dump(doc, sort_keys=False))
    return p


def _singular_nifti(path: Path) -> None:
    nib = pytest.importorskip("nibabel")
    vol = np.zeros((12, 12, 12), np.int16)
    vol[3:9, 3:9, 3:9] = 1
    nib.save(nib.Nifti1Image(vol, np.diag([4.0, 4.0, 4.0, 1.0])), str(path))
    b = bytearray(path.read_bytes())
    b[252:256] = struct.pack("<hh", 0, 1)           # qform_code 0, sform_code 1
    b[312:328] = struct.pack("<4f", 0, 0, 0, 0)      # srow_z = 0: a singular affine
    path.write_bytes(bytes(b))


def test_bad_scenario_files_through_the_cli(tmp_path, capsys):
    """Each case of finding 9/10 for scenarios: one line with the key path, exit 2."""
    ok = _scene(tmp_path, "ok")
    assert main(["scenario", "check", str(ok)]) == 0
    capsys.readouterr()

    binary = tmp_path / "binary" / "scenario.yaml"
    binary.parent.mkdir()
    binary.write_bytes(b"name: t\n\xff\xfe\x00" + bytes(range(256)))
    nested = _scene(tmp_path, "nested")
    nested.write_text(nested.read_text() + "generator: " + "[" * 3000 + "]" * 3000 + "\n")
    bomb = _scene(tmp_path, "bomb")
    bomb.write_text(bomb.read_text() + "description:\n" +
                    "".join(f"  - {x}\n" for x in _anchored(BOMB)))

    def struct1(**kw):
        return lambda d: d["structures"][1].update(**kw)

    nifti = _scene(tmp_path, "nifti", lambda d: (
        d.update(label_maps={"seg": {"file": "labels.nii"}}),
        d["structures"].append({"name": "blob", "role": "wall", "label_map": "seg",
                                "label": 1})))
    _singular_nifti(nifti.parent / "labels.nii")
    stl = _scene(tmp_path, "stl")
    (stl.parent / "ball.stl").write_bytes(np.random.default_rng(0).bytes(3000))
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    (outside / "ball.stl").write_bytes((ok.parent / "ball.stl").read_bytes())
    absolute = _scene(tmp_path, "absolute", struct1(mesh=str(outside / "ball.stl")))
    dotdot = _scene(tmp_path, "deep/rel", struct1(mesh="../../elsewhere/ball.stl"))

    cases = [
        (binary, ("not a text file",)),
        (nested, ("nested deeper than",)),
        (bomb, ("aliases",)),
        (_scene(tmp_path, "m_abc", struct1(margin_mm="abc")),
         ("structures[1].margin_mm", "expected a number in mm", "'abc'")),
        (_scene(tmp_path, "m_list", struct1(margin_mm=[1, 2])),
         ("structures[1].margin_mm", "[1, 2]")),
        (_scene(tmp_path, "m_big", struct1(margin_mm=500)),
         ("structures[1].margin_mm", "above the limit 20 mm")),
        (_scene(tmp_path, "color", struct1(color="#zzzzzz")),
         ("structures[1].color", "'#rrggbb'", "'#zzzzzz'")),
        (_scene(tmp_path, "landmarks", lambda d: d.update(landmarks_mm=[[1, 2, 3]])),
         ("landmarks_mm", "expected a mapping")),
        (_scene(tmp_path, "reach", lambda d: d["targets"][0].update(reachable="false")),
         ("targets[0].reachable", "true or false", "'false'")),
        (_scene(tmp_path, "label", lambda d: d["structures"][0].update(name=["a"])),
         ("structures[0].name",)),
        (nifti, ("labels.nii", "affine is singular", "sform")),
        (stl, ("ball.stl", "not an STL file", "re-export")),
        (absolute, ("structures[1].mesh", "outside the scenario's folder", "--allow-outside")),
        (dotdot, ("structures[1].mesh", "outside the scenario's folder", "--allow-outside")),
    ]
    for path, needles in cases:
        t0 = time.perf_counter()
        rc = main(["scenario", "check", str(path)])
        line = _one_line_error(rc, capsys.readouterr().err, *needles)
        assert time.perf_counter() - t0 < FAST_S, path
        assert "not watertight" not in line and "charset_normalizer" not in line
    # the same paths load when the user vouches for the scenario
    for path in (absolute, dotdot):
        assert main(["scenario", "check", str(path), "--allow-outside"]) == 0
    assert "TACTER_ALLOW_OUTSIDE" not in os.environ       # restored after the command


def test_reachable_false_is_a_boolean_and_symlinks_out_are_outside(tmp_path):
    p = _scene(tmp_path, "ok", lambda d: d["targets"].append(
        {"name": "far", "point_mm": [10, -55, 20], "reachable": False, "reason": "test"}))
    sc = load_scenario(p)
    assert [t.reachable for t in sc.targets] == [True, False]
    # a symbolic link inside the folder that leads out of it is outside too
    other = tmp_path / "other"
    other.mkdir()
    (other / "ball.stl").write_bytes((p.parent / "ball.stl").read_bytes())
    (p.parent / "ball.stl").unlink()
    (p.parent / "ball.stl").symlink_to(other / "ball.stl")
    with pytest.raises(ScenarioError, match="outside the scenario's folder"):
        load_scenario(p)
    assert load_scenario(p, allow_outside=True).structure("ball").faces.shape[1] == 3


def test_derived_from_only_for_tacter_copies(tmp_path):
    """Only copies in tacter's private temp folder may read another scenario's files."""
    p = _scene(tmp_path, "sneaky", lambda d: (
        d.update(derived_from=str(tmp_path / "ok" / "scenario.yaml"))))
    _scene(tmp_path, "ok")
    with pytest.raises(ScenarioError, match="derived_from"):
        load_scenario(p)


def test_feasibility_robot_variant_copy_still_loads(tmp_path):
    """The copy a study makes for a robot variant keeps its meshes in the original folder."""
    from planners.feasibility.query import scenario_for_robot

    src = _scene(tmp_path, "scene", lambda d: d.update(robot=str(default_robot_path())))
    other = Path(default_robot_path()).with_name("tacter_long_outer.yaml")
    copy = scenario_for_robot(src, other)
    assert copy != src.resolve()
    sc = load_scenario(copy)
    assert sc.robot_file == other.resolve() and len(sc.structures) == 2


# -------------------------------------------------------------------- the safe YAML reader
def _err(source, field, problem):
    return RobotFileError(source, field, problem)


def test_safe_reader_matches_safe_load_on_every_shipped_file():
    """Oracle: on our own files the guarded reader gives exactly what yaml.safe_load gives."""
    root = default_robot_path().parents[1]
    files = sorted(root.glob("robots/*.yaml")) + sorted(root.glob("phantoms/*/scenario.yaml"))
    assert len(files) >= 5
    for f in files:
        assert load_yaml_file(f, _err) == yaml.safe_load(f.read_text()), f


def test_depth_limit_is_exact_and_aliases_refused():
    ok = "a: " + "[" * (MAX_DEPTH - 1) + "1" + "]" * (MAX_DEPTH - 1)
    assert parse_yaml(ok, "<t>", _err) is not None
    deep = "a: " + "[" * MAX_DEPTH + "1" + "]" * MAX_DEPTH
    with pytest.raises(RobotFileError, match="nested deeper"):
        parse_yaml(deep, "<t>", _err)
    # an anchor alone is harmless; using it is refused, and fast even for a bomb
    assert parse_yaml("a: &x 1\nb: 2\n", "<t>", _err) == {"a": 1, "b": 2}
    t0 = time.perf_counter()
    with pytest.raises(RobotFileError, match="aliases"):
        parse_yaml("x:\n" + "".join(f"  - {x}\n" for x in _anchored(BOMB)), "<t>", _err)
    assert time.perf_counter() - t0 < 0.5
    with pytest.raises(RobotFileError, match="duplicate key 'a'"):
        parse_yaml("a: 1\nb: 2\na: 3\n", "<t>", _err)


def test_fields_types_are_strict():
    f = Fields("<t>", "top", {"b": "false", "n": True, "c": [300, 0, 0], "h": "#ABCDEF",
                              "p": [2, 1], "i": 2.0, "s": ""}, error=_err)
    for call, needle in ((lambda: f.boolean("b"), "top.b"), (lambda: f.number("n"), "top.n"),
                         (lambda: f.color("c"), "top.c"), (lambda: f.pair("p"), "top.p"),
                         (lambda: f.string("s"), "top.s")):
        with pytest.raises(RobotFileError, match=needle):
            call()
    assert f.color("h") == pytest.approx((0xAB / 255, 0xCD / 255, 0xEF / 255))
    assert f.integer("i") == 2
    with pytest.raises(RobotFileError, match="unknown key"):
        Fields("<t>", "", {"x": 1}, {"y"} - {"y"}, {"y"}, error=_err)


# --------------------------------------------------------------- wrong results as success
def test_nonfinite_model_result_is_never_converged():
    """E = 1e300 GPa (past the loader, which refuses it) overflows the stiffness: the solve
    returns NaN and must say so instead of 'converged True, residual 0'."""
    from tacter_ctrl.model import TactModel

    robot = load_robot(None)
    tubes = list(robot.tubes)
    tubes[1] = dataclasses.replace(tubes[1], youngs_modulus=1e300 * 1e9)
    bad = dataclasses.replace(robot, tubes=tuple(tubes))
    with np.errstate(all="ignore"):
        fk = TactModel(bad, use_codegen=False).solve(
            TactModel(bad, use_codegen=False).actuation({"inner_left": 1.0}))
    assert not np.all(np.isfinite(fk.tip_position))
    assert fk.converged is False
    good = TactModel(robot, use_codegen=False)
    assert good.solve(good.actuation({"inner_left": 1.0})).converged is True
    with pytest.raises(RobotFileError, match="youngs_modulus_gpa"):
        robot_from_dict(yaml.safe_load(ROBOT_TEXT.replace("youngs_modulus_gpa: 100",
                                                          "youngs_modulus_gpa: 1.0e+300")))
