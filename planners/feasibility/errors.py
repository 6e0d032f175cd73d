"""Exceptions of the feasibility studies (all :class:`tacter_ctrl.errors.TacterError`)."""

from __future__ import annotations

from tacter_ctrl.errors import InputError, TacterError


class FeasibilityError(TacterError):
    """A study that cannot be run (no scenario matched, a broken store, no scheduler)."""


class StudySpecError(InputError):
    """A study definition (scenarios, targets, robot files, limits) that cannot be used."""


class StoreError(FeasibilityError):
    """A results store that is unreadable or of another schema version."""
