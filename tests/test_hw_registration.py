"""Registration maths and files: our Arun fit against scikit-surgerycore's, Fitzpatrick's FRE
and TRE against Monte-Carlo trials with 0.5 mm fiducial noise, Slicer markups in RAS and LPS,
the tracker -> base fit recovering a known transform from straight poses, and the file's
refusals (another robot, a non-rigid matrix)."""

import json
import math

import numpy as np
import pytest
from tolerances_hw import ARUN_VS_SKSURGERY, FITZPATRICK_REL

from hardware.registration import (
    Registration,
    RegistrationError,
    apply,
    arun_fit,
    expected_fre,
    fit_tracker_to_base,
    fitzpatrick_tre,
    homogeneous,
    load_registration,
    read_markups,
    register_fiducials,
    robot_identity,
    save_registration,
)


def _random_rigid(rng):
    q = rng.standard_normal(4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                  [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                  [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    return R, rng.uniform(-0.2, 0.2, 3)


def test_arun_matches_scikit_surgerycore_and_inverts_a_known_motion():
    from sksurgerycore.algorithms.procrustes import orthogonal_procrustes

    rng = np.random.default_rng(1)
    for _ in range(20):
        R, t = _random_rigid(rng)
        P = rng.uniform(-0.05, 0.05, (8, 3))
        Q = P @ R.T + t + rng.normal(0, 1e-3, P.shape)
        R1, t1 = arun_fit(P, Q)
        R2, t2, _ = orthogonal_procrustes(Q, P)
        np.testing.assert_allclose(R1, R2, atol=ARUN_VS_SKSURGERY)
        np.testing.assert_allclose(t1, np.ravel(t2), atol=ARUN_VS_SKSURGERY)
        R0, t0 = arun_fit(P, P @ R.T + t)                     # exact data: exact answer
        np.testing.assert_allclose(R0, R, atol=1e-12)
        np.testing.assert_allclose(t0, t, atol=1e-12)
    with pytest.raises(RegistrationError, match="collinear"):
        arun_fit(np.outer(np.arange(4.0), [1, 2, 3]), np.outer(np.arange(4.0), [1, 2, 3]))


def test_fre_and_tre_match_fitzpatrick_within_20_percent():
    """0.5 mm isotropic FLE (3-D RMS), 6 fiducials around a head-sized volume, 4 targets."""
    rng = np.random.default_rng(7)
    F = np.array([[60, 0, 0], [-55, 10, 5], [0, 70, 10], [5, -65, 0], [10, 5, 80],
                  [-20, -15, 60]], float) * 1e-3
    targets = np.array([[0, 0, 0], [30, 20, 40], [-40, 30, -20], [80, 80, 80]]) * 1e-3
    targets = np.vstack([targets, F.mean(axis=0)])          # last: the fiducials' centroid
    fle = 0.5e-3
    fre2, tre2, reported = [], [], []
    for _ in range(400):
        R, t = _random_rigid(rng)
        noisy = F + rng.normal(0, fle / math.sqrt(3), F.shape)
        tracked = F @ R.T + t + rng.normal(0, fle / math.sqrt(3), F.shape)
        # FLE on both sides: the effective FLE^2 is the sum
        fr = register_fiducials(noisy, tracked)
        fre2.append(fr.fre ** 2)
        tre2.append(np.sum((apply(fr.tracker_from_image, targets) - (targets @ R.T + t)) ** 2,
                           axis=1))
        reported.append((fr.fle_estimate ** 2, fr.tre_centroid ** 2,
                         fr.tre_at(targets[:1])[0] ** 2))
        np.testing.assert_allclose(np.sqrt(np.mean(fr.errors ** 2)), fr.fre, rtol=1e-12)
    fle_eff = fle * math.sqrt(2)
    fre_mc = math.sqrt(np.mean(fre2))
    assert abs(fre_mc / expected_fre(fle_eff, len(F)) - 1) < FITZPATRICK_REL
    tre_mc = np.sqrt(np.mean(tre2, axis=0))
    tre_th = fitzpatrick_tre(F, targets, fle_eff)
    np.testing.assert_allclose(tre_mc / tre_th, 1.0, atol=FITZPATRICK_REL)
    # what each registration reports (FLE from its own FRE, then Fitzpatrick's TRE at the
    # centroid and at a target) is right on average: RMS over the trials against the measured
    fle_rep, tre_c_rep, tre_0_rep = np.sqrt(np.mean(reported, axis=0))
    assert abs(fle_rep / fle_eff - 1) < FITZPATRICK_REL
    assert abs(tre_c_rep / tre_mc[-1] - 1) < FITZPATRICK_REL
    assert abs(tre_0_rep / tre_mc[0] - 1) < FITZPATRICK_REL


def _markups(path, pts_mm, system):
    cps = [{"label": f"F-{i + 1}", "position": list(map(float, p))} for i, p in
           enumerate(pts_mm)]
    path.write_text(json.dumps({"@schema": "https://raw.githubusercontent.com/slicer/slicer/"
                                           "master/Modules/Loadable/Markups/Resources/Schema/"
                                           "markups-schema-v1.0.3.json#",
                                "markups": [{"type": "Fiducial", "coordinateSystem": system,
                                             "coordinateUnits": "mm",
                                             "controlPoints": cps}]}))
    return path


def test_slicer_markups_ras_and_lps_give_the_same_registration(tmp_path):
    rng = np.random.default_rng(3)
    lps = rng.uniform(-60, 60, (5, 3))
    ras = lps * [-1, -1, 1]
    l1, P1 = read_markups(_markups(tmp_path / "a.mrk.json", lps, "LPS"))
    l2, P2 = read_markups(_markups(tmp_path / "b.mrk.json", ras, "RAS"))
    np.testing.assert_allclose(P1, P2, atol=1e-15)
    np.testing.assert_allclose(P1, lps * 1e-3)
    R, t = _random_rigid(rng)
    Q = P1 @ R.T + t
    a, b = register_fiducials(P1, Q, l1), register_fiducials(P2, Q, l2)
    np.testing.assert_allclose(a.tracker_from_image, b.tracker_from_image, atol=1e-12)
    np.testing.assert_allclose(a.tracker_from_image, homogeneous(R, t), atol=1e-12)
    bad = tmp_path / "c.mrk.json"
    bad.write_text(json.dumps({"markups": [{"coordinateSystem": "XYZ", "controlPoints": []}]}))
    with pytest.raises(RegistrationError, match="coordinateSystem"):
        read_markups(bad)


def test_tracker_to_base_fit_from_straight_poses_recovers_the_transform():
    """Collinear tips (a straight robot) + sensor orientations determine the transform; with
    a sensor offset (x, y in the tip frame) the alternating fit recovers it too."""
    rng = np.random.default_rng(5)
    R, t = _random_rigid(rng)
    B = homogeneous(R, t)                      # tracker <- base
    mp, mR = [], []
    for ins in (0.0, 0.01):
        for roll in np.radians([-20, 0, 20]):
            c, s = math.cos(roll), math.sin(roll)
            mR.append(np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]))
            mp.append(np.array([0, 0, 0.03 + ins]))
    mp, mR = np.array(mp), np.array(mR)
    d = np.array([0.4e-3, -0.3e-3, 0.0])
    qp = apply(B, mp + np.einsum("nij,j->ni", mR, d))
    qR = np.einsum("ij,njk->nik", R, mR)
    M1, d1 = fit_tracker_to_base(qp, qR, mp, mR, fit_offset=True)
    np.testing.assert_allclose(M1, np.linalg.inv(B), atol=1e-9)
    np.testing.assert_allclose(d1, d, atol=1e-9)
    M, d0 = fit_tracker_to_base(apply(B, mp), qR, mp, mR)          # no offset in the data
    np.testing.assert_allclose(M, np.linalg.inv(B), atol=1e-9)
    M2, _ = fit_tracker_to_base(qp, qR, mp, mR)                     # offset ignored: biased
    assert np.max(np.abs(M2 - np.linalg.inv(B))) > 1e-4
    with pytest.raises(RegistrationError, match="collinear"):
        arun_fit(qp, mp)                       # positions alone cannot do it


def test_registration_file_round_trip_and_refusals(tmp_path, robot):
    name, sha = robot_identity(robot)
    R, t = _random_rigid(np.random.default_rng(2))
    reg = Registration(homogeneous(R, t), name, sha, 0.1e-3, 0.2e-3, 4, 2)
    p = save_registration(reg, tmp_path / "reg.json")
    back = load_registration(p, robot)
    np.testing.assert_allclose(back.base_from_tracker, reg.base_from_tracker, atol=1e-15)
    assert abs(back.fre - 0.1e-3) < 1e-12
    data = json.loads(p.read_text())
    other = dict(data, robot="other", robot_sha256="0" * 64)
    (tmp_path / "other.json").write_text(json.dumps(other))
    with pytest.raises(RegistrationError, match="robot: made for 'other'"):
        load_registration(tmp_path / "other.json", robot)
    scaled = dict(data, tracker_to_base_mm=(np.array(data["tracker_to_base_mm"]) * 1.01)
                  .tolist())
    (tmp_path / "scaled.json").write_text(json.dumps(scaled))
    with pytest.raises(RegistrationError, match="not a rigid transform"):
        load_registration(tmp_path / "scaled.json", robot)
