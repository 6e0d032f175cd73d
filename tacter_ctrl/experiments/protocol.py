"""The paper's validation protocol as data: configurations, strokes, steps (SI inside).

Paper (Experiments): thirteen configurations — outer robot straight or bent (OS/OB) x inner
robot fully sheathed, half or fully translated (IN/IH/IF: 0 / 15.90 / 30.22 mm with the outer
straight, 0 / 15.28 / 30.36 mm with it bent) x left or right inner tendon (L/R), plus the inner
robot alone. Both robots are stepped to their maximum tendon stroke (4 mm inner, 7 mm outer) in
15 steps (0.267 mm and 0.467 mm per step).

A real bench cannot always reach the paper's numbers, and neither can ours: each series stops
early at the tension ceiling (7.7 N with the 15 N sensor) or at an axis' travel, and the
runner records where and why (:class:`SeriesStop`). Translations beyond the translation
stage's travel (30.22 / 30.36 mm vs 30 mm) are clamped to the travel and reported.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from tacter_ctrl.experiments.errors import ExperimentError

INNER_STATES = ("IN", "IH", "IF")

#: The paper's configuration table: inner translation (m) per outer state (OS straight, OB
#: bent) for IN / IH / IF (fully sheathed, half, fully translated). The one copy, used by
#: :func:`paper13` and :func:`tacter_ctrl.experiments.trajectories.paper_configurations`.
PAPER_TRANSLATIONS = {"OS": (0.0, 15.90e-3, 30.22e-3), "OB": (0.0, 15.28e-3, 30.36e-3)}


@dataclass(frozen=True)
class Configuration:
    """One configuration of the protocol.

    name : str — the paper's label, e.g. ``"OB-IF-R"``; ``"IO-L"`` is the inner robot alone.
    outer_bent : bool — the outer tendon is stepped first (OB), or left slack (OS).
    inner : ``"IN"``, ``"IH"``, ``"IF"`` or ``"IO"`` (inner robot alone).
    tendon : ``"L"`` or ``"R"`` — which inner tendon is loaded.
    translation : m — inner translation the paper gives (before clamping to the travel).
    """

    name: str
    outer_bent: bool
    inner: str
    tendon: str
    translation: float

    @property
    def outer(self) -> str:
        """``"OS"``, ``"OB"`` or ``"IO"`` (inner alone)."""
        return "IO" if self.inner == "IO" else ("OB" if self.outer_bent else "OS")

    @property
    def group(self) -> tuple[str, str]:
        """Table group: (outer, inner), left and right pooled."""
        return (self.outer, self.inner)


@dataclass(frozen=True)
class Protocol:
    """A validation protocol.

    Attributes
    ----------
    name : str
    configurations : tuple of Configuration, in the order they are run.
    steps : int — steps to the maximum stroke (15).
    inner_max_stroke, outer_max_stroke : m (4 mm, 7 mm).
    unload : bool — also step back down (the paper records loading only; the unloading poses
        are what lets the calibration separate friction from stiffness). Tables use loading
        poses only.
    settle : s — dwell after an axis reaches its setpoint, before the recording window.
    window : s — recording window per pose (tracker samples averaged by median).
    ceiling_margin : a series stops before a step predicted (from the last two poses) to
        exceed this fraction of the rig's tension ceiling, or after a pose above it.
    move_timeout : s — extra time allowed beyond travel / max speed for a move.
    """

    name: str
    configurations: tuple[Configuration, ...]
    steps: int = 15
    inner_max_stroke: float = 4e-3
    outer_max_stroke: float = 7e-3
    unload: bool = True
    settle: float = 0.15
    window: float = 0.25
    ceiling_margin: float = 0.9
    move_timeout: float = 2.0
    notes: tuple[str, ...] = field(default_factory=tuple)

    def with_options(self, **kw) -> Protocol:
        """A copy with some fields replaced (ExperimentError on an unknown field or bad
        value)."""
        try:
            out = replace(self, **kw)
        except TypeError as exc:
            raise ExperimentError(f"protocol option: {exc}") from None
        out.validate()
        return out

    def validate(self) -> None:
        if self.steps < 1:
            raise ExperimentError(f"protocol {self.name}: steps must be >= 1, got {self.steps}")
        for f in ("inner_max_stroke", "outer_max_stroke", "window"):
            if not getattr(self, f) > 0:
                raise ExperimentError(f"protocol {self.name}: {f} must be > 0")
        if not 0 < self.ceiling_margin <= 1:
            raise ExperimentError(f"protocol {self.name}: ceiling_margin must be in (0, 1]")
        if not self.configurations:
            raise ExperimentError(f"protocol {self.name}: no configurations")

    def only(self, names) -> Protocol:
        """The same protocol restricted to the named configurations (in protocol order)."""
        names = list(names)
        known = {c.name for c in self.configurations}
        bad = [n for n in names if n not in known]
        if bad:
            raise ExperimentError(f"unknown configuration(s) {', '.join(bad)}; known: "
                                  f"{', '.join(c.name for c in self.configurations)}")
        return replace(self, configurations=tuple(c for c in self.configurations
                                                  if c.name in names))


def paper13() -> Protocol:
    """The paper's thirteen configurations (OS/OB x IN/IH/IF x L/R, plus the inner alone)."""
    confs = []
    for bent in (False, True):
        for state, t in zip(INNER_STATES, PAPER_TRANSLATIONS["OB" if bent else "OS"],
                            strict=True):
            for side in ("L", "R"):
                confs.append(Configuration(f"{'OB' if bent else 'OS'}-{state}-{side}", bent,
                                           state, side, t))
    confs.append(Configuration("IO-L", False, "IO", "L", PAPER_TRANSLATIONS["OS"][2]))
    notes = (
        "Inner robot alone (IO-L): on the bench the outer robot is removed; a rig that cannot "
        "remove it runs IO-L with the inner robot fully translated and the outer tendon slack, "
        "and the table reports it on its own row.",
        "Series stop at the tension ceiling (margin x ceiling) or the stroke limit, whichever "
        "comes first; with the paper's section formulas the outer robot reaches the 7.7 N "
        "ceiling near 1.2 mm of stroke, so 'outer bent' uses the largest stroke the ceiling "
        "allows.",
    )
    return Protocol("paper13", tuple(confs), notes=notes)


PROTOCOLS = {"paper13": paper13}


def get_protocol(name: str) -> Protocol:
    """Protocol by name (ExperimentError lists the known ones)."""
    try:
        return PROTOCOLS[name]()
    except KeyError:
        raise ExperimentError(f"unknown protocol {name!r}; known: {', '.join(PROTOCOLS)}") \
            from None
