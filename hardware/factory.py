"""Rigs and trackers from spec strings: one factory for every command and for Python.

::

    from hardware.factory import make_rig, make_tracker
    rig = make_rig("sim", robot, seed=0)                  # or "serial:/dev/ttyACM0"
    with rig:
        with make_tracker("sim", rig, seed=1) as tracker:  # "none" -> None, "ndi[:PORT]"
            ...

Accepted forms (:data:`RIG_FORMS`, :data:`TRACKER_FORMS`):

* rig: ``sim`` (:class:`~hardware.sim_rig.SimulatedRig`, a perturbed true robot) or
  ``serial:PORT`` (:class:`~hardware.serial_rig.SerialRig` on a serial port or pty);
* tracker: ``sim`` (:class:`~hardware.sim_tracker.SimulatedTracker`, watches a simulated rig's
  true tip), ``none`` (no tracker: open loop), ``ndi`` or ``ndi:PORT`` (NDI Aurora through
  scikit-surgerynditracker; without a port the device is probed), ``igtl:HOST:PORT`` (tip
  TRANSFORMs from an OpenIGTLink server such as PlusServer; built once a tracker class
  ``hardware.igtl_tracker.IGTLTracker`` exists, else a clear error).

Every rig is built with the robot file's ``rig:`` settings (:func:`hardware.rig_config.
rig_config`) unless a :class:`~hardware.rig_config.RigConfig` is given. Nothing here talks to a
device: rigs and trackers connect in ``connect()`` / ``with``. SI throughout (m, rad, s).
A bad spec raises :class:`SpecError`, one line naming the spec and the accepted forms.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hardware.errors import HardwareError

__all__ = ["RIG_FORMS", "TRACKER_FORMS", "RigSpec", "SpecError", "TrackerSpec",
           "check_port", "check_specs", "default_tracker_spec", "make_rig", "make_tracker",
           "parse_rig_spec", "parse_tracker_spec", "preflight", "TruthTap"]

#: accepted rig spec forms, as shown in error messages and --help
RIG_FORMS = "sim | serial:PORT"
#: accepted tracker spec forms
TRACKER_FORMS = "sim | none | ndi[:PORT] | igtl:HOST:PORT"


class SpecError(HardwareError):
    """A rig or tracker spec string that names no rig or tracker (or an unusable pair)."""


@dataclass(frozen=True)
class RigSpec:
    """A parsed rig spec. kind : ``"sim"`` or ``"serial"``; port : serial port (serial)."""

    kind: str
    port: str | None = None

    def __str__(self) -> str:
        return self.kind if self.port is None else f"{self.kind}:{self.port}"


@dataclass(frozen=True)
class TrackerSpec:
    """A parsed tracker spec. kind : ``"sim"``, ``"none"``, ``"ndi"`` or ``"igtl"``;
    port : serial port (ndi, optional) or TCP port (igtl); host : igtl host."""

    kind: str
    port: str | int | None = None
    host: str | None = None

    def __str__(self) -> str:
        if self.kind == "igtl":
            return f"igtl:{self.host}:{self.port}"
        return self.kind if self.port is None else f"{self.kind}:{self.port}"


def parse_rig_spec(spec: str | RigSpec) -> RigSpec:
    """``"sim"`` or ``"serial:PORT"`` -> :class:`RigSpec`.

    Raises
    ------
    SpecError
        Anything else (one line: the spec and the accepted forms).
    """
    if isinstance(spec, RigSpec):
        return spec
    s = str(spec).strip()
    if s == "sim":
        return RigSpec("sim")
    kind, sep, port = s.partition(":")
    if kind == "serial" and sep and port.strip():
        return RigSpec("serial", port.strip())
    hint = " (the port is missing)" if kind == "serial" else ""
    raise SpecError(f"rig {spec!r}: not a rig spec{hint}; use {RIG_FORMS}, e.g. "
                    "serial:/dev/ttyACM0")


def parse_tracker_spec(spec: str | TrackerSpec | None) -> TrackerSpec:
    """``"sim"``, ``"none"`` (or None), ``"ndi"``, ``"ndi:PORT"``, ``"igtl:HOST:PORT"`` ->
    :class:`TrackerSpec`.

    Raises
    ------
    SpecError
        Anything else, or an igtl spec without a usable port (one line).
    """
    if isinstance(spec, TrackerSpec):
        return spec
    if spec is None:
        return TrackerSpec("none")
    s = str(spec).strip()
    if s in ("sim", "none", "ndi"):
        return TrackerSpec(s)
    kind, sep, rest = s.partition(":")
    if kind == "ndi" and sep and rest.strip():
        return TrackerSpec("ndi", rest.strip())
    if kind == "igtl" and sep:
        host, sep2, port = rest.rpartition(":")
        try:
            p = int(port)
        except ValueError:
            p = -1
        if sep2 and host.strip() and 0 < p < 65536:
            return TrackerSpec("igtl", p, host.strip())
        raise SpecError(f"tracker {spec!r}: igtl needs HOST:PORT with a port 1-65535, e.g. "
                        f"igtl:127.0.0.1:18944; accepted forms: {TRACKER_FORMS}")
    raise SpecError(f"tracker {spec!r}: not a tracker spec; use {TRACKER_FORMS}")


def check_specs(rig: str | RigSpec, tracker: str | TrackerSpec | None
                ) -> tuple[RigSpec, TrackerSpec]:
    """Parse a rig and a tracker spec and refuse a pair that cannot work, before anything is
    built or connected: ``sim`` tracks only the simulated rig's true tip; a real NDI device
    cannot see the simulated rig.

    Raises
    ------
    SpecError
        A bad spec or pair (one line).
    """
    rs, ts = parse_rig_spec(rig), parse_tracker_spec(tracker)
    if ts.kind == "sim" and rs.kind != "sim":
        raise SpecError(f"tracker 'sim' watches a simulated rig's true tip, not rig "
                        f"{str(rs)!r}: use ndi[:PORT] or igtl:HOST:PORT")
    if ts.kind == "ndi" and rs.kind == "sim":
        raise SpecError(f"tracker {str(ts)!r} is a real NDI device and cannot see the "
                        "simulated rig's tip: use --tracker sim (or none)")
    return rs, ts


def check_port(rig: str | RigSpec) -> RigSpec:
    """Refuse a serial rig whose port cannot be opened, without opening it (opening a USB
    CDC port can reset the board): a device path that does not exist, or one this user may
    not read and write. URLs (``loop://``, ``socket://``) pass; a busy port shows at connect.

    Raises
    ------
    SpecError : a bad spec. SerialPortError : the port (one line, with the fix).
    """
    import os

    from hardware.errors import SerialPortError

    rs = parse_rig_spec(rig)
    if rs.kind != "serial" or "://" in str(rs.port):
        return rs
    port = str(rs.port)
    if not os.path.exists(port):
        raise SerialPortError(f"{port}: no such serial port. Is the rig plugged in? List ports "
                              "with: python -m serial.tools.list_ports")
    if not os.access(port, os.R_OK | os.W_OK):
        raise SerialPortError(f"{port}: permission denied. Add yourself to the port's group "
                              "(Linux: sudo usermod -aG dialout $USER, then log in again)")
    return rs


def preflight(rig: str | RigSpec, tracker: str | TrackerSpec | None, *,
              registration: str | Path | None = None, robot=None
              ) -> tuple[RigSpec, TrackerSpec]:
    """Everything about a run's rig, tracker and registration that can be refused before a
    plan is made or a closed loop is built (seconds to minutes): :func:`check_specs`,
    :func:`check_port` and the registration file (another robot's with ``robot``, a non-rigid
    matrix). Nothing connects; a busy port and a silent tracker show at connect.

    Raises
    ------
    SpecError, SerialPortError, RegistrationError : one line each.
    """
    rs, ts = check_specs(rig, tracker)
    check_port(rs)
    if registration is not None and ts.kind != "none":
        from hardware.registration import load_registration

        load_registration(registration, robot)
    return rs, ts


def default_tracker_spec(rig: str | RigSpec) -> str:
    """The tracker a rig spec implies when none is named: ``sim`` for the simulated rig,
    ``ndi`` (probed) for a serial rig."""
    return "sim" if parse_rig_spec(rig).kind == "sim" else "ndi"


def make_rig(spec: str | RigSpec, robot, cfg=None, *, seed: int = 0, log=None,
             initial_positions: Mapping[str, float] | None = None,
             sim: Mapping[str, Any] | None = None, serial: Mapping[str, Any] | None = None):
    """Build (not connect) the rig a spec names.

    Parameters
    ----------
    spec : ``"sim"`` | ``"serial:PORT"`` (or a :class:`RigSpec`).
    robot : TactRobot; its file's ``rig:`` settings give the rig configuration.
    cfg : RigConfig or None (default ``rig_config(robot)``).
    seed : simulated rig's seed (true-robot perturbation, sensor noise).
    log : telemetry log path (.mcap) or None.
    initial_positions : axis name -> m (rad) the simulated rig starts at (ignored by a serial
        rig, which starts where the device is).
    sim, serial : extra keyword arguments for :class:`~hardware.sim_rig.SimulatedRig`
        (``dt`` s, ``sensor_errors``, ``realtime``, ...) or :class:`~hardware.serial_rig.
        SerialRig` (``baudrate``, timeouts in s); the other kind's are ignored.

    Returns
    -------
    hardware.interfaces.Rig, not connected.

    Raises
    ------
    SpecError : a bad spec.
    """
    rs = parse_rig_spec(spec)
    if cfg is None:
        from hardware.rig_config import rig_config

        cfg = rig_config(robot)
    if rs.kind == "sim":
        from hardware.sim_rig import SimulatedRig

        kw = dict(sim or {})
        if initial_positions is not None:
            kw["initial_positions"] = dict(initial_positions)
        return SimulatedRig(robot, cfg, seed=seed, log=log, **kw)
    from hardware.serial_rig import SerialRig

    return SerialRig(str(rs.port), robot, cfg, log=log, **dict(serial or {}))


def make_tracker(spec: str | TrackerSpec | None, rig, *, seed: int = 0, log=None,
                 ndi: Mapping[str, Any] | None = None,
                 igtl: Mapping[str, Any] | None = None,
                 registration: str | Path | None = None, robot=None,
                 truth: str | TrackerSpec | None = None):
    """Build (not connect) the tracker a spec names, or None for ``"none"``.

    Parameters
    ----------
    spec : ``"sim"`` | ``"none"`` | ``"ndi[:PORT]"`` | ``"igtl:HOST:PORT"`` (or a
        :class:`TrackerSpec`, or None = ``"none"``).
    rig : the rig it watches (``sim`` needs a rig that knows its true tip: the simulated rig).
    seed : simulated tracker's seed (noise, dropouts).
    log : telemetry log or None.
    ndi, igtl : extra keyword arguments for the NDI adapter (``romfiles``, ``rate_hz`` Hz) or
        the OpenIGTLink tracker (``device``, ...).
    registration : path of a registration JSON (``tacter register``) or None: the tracker is
        then seen in the robot base frame (:class:`hardware.registration.RegisteredTracker`);
        a file of another robot (``robot``) or with a non-rigid matrix is refused.
    robot : the robot the registration must belong to.
    truth : ``"igtl:HOST:PORT"`` or None. Diagnostics on the rig emulator (``tacter
        rig-emulator --tracker-port``): while the tracker is connected the rig tells its true
        tip, the emulator's noise-free ``TrueTipToTracker`` mapped by the same registration,
        so a run is scored against it (registration error included) instead of against the
        noisy tracker.

    Returns
    -------
    hardware.interfaces.Tracker (not connected) or None.

    Raises
    ------
    SpecError : a bad spec, ``sim`` on a rig without a true tip, ``ndi`` on the simulated rig,
        or ``igtl`` before an OpenIGTLink tracker class exists in this build.
    """
    tracker = _make_tracker(parse_tracker_spec(spec), rig, seed=seed, log=log, ndi=ndi,
                            igtl=igtl)
    ts = None if truth is None else parse_tracker_spec(truth)
    if ts is not None and (ts.kind != "igtl" or tracker is None):
        raise SpecError(f"truth {str(ts)!r}: expected igtl:HOST:PORT (the rig emulator's "
                        "tracker server) and a tracker to score beside")
    if tracker is None or (registration is None and ts is None):
        return tracker
    from hardware.registration import RegisteredTracker, load_registration

    reg = None if registration is None else load_registration(registration, robot)
    if reg is not None:
        tracker = RegisteredTracker(tracker, reg, rig=rig)
    if ts is None:
        return tracker
    from hardware.emulator import TRUTH_NOW_DEVICE, TRUTH_NOW_PERIOD
    from hardware.igtl_tracker import IGTLTracker

    if ts.port is None:
        raise SpecError(f"truth {str(ts)!r}: expected igtl:HOST:PORT with a port")
    seen = IGTLTracker(str(ts.host), int(ts.port), device=TRUTH_NOW_DEVICE,
                       rate_hz=1.0 / TRUTH_NOW_PERIOD)
    return TruthTap(tracker, RegisteredTracker(seen, reg), rig)


class TruthTap:
    """A tracker that gives ``rig`` a ``true_tip_pose()`` (from construction to close; it
    answers while connected) from a second, noise-free stream (the rig emulator's
    ``TrueTipToTracker``, registered like the tracker): newest sample, (position (3,) m,
    rotation (3, 3)) in the tracker's output frame. Everything else is the tracker's."""

    def __init__(self, tracker, truth, rig):
        self.inner, self.truth, self.rig = tracker, truth, rig
        self._last = None
        self._live = False
        # from construction on, so a run built before anything connects scores against it
        rig.true_tip_pose = self._pose

    def connect(self):
        self.inner.connect()
        try:
            self.truth.connect()
        except BaseException:
            self.inner.close()
            raise
        self._live = True
        return self

    def close(self) -> None:
        self._live = False
        self.rig.__dict__.pop("true_tip_pose", None)
        try:
            self.truth.close()
        finally:
            self.inner.close()

    def __enter__(self):
        return self.connect()

    def __exit__(self, *exc) -> None:
        self.close()

    def _pose(self, t: float | None = None):
        if not self._live:
            raise HardwareError("the true tip stream is not connected (connect the tracker)")
        for f in self.truth.read():
            if f.valid:
                self._last = f
        if self._last is None:
            raise HardwareError("the rig emulator sent no TrueTipToTracker sample yet")
        return self._last.position.copy(), self._last.rotation.copy()

    def __getattr__(self, name):
        return getattr(self.inner, name)


def _make_tracker(ts: TrackerSpec, rig, *, seed: int, log, ndi, igtl):
    if ts.kind == "none":
        return None
    from hardware.capabilities import KnowsTrueTip

    simulated = isinstance(rig, KnowsTrueTip)
    if ts.kind == "sim":
        if not simulated:
            raise SpecError(f"tracker 'sim' watches a simulated rig's true tip; this rig "
                            f"({type(rig).__name__}) has none: use ndi[:PORT] or "
                            f"igtl:HOST:PORT")
        from hardware.sim_tracker import SimulatedTracker

        return SimulatedTracker(rig, seed=seed, log=log)
    if ts.kind == "ndi":
        if simulated:
            raise SpecError(f"tracker {str(ts)!r} is a real NDI device and cannot see the "
                            "simulated rig's tip: use --tracker sim (or none)")
        from hardware.ndi import AuroraTracker

        port = None if ts.port is None else str(ts.port)
        return AuroraTracker(port, log=log, **dict(ndi or {}))
    from hardware.igtl_tracker import IGTLTracker

    if ts.host is None or ts.port is None:  # the parser gives igtl both; a bug if reached
        raise SpecError(f"tracker {str(ts)!r}: expected igtl:HOST:PORT")
    return IGTLTracker(str(ts.host), int(ts.port), log=log, **dict(igtl or {}))
