"""Compiled model code: same results as the interpreted functions, cached, with a fallback."""

import shutil

import numpy as np
import pytest
from model_fixtures import elastica_rod

from tacter_ctrl.model import TactModel, codegen


def _need_compiler():
    if not any(shutil.which(c) for c in ("gcc", "cc", "clang")):
        pytest.skip("no C compiler on this machine: the interpreted fallback is what runs")


def test_compilation_builds_caches_and_loads_a_small_function(monkeypatch, tmp_path):
    """The compile -> cache -> load path on a two-line function (the model's own compile is
    the slow test below: 10-30 s of gcc)."""
    import casadi as ca

    _need_compiler()
    monkeypatch.setenv("TACTER_CODEGEN", "1")
    monkeypatch.setenv("TACTER_CACHE_DIR", str(tmp_path))
    x = ca.SX.sym("x", 2)
    f = ca.Function("tiny", [x], [ca.sin(x[0]) * x[1], ca.dot(x, x)])
    job = codegen.start({"f": f})
    got = job.poll(wait=True)
    assert got is not None and not job.failed
    libs = list((tmp_path / "casadi").glob("tact_*.so"))
    assert len(libs) == 1
    a = [float(v) for v in got["f"]([0.3, 2.0])]
    b = [float(v) for v in f([0.3, 2.0])]
    assert np.allclose(a, b, atol=1e-15)
    again = codegen.start({"f": f})              # cached: nothing to compile
    assert again._proc is None and again.poll() is not None


@pytest.mark.slow
def test_compiled_functions_match_interpreted(monkeypatch, tmp_path):
    _need_compiler()
    monkeypatch.setenv("TACTER_CODEGEN", "1")
    monkeypatch.setenv("TACTER_CACHE_DIR", str(tmp_path))
    robot = elastica_rod()
    act_load = dict(tip_force=(0.3, 0.1, -0.2), tip_moment=(0.0, 0.01, 0.002))
    compiled = TactModel(robot, step=5e-3)
    act = compiled.actuation(**act_load)
    assert compiled.wait_compiled(act)
    assert list((tmp_path / "casadi").glob("tact_*.so"))
    monkeypatch.setenv("TACTER_CODEGEN", "0")
    plain = TactModel(robot, step=5e-3)
    a, b = compiled.solve(act), plain.solve(act)
    assert compiled.functions(compiled.topology(act)).compiled
    assert not plain.functions(plain.topology(act)).compiled
    assert np.allclose(a.tip_position, b.tip_position, atol=1e-12)
    assert np.allclose(a.backbone, b.backbone, atol=1e-12)
    # A second model finds the cached library without compiling again.
    monkeypatch.setenv("TACTER_CODEGEN", "1")
    again = TactModel(robot, step=5e-3)
    fn = again.functions(again.topology(act))
    assert fn.compiled


def test_codegen_off_means_no_compiler(monkeypatch):
    monkeypatch.setenv("TACTER_CODEGEN", "0")
    assert codegen.compiler() is None
    assert codegen.start({}) is None
