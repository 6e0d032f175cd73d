"""Suite-wide settings and the fixtures every module shares.

* Headless plots, interpreted CasADi (no background compiles).
* ONE cache folder per test session (``TACTER_CACHE_DIR``), shared by every test, by the
  planner's in-process environment cache and by xdist workers (the controller sets it before
  the workers start, and they inherit it): distance grids of a phantom are built once a run,
  and the folder is removed at the end of the run. Set ``TACTER_TEST_CACHE=/some/folder`` (or
  ``TACTER_CACHE_DIR``) to keep that cache between runs while iterating.
* Session-scoped robot, model, rig configuration, shipped scenarios and their fields.
* The slowest-test guard: the default run fails when any single test (set-up + call +
  tear-down) takes longer than :data:`tolerances.SLOWEST_DEFAULT_TEST_S`, so the fast tier
  stays fast. Cases that genuinely need longer are marked ``slow``.
"""

from __future__ import annotations

import os
import shutil
import tempfile

import pytest
from tolerances_suite import SLOWEST_DEFAULT_TEST_S

# the environment before any product module is imported (fixtures import them lazily)
os.environ.setdefault("MPLBACKEND", "Agg")
os.environ.setdefault("TACTER_CODEGEN", "0")
# as the CLI (tacter_ctrl/cli/main.py): no transparent-huge-page madvise on numpy's large
# arrays (synchronous compaction on first touch; the grid warm-up 18 -> 14 s wall); workers
# inherit it, and this process may have imported numpy already (a plugin): switch it off too
os.environ.setdefault("NUMPY_MADVISE_HUGEPAGE", "0")
if os.environ["NUMPY_MADVISE_HUGEPAGE"] == "0":
    import numpy as _np

    getattr(_np._core.multiarray, "_set_madvise_hugepage", lambda _on: None)(False)
if os.environ.get("TACTER_TEST_CACHE"):
    os.environ["TACTER_CACHE_DIR"] = os.environ["TACTER_TEST_CACHE"]
#: the cache folder this process made for the run (removed at its end; xdist workers inherit
#: the controller's and make none)
_OWN_CACHE: str | None = None
if not os.environ.get("TACTER_CACHE_DIR"):
    _OWN_CACHE = os.environ["TACTER_CACHE_DIR"] = tempfile.mkdtemp(prefix="tacter_test_cache_")

SHIPPED = ("typical", "narrow", "deviated")


# --------------------------------------------------------------------------- shared objects
@pytest.fixture(scope="session")
def robot():
    """The shipped TACTER robot description (SI)."""
    from tacter_ctrl.robot_file import load_robot

    return load_robot()


@pytest.fixture(scope="session")
def model(robot):
    """One :class:`TactModel` of the shipped robot for the whole session (its CasADi
    functions are built lazily per topology and shared by every test that uses it)."""
    from tacter_ctrl.model import TactModel

    return TactModel(robot)


@pytest.fixture(scope="session")
def rig_cfg(robot):
    """The shipped robot's rig configuration (SI)."""
    from hardware.rig_config import rig_config

    return rig_config(robot)


class _PaperPlans(dict):
    """name -> plan of a paper configuration, made on first use (the default run uses five of
    the twelve; each costs about 0.4 s of model solves)."""

    def __init__(self, model):
        super().__init__()
        self._model = model

    def __missing__(self, name):
        from tacter_ctrl.experiments.trajectories import paper_configurations

        plans = paper_configurations(self._model, only=(name,))
        if name not in plans:
            raise KeyError(f"{name!r} is not one of the paper's configurations")
        self[name] = plans[name]
        return self[name]


@pytest.fixture(scope="session")
def paper_plans(model):
    """The paper's twelve validation configurations as plans (``paper_configurations``),
    each made when a test first asks for it."""
    return _PaperPlans(model)


@pytest.fixture(scope="session")
def sdf_cache():
    """The session's one cache folder (distance grids), the same the product code uses."""
    from tacter_ctrl.anatomy.sdf import cache_dir

    return cache_dir()


