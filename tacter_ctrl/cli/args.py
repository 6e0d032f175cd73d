"""Argument helpers shared by the ``tacter`` commands (not a command: no ``cmd_`` prefix).

* :func:`allow_negative_vectors`: ``--target -5,0,50`` parses (argparse otherwise takes
  ``-5,0,50`` for an option and says "expected one argument"); every target in the shipped
  RAS frame has a negative y, so this is the common case, not a corner.
* :func:`units_hint`: a vector given in metres where mm are expected gets a hint.
"""

from __future__ import annotations

import argparse
import re

#: a negative number or a comma-separated vector starting with one: -5, -0.1, -5,0,50, -1e-3,2
NEGATIVE_VECTOR = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?(,[-+\d.eE]*)*$")


def allow_negative_vectors(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Let ``parser`` take values such as ``-5,0,50`` and ``-0.1,0,0`` as arguments.

    argparse treats an argument that starts with ``-`` as an option unless it matches the
    parser's negative-number pattern (plain numbers only); this widens the pattern to
    comma-separated vectors. The parser must have no option that looks like a negative
    number (none of ours does).
    """
    parser._negative_number_matcher = NEGATIVE_VECTOR   # argparse's own hook (3.11-3.13)
    return parser


def units_hint(values_mm, flag: str) -> str | None:
    """A hint when every component of a mm vector is below 1 mm in size (and not all zero):
    most likely metres were given. None otherwise."""
    vals = [float(v) for v in values_mm]
    if not any(vals) or any(abs(v) >= 1.0 for v in vals):
        return None
    mm = ",".join(f"{v * 1e3:g}" for v in vals)
    given = ",".join(f"{v:g}" for v in vals)
    return (f"note: {flag} {given} is in mm, and every component is below 1 mm; if you meant "
            f"metres, write {flag} {mm}")


#: The tip sensor's OpenIGTLink TRANSFORM name when none is given (the rig emulator's).
DEFAULT_TRACKER_DEVICE = "TipToTracker"


def add_tracker_device_arg(parser: argparse.ArgumentParser) -> None:
    """``--tracker-device NAME``: the tip sensor's TRANSFORM name on an ``igtl:`` tracker
    (PLUS names it ``<Tool>To<Reference>``, e.g. ``StylusTipToTracker``)."""
    parser.add_argument("--tracker-device", default=DEFAULT_TRACKER_DEVICE, metavar="NAME",
                        help="OpenIGTLink TRANSFORM name of the tip sensor with --tracker "
                             f"igtl:... (default {DEFAULT_TRACKER_DEVICE}; PLUS: "
                             "<Tool>To<Reference>, e.g. StylusTipToTracker)")


def igtl_options(args) -> dict:
    """The ``igtl=`` keywords of :func:`hardware.factory.make_tracker` from parsed arguments
    (``--tracker-device``, when the command has it)."""
    device = getattr(args, "tracker_device", None)
    return {} if not device else {"device": device}


def add_rig_args(parser: argparse.ArgumentParser, *, tracker_note: str = "",
                 truth: bool = False, device: bool = False) -> None:
    """The options every command that moves the robot shares: ``--rig``, ``--tracker`` (the
    factory's spec strings, :mod:`hardware.factory`) and ``--registration``; with ``truth``
    also ``--truth`` (score against the rig emulator's true tip), with ``device``
    ``--tracker-device`` (:func:`add_tracker_device_arg`; the command passes
    :func:`igtl_options` to the factory)."""
    parser.add_argument("--rig", default="sim",
                        help="rig: 'sim' (simulated rig with a perturbed true robot, default) "
                             "or 'serial:PORT'")
    parser.add_argument("--tracker", default=None,
                        help="tracker: sim | none | ndi[:PORT] | igtl:HOST:PORT (default: sim "
                             "with --rig sim, ndi with a serial rig)" + tracker_note)
    parser.add_argument("--registration", default=None, metavar="REG.json",
                        help="tracker -> robot base registration from 'tacter register' (the "
                             "tracker is then read in the base frame)")
    if device:
        add_tracker_device_arg(parser)
    if truth:
        parser.add_argument("--truth", default=None, metavar="igtl:HOST:PORT",
                            help="diagnostics on 'tacter rig-emulator --tracker-port': score "
                                 "against its noise-free true tip (TrueTipToTracker, through "
                                 "the same registration) instead of the tracker")
