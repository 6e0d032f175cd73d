"""tacter_ctrl: robot description, section mechanics, Cosserat model, IK, control, anatomy, CLI.

Core import stays cheap: heavy parts (CasADi, trimesh) load when first used.
"""

from tacter_ctrl.errors import TacterError

__all__ = ["TacterError"]
__version__ = "0.1.0"
