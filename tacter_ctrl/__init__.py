"""tacter_ctrl: robot description, section mechanics, Cosserat model, IK, control, anatomy, CLI.

The front door is the workflow API (:mod:`tacter_ctrl.workflow`), re-exported here::

    import tacter_ctrl as tc
    sc = tc.load_scenario("typical")
    plan = tc.plan_to(sc, "sphenoid_ostium")
    ex = tc.execute(plan, rig="sim", closed_loop=True)
    tc.report(plan, ex).plot()

SI inside (m, rad, s, N). Core import stays cheap: the names below load their modules (and
CasADi, OMPL, trimesh) when first used (PEP 562 ``__getattr__``).
"""

from __future__ import annotations

from tacter_ctrl.errors import InputError, TacterError
from tacter_ctrl.version import __version__

#: public name -> module that defines it (loaded on first use)
_LAZY = {
    **dict.fromkeys(("load_scenario", "load_robot", "plan_to", "execute", "report", "run",
                     "RunReport", "scenario_path", "make_rig", "make_tracker",
                     "parse_rig_spec", "parse_tracker_spec", "check_specs", "RIG_FORMS",
                     "TRACKER_FORMS"), "tacter_ctrl.workflow"),
    "ExecutionResult": "tacter_ctrl.control.executor",
    "ExecutionOptions": "tacter_ctrl.control.executor",
    "Plan": "tacter_ctrl.plans",
    "load_plan": "tacter_ctrl.plans",
    "save_plan": "tacter_ctrl.plans",
    "TactModel": "tacter_ctrl.model",
    "Robot": "tacter_ctrl.robot",
    "Scenario": "tacter_ctrl.anatomy",
}

__all__ = ["InputError", "TacterError", "__version__", *sorted(_LAZY)]


def __getattr__(name: str):
    mod = _LAZY.get(name)
    if mod is None:
        raise AttributeError(f"module 'tacter_ctrl' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(mod), name)
    globals()[name] = value          # later look-ups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
