"""Declared capabilities of rigs beyond :class:`hardware.interfaces.Rig` (typing protocols).

Code that can use an optional capability tests for the protocol (``isinstance(rig,
KnowsTrueTip)``) instead of probing attribute names, so the capability is written down once
and a type checker sees it.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

__all__ = ["KnowsHostClock", "KnowsTrueBody", "KnowsTrueTip"]


@runtime_checkable
class KnowsTrueTip(Protocol):
    """A rig that can tell its true tip (the simulated rig; the emulator behind a serial rig
    could too): scoring then uses the truth rather than the tracker."""

    def true_tip_pose(self, t: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Ground-truth tip at rig time ``t`` (default now): position (3,) m and rotation
        (3, 3), in the rig's base frame."""
        ...


@runtime_checkable
class KnowsTrueBody(Protocol):
    """A rig that can tell its true backbone (the simulated rig with the model plant): the
    executed body's clearance is then scored on the truth rather than on the model at the
    measured state."""

    def true_body(self, t: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Ground-truth backbone at rig time ``t`` (default now): nodes (k, 3) m in the
        rig's base frame (at zero insertion, the base stage applied) and the body radius at
        each node (k,) m. Raises NotImplementedError when the rig's plant has no backbone."""
        ...


@runtime_checkable
class KnowsHostClock(Protocol):
    """A rig whose clock runs apart from this host's (a device behind a link, the serial
    rig) and that estimates the offset between them from every frame it receives: a tracker
    stamped on the host's clock is put on the rig's with it."""

    def clock_offset(self) -> float:
        """Rig clock minus this host's ``time.monotonic()`` now, s (NaN before a frame)."""
        ...
