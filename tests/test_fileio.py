"""The one atomic writer and the one cache-folder rule (tacter_ctrl.fileio)."""

import os
import stat

import pytest

from tacter_ctrl.fileio import atomic_output, atomic_write, cache_dir


def test_atomic_write_honours_the_umask_and_replaces(tmp_path):
    old = os.umask(0o022)
    try:
        p = atomic_write(tmp_path / "sub" / "a.json", "one")
        assert p.read_text() == "one"
        assert stat.S_IMODE(p.stat().st_mode) == 0o644          # not mkstemp's 0o600
        os.umask(0o077)
        atomic_write(p, b"two")
        assert p.read_bytes() == b"two"
        assert stat.S_IMODE(p.stat().st_mode) == 0o600
    finally:
        os.umask(old)
    assert [q.name for q in p.parent.iterdir()] == ["a.json"]   # no temporary left


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    p = atomic_write(tmp_path / "plot.png", b"old")
    with pytest.raises(RuntimeError), atomic_output(p) as tmp:
        tmp.write_bytes(b"half")
        raise RuntimeError("writer crashed")
    assert p.read_bytes() == b"old"
    assert [q.name for q in tmp_path.iterdir()] == ["plot.png"]


def test_cache_dir_rule(monkeypatch, tmp_path):
    monkeypatch.setenv("TACTER_CACHE_DIR", str(tmp_path))
    assert cache_dir("sdf") == tmp_path / "sdf"
    assert cache_dir("casadi") == tmp_path / "casadi"
    monkeypatch.delenv("TACTER_CACHE_DIR")
    assert str(cache_dir("sdf")) == os.path.expanduser("~/.cache/tacter/sdf")
    with pytest.raises(ValueError, match="plain folder name"):
        cache_dir("../x")
    # the model's and the anatomy's caches follow it
    from tacter_ctrl.anatomy.sdf import cache_dir as sdf_cache
    from tacter_ctrl.model.codegen import cache_dir as cg_cache

    monkeypatch.setenv("TACTER_CACHE_DIR", str(tmp_path))
    assert sdf_cache() == tmp_path / "sdf" and cg_cache() == tmp_path / "casadi"
