"""The registered scenario (``tacter register --fiducials ... --scenario``): a shipped phantom
moved by a known rigid transform into a fake image frame (structures through the scenario's
``registration``, targets and landmarks rewritten, a planned entry 3 mm / 4 deg off), fiducials
picked on it with 0.5 mm noise and touched in a tracker frame whose base pose is the
original's entry. After registration the targets, structures and the clearances of a robot
body land where the original phantom's are, in the robot base frame, within the noise's
expected TRE (Fitzpatrick); markups in RAS and in LPS give the same scenario; the source file is
untouched; bad uses are one line and exit 2."""

import hashlib
import json
import math
import shutil

import numpy as np
import pytest
import yaml
from tolerances_hw import REGISTERED_TRE_FACTOR

from hardware.registration import (
    Registration,
    apply,
    fitzpatrick_tre,
    homogeneous,
    robot_identity,
    save_registration,
)
from tacter_ctrl.anatomy import load_scenario, shipped_scenario
from tacter_ctrl.cli.main import main

FLE = 0.5e-3            # 3-D RMS fiducial localisation error, m, on each side


def _rot(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def _mm(M):
    M = np.array(M, float)
    M[:3, 3] *= 1e3
    return M.tolist()


@pytest.fixture(scope="module")
def bench_case(tmp_path_factory, robot):
    """(folder, image scenario file, original Scenario, T image<-original, reg.json,
    markups RAS, markups LPS, pointer file, fiducials in the image frame (LPS, m))."""
    tmp = tmp_path_factory.mktemp("imgreg")
    src = shipped_scenario("typical")
    orig = load_scenario(src)
    folder = tmp / "patient"
    folder.mkdir()
    for f in src.parent.glob("*.ply"):
        shutil.copy(f, folder / f.name)
    T = homogeneous(_rot([0.3, -1.0, 0.4], math.radians(25.0)), [0.012, -0.031, 0.018])
    doc = yaml.safe_load(src.read_text())
    doc["robot"] = str((src.parent / doc["robot"]).resolve())
    doc["registration"] = {"matrix": _mm(T)}
    R = T[:3, :3]
    for t in doc["targets"]:
        t["point_mm"] = (apply(T, np.array(t["point_mm"]) * 1e-3) * 1e3).tolist()
        if t.get("approach") is not None:
            t["approach"] = (R @ np.array(t["approach"], float)).tolist()
    doc["landmarks_mm"] = {k: (apply(T, np.array(v) * 1e-3) * 1e3).tolist()
                           for k, v in doc["landmarks_mm"].items()}
    # the planned entry: the original's moved by T, then 3 mm and 4 deg off (a mount is never
    # exactly where it was planned); the registration must replace it
    E0 = orig.entry.base_pose(0.0, 0.0)
    off = homogeneous(_rot([1, 0.5, 0], math.radians(4.0)), [0.002, -0.001, 0.002])
    P = T @ E0 @ off
    doc["entry"].update(point_mm=(P[:3, 3] * 1e3).tolist(), direction=P[:3, 2].tolist(),
                        roll_reference=P[:3, 0].tolist())
    scen_file = folder / "scenario.yaml"
    scen_file.write_text(yaml.safe_dump(doc, sort_keys=False))
    # fiducials around the head (original frame, m), picked in the image with noise
    c = orig.bounds.mean(axis=0)
    F = c + np.array([[45, 0, 0], [-45, 5, 0], [0, 50, 5], [5, -50, 0], [0, 5, 40],
                      [-10, -10, -35]]) * 1e-3
    rng = np.random.default_rng(11)
    F_ras = apply(T, F) + rng.normal(0, FLE / math.sqrt(3), F.shape)
    G = homogeneous(_rot([0.2, 0.9, -0.3], math.radians(70.0)), [-0.11, 0.23, -0.05])
    pointer = apply(G @ np.linalg.inv(E0), F) + rng.normal(0, FLE / math.sqrt(3), F.shape)
    files = {}
    for system, pts in (("RAS", F_ras), ("LPS", F_ras * [-1, -1, 1])):
        cps = [{"label": f"F-{i + 1}", "position": (p * 1e3).tolist()} for i, p in
               enumerate(pts)]
        files[system] = tmp / f"skull_{system}.mrk.json"
        files[system].write_text(json.dumps({"markups": [{
            "type": "Fiducial", "coordinateSystem": system, "coordinateUnits": "mm",
            "controlPoints": cps}]}))
    ptr = tmp / "pointer.json"
    ptr.write_text(json.dumps({"points_mm": (pointer * 1e3).tolist()}))
    name, sha = robot_identity(robot)
    reg = save_registration(Registration(np.linalg.inv(G), name, sha, 0.2e-3, 0.3e-3, 6, 3),
                            tmp / "reg.json")
    return (folder, scen_file, orig, T, reg, files["RAS"], files["LPS"], ptr,
            apply(T, F) * [-1, -1, 1])


def _register(case, markups, out, capsys, *extra):
    folder, scen_file, _, _, reg, _, _, ptr, _ = case
    code = main(["register", "--fiducials", str(markups), "--pointer", str(ptr),
                 "--registration", str(reg), "-o", str(out), "--scenario", str(scen_file),
                 *extra])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    return captured.out


def _tre(case, points_ras):
    """Fitzpatrick's RMS TRE at image points (RAS, m): FLE on both sides adds."""
    return fitzpatrick_tre(case[8], np.asarray(points_ras) * [-1, -1, 1], FLE * math.sqrt(2))


def test_registered_scenario_lands_on_the_original_in_the_base_frame(bench_case, capsys,
                                                                     tmp_path):
    folder, scen_file, orig, T, *_ = bench_case
    before = hashlib.sha256(scen_file.read_bytes()).hexdigest()
    out = _register(bench_case, bench_case[5], tmp_path / "out.json", capsys)
    assert hashlib.sha256(scen_file.read_bytes()).hexdigest() == before   # source untouched
    path = folder / "scenario.registered.yaml"
    assert f"registered scenario: {path}" in out and "TRE estimate at sphenoid_ostium" in out
    reg = load_scenario(path)
    planned = load_scenario(scen_file)
    E0 = orig.entry.base_pose(0.0, 0.0)
    Er = reg.entry.base_pose(0.0, 0.0)
    base_orig = np.linalg.inv(E0)
    base_reg = np.linalg.inv(Er)
    # targets: in the image frame as given (unchanged), and where the original's are in the base
    for t0 in orig.targets:
        t = reg.target(t0.name)
        np.testing.assert_allclose(t.point, planned.target(t0.name).point, atol=1e-12)
        err = np.linalg.norm(apply(base_reg, t.point) - apply(base_orig, t0.point))
        assert err < REGISTERED_TRE_FACTOR * _tre(bench_case, t.point[None])[0], (t0.name, err)
    # the planned entry was 3 mm off: the registered one is the true base within the TRE
    shift = np.linalg.norm(Er[:3, 3] - (T @ E0)[:3, 3])
    assert shift < REGISTERED_TRE_FACTOR * _tre(bench_case, Er[None, :3, 3])[0]
    assert np.linalg.norm(planned.entry.point - (T @ E0)[:3, 3]) > 2e-3
    np.testing.assert_allclose(reg.entry.insertion_range, orig.entry.insertion_range)
    # structures (mesh vertices, through the scenario's registration) land on the original's
    for name in ("carotid_left", "septum", "pituitary"):
        v0 = apply(base_orig, orig.structure(name).vertices)
        vr = reg.structure(name).vertices
        err = np.linalg.norm(apply(base_reg, vr) - v0, axis=1)
        assert np.all(err < REGISTERED_TRE_FACTOR * _tre(bench_case, vr)), name
    prov = yaml.safe_load(path.read_text())["image_registration"]
    assert prov["markups"] == str(bench_case[5]) and prov["fre_mm"] > 0
    assert set(prov["fiducial_errors_mm"]) == {f"F-{i}" for i in range(1, 7)}
    assert set(prov["tre_targets_mm"]) == {t.name for t in orig.targets}
    assert prov["entry_shift_mm"] > 2.0 and prov["created"].endswith("Z")
    # the TRE estimate reported at a target is Fitzpatrick's with the FLE from this FRE
    ratio = prov["fle_estimate_mm"] * 1e-3 / (FLE * math.sqrt(2))
    t = reg.target("sphenoid_ostium").point[None]
    assert prov["tre_targets_mm"]["sphenoid_ostium"] == pytest.approx(
        _tre(bench_case, t)[0] * ratio * 1e3, rel=1e-3)


def test_clearances_of_a_robot_body_match_the_original(bench_case, capsys, tmp_path, model):
    """The same robot configuration (30 mm in, inner robot 20 mm out, both bent a little) has the
    same exact clearance to every constraint structure in the registered scenario as in the
    original, within the TRE at its nodes (a distance moves no more than its point)."""
    from tacter_ctrl.anatomy.clearance import exact_signed_distance

    folder, _, orig, *_ = bench_case
    _register(bench_case, bench_case[5], tmp_path / "out.json", capsys)
    reg = load_scenario(folder / "scenario.registered.yaml")
    fk = model.solve(model.actuation({"outer": 2.0, "inner_left": 0.5}, {"inner": 0.02},
                                     base_insertion=0.03), nodes=True)
    assert fk.converged
    body = fk.backbone
    p0 = apply(orig.entry.base_pose(0.0, 0.0), body)
    pr = apply(reg.entry.base_pose(0.0, 0.0), body)
    tol = REGISTERED_TRE_FACTOR * float(np.max(_tre(bench_case, pr)))
    for s0 in orig.structures:
        if s0.role not in ("wall", "critical", "free_space"):
            continue
        d0, _ = exact_signed_distance(s0, p0)
        dr, _ = exact_signed_distance(reg.structure(s0.name), pr)
        assert np.max(np.abs(dr - d0)) < tol, (s0.name, np.max(np.abs(dr - d0)))


def test_ras_and_lps_markups_give_the_same_registered_scenario(bench_case, capsys, tmp_path):
    folder = bench_case[0]
    _register(bench_case, bench_case[5], tmp_path / "a.json", capsys,
              "--scenario-out", str(folder / "ras.yaml"))
    _register(bench_case, bench_case[6], tmp_path / "b.json", capsys,
              "--scenario-out", str(folder / "lps.yaml"))
    a, b = (yaml.safe_load((folder / f).read_text()) for f in ("ras.yaml", "lps.yaml"))
    for doc in (a, b):
        for key in ("markups", "created", "registration_file"):
            doc["image_registration"].pop(key)
    assert a == b
    assert a["entry"] != yaml.safe_load((folder / "scenario.yaml").read_text())["entry"]
    ra, rb = (json.loads((tmp_path / f).read_text())["image"] for f in ("a.json", "b.json"))
    np.testing.assert_allclose(ra["base_from_image_mm"], rb["base_from_image_mm"], atol=1e-12)


def test_registered_scenario_bad_uses_are_one_line_exit_2(bench_case, capsys, tmp_path):
    folder, scen_file, _, _, reg, mk, _, ptr, _ = bench_case
    base = ["register", "--fiducials", str(mk), "--pointer", str(ptr), "--registration",
            str(reg), "-o", str(tmp_path / "r.json"), "--scenario", str(scen_file)]
    for extra, words in ((["--scenario-out", str(tmp_path / "x.yaml")], "scenario's folder"),
                         (["--scenario-out", str(scen_file)], "source scenario")):
        assert main([*base, *extra]) == 2
        err = capsys.readouterr().err.strip()
        assert words in err and "\n" not in err and "Traceback" not in err, err
        assert not (tmp_path / "r.json").exists() and not (tmp_path / "x.yaml").exists()
    _register(bench_case, mk, tmp_path / "r0.json", capsys)       # a registered scenario:
    again = [*base[:-1], str(folder / "scenario.registered.yaml")]   # not registered twice
    assert main([*again, "--scenario-out", str(folder / "twice.yaml")]) == 2
    err = capsys.readouterr().err.strip()
    assert "already a registered scenario (of scenario.yaml)" in err and "\n" not in err, err
    assert not (folder / "twice.yaml").exists() and not (tmp_path / "r.json").exists()
    assert main(["register", "--registration", str(reg), "-o", str(tmp_path / "r.json"),
                 "--scenario", str(scen_file)]) == 2
    err = capsys.readouterr().err.strip()
    assert "--scenario: needs --fiducials" in err and "\n" not in err
    # a tracker -> base registration that puts the robot base 0.4 m away from the patient:
    # the registered scenario would not load (entry outside the scene); nothing is written
    data = json.loads(reg.read_text())
    M = np.array(data["tracker_to_base_mm"])
    M[:3, 3] += [400.0, 0.0, 0.0]
    far = tmp_path / "far.json"
    far.write_text(json.dumps(dict(data, tracker_to_base_mm=M.tolist())))
    out = folder / "far.registered.yaml"
    assert main([*base[:6], str(far), *base[7:], "--scenario-out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "entry point" in err and "outside the scene" in err and "\n" not in err, err
    assert not out.exists() and not (tmp_path / "r.json").exists()


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_a_plan_in_the_registered_scenario_matches_the_original(bench_case, capsys, tmp_path,
                                                                model):
    """Guards the whole path (grids of the moved structures, IK through the registered entry,
    planning): plans to the same target in the original phantom and in the registered image
    scenario both succeed, end at the same tip in the base frame (each within the goal
    tolerance of its target, the targets within the TRE), and the registered goal's body has
    the same exact clearances in both scenarios."""
    from tacter_ctrl.anatomy.clearance import exact_signed_distance
    from tacter_ctrl.workflow import plan_to

    folder, _, orig, *_ = bench_case
    _register(bench_case, bench_case[5], tmp_path / "out.json", capsys)
    reg = load_scenario(folder / "scenario.registered.yaml")
    p0 = plan_to(orig, "sphenoid_ostium", seed=1)
    pr = plan_to(reg, "sphenoid_ostium", seed=1)
    assert p0.success and pr.success, (p0.reason, pr.reason)
    t_reg = reg.target("sphenoid_ostium").point
    tre = float(_tre(bench_case, t_reg[None])[0])
    gap = np.linalg.norm(pr.trajectory.tip_base[-1] - p0.trajectory.tip_base[-1])
    assert gap < 2 * 0.5e-3 + REGISTERED_TRE_FACTOR * tre, gap
    tr = pr.trajectory
    q = dict(zip(tr.q_names, tr.q[-1], strict=True))
    fk = model.solve(model.actuation(dict(zip(tr.tendon_names, tr.tensions[-1], strict=True)),
                                     {"inner": q["inner_translation"]},
                                     base_insertion=q["base_insertion"],
                                     base_roll=q["base_roll"]), nodes=True)
    np.testing.assert_allclose(fk.tip_position, tr.tip_base[-1], atol=1e-5)
    a0 = apply(orig.entry.base_pose(0.0, 0.0), fk.backbone)
    ar = apply(reg.entry.base_pose(0.0, 0.0), fk.backbone)
    tol = REGISTERED_TRE_FACTOR * float(np.max(_tre(bench_case, ar)))
    for s0 in orig.structures:
        if s0.role in ("wall", "critical", "free_space"):
            d0, _ = exact_signed_distance(s0, a0)
            dr, _ = exact_signed_distance(reg.structure(s0.name), ar)
            assert np.max(np.abs(dr - d0)) < tol, s0.name


def test_a_run_warns_when_the_scenario_is_not_registered_with_its_registration_file(
        bench_case, capsys, tmp_path, model):
    """The registration file registered an image: a scenario not registered with it (the
    planned entry, or another registration) is warned about; the one written with it is not.
    Through ``tacter execute`` (a tiny open-loop plan on the scenario) and the helper."""
    from tacter_ctrl.anatomy.registered import registration_mismatch
    from tacter_ctrl.plans import Plan, PlanStats, save_plan
    from tacter_ctrl.plans.build import trajectory_from_strokes
    from tacter_ctrl.plans.identity import robot_sha256, scenario_sha256

    folder, scen_file, *_ = bench_case
    out = tmp_path / "reg_img.json"
    _register(bench_case, bench_case[5], out, capsys, "--scenario-out",
              str(folder / "warn.yaml"))
    image = json.loads(out.read_text())["image"]
    assert registration_mismatch(folder / "warn.yaml", image, out) is None
    assert registration_mismatch(folder / "warn.yaml", None, out) is None
    note = registration_mismatch(scen_file, image, out)
    assert "is not registered" in note and "scenario.registered.yaml" in note
    moved = np.array(image["base_from_image_mm"])
    moved[0, 3] += 0.5                                  # the patient moved 0.5 mm
    other = dict(image, base_from_image_mm=moved.tolist())
    assert "another image registration" in registration_mismatch(folder / "warn.yaml", other,
                                                                 out)

    def tiny_plan(scenario_file, path):
        strokes = np.zeros((3, model.n_t))
        strokes[:, 0] = [0.0, 5e-6, 1e-5]
        tr = trajectory_from_strokes(model, [0.0, 0.2, 0.4], strokes, np.zeros(3))
        save_plan(Plan(scenario=str(scenario_file), target_name="point",
                       target_point=tr.tip[-1], robot_file=str(model.robot.source),
                       planner="test", seed=0, success=True, stats=PlanStats(),
                       trajectory=tr, robot_sha256=robot_sha256(model.robot.source),
                       scenario_sha256=scenario_sha256(load_scenario(scenario_file))), path)
        return path

    for scenario_file, warned in ((scen_file, True), (folder / "warn.yaml", False)):
        plan = tiny_plan(scenario_file, tmp_path / "plan.json")
        code = main(["execute", str(plan), "--open-loop", "--registration", str(out)])
        err = capsys.readouterr().err
        assert code == 0, err
        assert ("warning:" in err and "is not registered" in err) == warned, err
