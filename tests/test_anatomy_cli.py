"""``tacter scenario check/show/generate``."""

from __future__ import annotations

from anatomy_fixtures import write_scene

from tacter_ctrl.cli.main import main


def test_check_shipped_prints_summary(capsys):
    assert main(["scenario", "check", "typical"]) == 0
    out = capsys.readouterr().out
    for word in ("pituitary", "critical", "watertight" if False else "closed", "sellar_face",
                 "mm to", "unreachable", "OK"):
        assert word in out


def test_show_writes_pngs_and_3d(tmp_path):
    assert main(["scenario", "show", "narrow", "-o", str(tmp_path)]) == 0
    for name in ("axial.png", "sagittal.png", "slices.png", "scene.glb", "scene.html"):
        f = tmp_path / name
        assert f.is_file() and f.stat().st_size > 1000, name
    assert (tmp_path / "axial.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (tmp_path / "scene.glb").read_bytes()[:4] == b"glTF"


def test_generate_then_check(tmp_path, capsys):
    assert main(["scenario", "generate", "deviated", "-o", str(tmp_path), "--seed", "3"]) == 0
    assert main(["scenario", "check", str(tmp_path / "deviated" / "scenario.yaml")]) == 0


def test_bad_file_exit_2_without_traceback(tmp_path, capsys):
    p = write_scene(tmp_path, targets=[{"name": "bad", "point_mm": [10, -30, 20]}])
    assert main(["scenario", "check", str(p)]) == 2
    err = capsys.readouterr().err
    assert "inside critical structure 'ball'" in err and "Traceback" not in err