@pytest.fixture(scope="session")
def shipped_scenarios():
    """name -> loaded :class:`Scenario` for every shipped phantom."""
    from tacter_ctrl.anatomy import list_shipped_scenarios, load_scenario, shipped_scenario

    assert set(SHIPPED) <= set(list_shipped_scenarios())
    return {n: load_scenario(shipped_scenario(n)) for n in SHIPPED}


class _Fields(dict):
    """name -> ClearanceField, built on first use (a test of one phantom builds only it)."""

    def __init__(self, scenarios):
        super().__init__()
        self._scenarios = scenarios

    def __missing__(self, name):
        from tacter_ctrl.anatomy import ClearanceField

        self[name] = ClearanceField.build(self._scenarios[name])
        return self[name]


@pytest.fixture(scope="session")
def shipped_fields(shipped_scenarios):
    """name -> ClearanceField of a shipped phantom at the product's grid spacing, built
    lazily once per session in the session cache."""
    return _Fields(shipped_scenarios)


# ------------------------------------------------------------------------- cache warm-up
def _whole_default_run(config) -> bool:
    return (not hasattr(config, "workerinput") and _default_tier(config)
            and not config.getoption("file_or_dir") and not config.getoption("keyword")
            and not config.getoption("collectonly", False))


def pytest_configure(config):
    """A whole default run builds the shipped phantoms' distance grids first, on both cores,
    one structure per task (``warm_cache``), before the test workers start: a cold cache then
    costs one balanced set-up (printed) instead of workers waiting on each other's builds
    inside whichever test touches a phantom first."""
    if not _whole_default_run(config):
        return
    import time

    from tacter_ctrl.anatomy import shipped_scenario
    from tacter_ctrl.anatomy.clearance import warm_cache

    t0 = time.perf_counter()
    secs = warm_cache([shipped_scenario(n) for n in SHIPPED], workers=2)
    config._tacter_warm = (time.perf_counter() - t0, sum(secs.values()), len(secs))


# ------------------------------------------------------------------------------ time limits
#: Per-test limit of the slow tier, s (the default tier's is pyproject's ``timeout``, 120 s):
#: the sweeps and the full studies take minutes on 2 cores, a hang still fails by name.
SLOW_TIMEOUT_S = 1800


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.get_closest_marker("slow") and not item.get_closest_marker("timeout"):
            item.add_marker(pytest.mark.timeout(SLOW_TIMEOUT_S))


# ------------------------------------------------------------------------ slowest-test guard
_DURATIONS: dict[str, float] = {}


def pytest_runtest_logreport(report):
    _DURATIONS[report.nodeid] = _DURATIONS.get(report.nodeid, 0.0) + report.duration


def _default_tier(config) -> bool:
    return (config.getoption("markexpr", "") or "").strip() == "not slow"


def pytest_sessionfinish(session, exitstatus):
    if not _DURATIONS or not _default_tier(session.config) or exitstatus != 0:
        return
    if session.config.getoption("collectonly", False) or hasattr(session.config, "workerinput"):
        return  # collection only, or an xdist worker: the controller sees every report
    if len(_DURATIONS) < 100:
        return  # a subset run while iterating, not the default run
    node, worst = max(_DURATIONS.items(), key=lambda kv: kv[1])
    if worst > SLOWEST_DEFAULT_TEST_S:
        session.config._tacter_slowest = (node, worst)
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


def pytest_unconfigure(config):
    if _OWN_CACHE:
        shutil.rmtree(_OWN_CACHE, ignore_errors=True)   # ~150 MB of grids a whole run


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    warm = getattr(config, "_tacter_warm", None)
    if warm:
        terminalreporter.write_line(
            f"distance-grid cache warm-up: {warm[2]} grids of the shipped phantoms in "
            f"{warm[0]:.1f} s wall ({warm[1]:.1f} s of build on 2 processes)")
    slowest = getattr(config, "_tacter_slowest", None)
    if slowest:
        node, worst = slowest
        terminalreporter.write_line(
            f"FAILED slowest-test guard: {node} took {worst:.1f} s in the default run "
            f"(limit {SLOWEST_DEFAULT_TEST_S:.0f} s): make it faster or mark it slow",
            red=True)
