"""Entry point of the ``tacter`` console script.

Subcommands are discovered from the modules ``tacter_ctrl/cli/cmd_*.py``. Each defines
``register(subparsers) -> None`` which adds its parser and sets ``func=run`` with
``run(args) -> int``. Modules import heavy dependencies inside ``run`` so that ``tacter --help``
stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import pkgutil
import sys
from contextlib import ExitStack

# numpy madvises transparent huge pages for its large arrays; where the kernel's THP defrag is
# "madvise", every first touch of one then compacts memory synchronously (measured on the
# 2-core reference machine: the first fill of a 130 MB array 1.5 s against 0.08 s without;
# the shipped phantoms' distance grids 32.6 -> 24.6 s of build). numpy reads this at import,
# which comes after these lines (process pools inherit it); a user's own setting wins.
os.environ.setdefault("NUMPY_MADVISE_HUGEPAGE", "0")

from tacter_ctrl.errors import TacterError

#: Commands that read scenario files get ``--allow-outside`` (mesh and label-map paths that
#: leave the scenario's folder; see :func:`tacter_ctrl.anatomy.scenario.load_scenario`).
SCENARIO_COMMANDS = ("demo", "execute", "feasibility", "plan", "register", "run", "scenario",
                     "teleop")
ALLOW_OUTSIDE_HELP = ("accept scenario mesh and label-map paths outside the scenario's folder "
                      "(absolute or ../ paths); refused by default")


def _leaf_parsers(parser: argparse.ArgumentParser):
    """``parser`` itself, or every leaf parser below its subcommands."""
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        yield parser
        return
    for action in subs:
        for child in dict.fromkeys(action.choices.values()):
            yield from _leaf_parsers(child)


def _check_rig_block(robot) -> None:
    """Parse a robot's ``rig:`` block with the hardware layer (bounds included)."""
    from hardware.rig_config import rig_config

    rig_config(robot)


def build_parser() -> argparse.ArgumentParser:
    """Return the top-level parser with every discovered subcommand registered."""
    parser = argparse.ArgumentParser(
        prog="tacter",
        description="Plan and control TACTER, a tendon-actuated concentric tube robot.",
    )
    from tacter_ctrl.version import __version__

    parser.add_argument("--version", action="version", version=f"tacter {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    import tacter_ctrl.cli as pkg

    for info in sorted(pkgutil.iter_modules(pkg.__path__), key=lambda m: m.name):
        if info.name.startswith("cmd_"):
            module = importlib.import_module(f"tacter_ctrl.cli.{info.name}")
            module.register(sub)
    from tacter_ctrl.cli.args import allow_negative_vectors

    for command in sub.choices.values():  # --target -5,0,50, --tip-force -0.1,0,0 everywhere
        allow_negative_vectors(command)
    for name in SCENARIO_COMMANDS:
        if name in sub.choices:
            for leaf in _leaf_parsers(sub.choices[name]):
                leaf.add_argument("--allow-outside", action="store_true",
                                  help=ALLOW_OUTSIDE_HELP)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; user errors print one message and return 2 (no traceback).

    Every robot file a command loads has its ``rig:`` block checked at load
    (:func:`tacter_ctrl.robot_file.rig_checks`), so a bad rig value is one line and exit 2
    from any command; ``--allow-outside`` sets ``TACTER_ALLOW_OUTSIDE=1`` for the command (and
    the worker processes it starts).
    """
    from tacter_ctrl.robot_file import rig_checks

    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 1
    _progress_to_stderr(args.command)
    try:
        with ExitStack() as stack:
            stack.enter_context(rig_checks(_check_rig_block))
            if getattr(args, "allow_outside", False):
                stack.enter_context(_environ("TACTER_ALLOW_OUTSIDE", "1"))
            return int(args.func(args) or 0)
    except TacterError as exc:
        print(f"tacter {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # output piped into head & co.
        sys.stderr.close()
        return 0
    except KeyboardInterrupt:
        print(f"tacter {args.command}: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:
        if not _caused_by_interrupt(exc):
            raise
        # Ctrl-C raised inside a C extension's callback comes back wrapped (CasADi's
        # ``DM.__array__``: "SystemError: ... returned a result with an exception set")
        print(f"tacter {args.command}: interrupted", file=sys.stderr)
        return 130


def _caused_by_interrupt(exc: BaseException) -> bool:
    """True when a ``KeyboardInterrupt`` is in the exception's cause / context chain."""
    seen = 0
    e = exc.__cause__ or exc.__context__
    while e is not None and seen < 20:
        if isinstance(e, KeyboardInterrupt):
            return True
        e, seen = e.__cause__ or e.__context__, seen + 1
    return False


def _progress_to_stderr(command: str) -> None:
    """Print the ``tacter.progress`` logger's INFO records (e.g. the first build of a
    distance grid, which takes tens of seconds) on stderr as ``tacter CMD: message``."""
    lg = logging.getLogger("tacter.progress")
    h = next((h for h in lg.handlers if isinstance(h, _StderrHandler)), None)
    if h is None and not lg.handlers:          # a handler of the caller's own is left alone
        h = _StderrHandler()
        lg.addHandler(h)
    if h is not None:       # this command's name (main() may run several in one process)
        h.setFormatter(logging.Formatter(f"tacter {command}: %(message)s"))
    lg.setLevel(logging.INFO)
    lg.propagate = False


class _StderrHandler(logging.StreamHandler):
    """A stream handler on whatever ``sys.stderr`` is when a record comes: a handler bound
    to the stream of the first ``main()`` wrote to a closed file once a caller (a test's
    capture, an embedding program) had swapped it."""

    @property
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, value):    # StreamHandler.__init__ sets it; sys.stderr is always used
        pass


class _environ:
    """Set one environment variable for a ``with`` block (restored after)."""

    def __init__(self, name: str, value: str):
        self.name, self.value = name, value

    def __enter__(self):
        self.old = os.environ.get(self.name)
        os.environ[self.name] = self.value

    def __exit__(self, *exc):
        if self.old is None:
            os.environ.pop(self.name, None)
        else:
            os.environ[self.name] = self.old


if __name__ == "__main__":
    sys.exit(main())
