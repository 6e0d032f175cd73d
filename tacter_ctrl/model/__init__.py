"""Cosserat statics of concentric tendon robots (TACT), built in CasADi.

``tacter_ctrl.model`` knows nothing of planners, hardware or files: it takes a
:class:`tacter_ctrl.robot.Robot` and an :class:`Actuation` (SI) and returns typed results.
"""

from tacter_ctrl.model.actuation import Actuation, actuation_from_names, input_names, pack
from tacter_ctrl.model.result import FKResult, TipJacobian
from tacter_ctrl.model.tact_model import TactModel

__all__ = ["Actuation", "FKResult", "TactModel", "TipJacobian", "actuation_from_names",
           "input_names", "pack"]
