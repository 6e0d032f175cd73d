"""``import tacter``: the same front door as :mod:`tacter_ctrl` (the workflow API, SI inside).

::

    import tacter
    plan = tacter.plan_to(tacter.load_scenario("typical"), "sphenoid_ostium")

Every public name of :mod:`tacter_ctrl` resolves here lazily; the packages themselves are
``tacter_ctrl``, ``planners``, ``estimators``, ``hardware`` and ``scenarios``.
"""

from __future__ import annotations

import tacter_ctrl as _tc

__version__ = _tc.__version__
__all__ = list(_tc.__all__)


def __getattr__(name: str):
    if name in _tc.__all__:
        return getattr(_tc, name)
    raise AttributeError(f"module 'tacter' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
