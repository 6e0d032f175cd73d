"""Entry point of the ``tacter`` console script.

Subcommands are discovered from the modules ``tacter_ctrl/cli/cmd_*.py``. Each defines
``register(subparsers) -> None`` which adds its parser and sets ``func=run`` with
``run(args) -> int``. Modules import heavy dependencies inside ``run`` so that ``tacter --help``
stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

from tacter_ctrl.errors import TacterError


def build_parser() -> argparse.ArgumentParser:
    """Return the top-level parser with every discovered subcommand registered."""
    parser = argparse.ArgumentParser(
        prog="tacter",
        description="Plan and control TACTER, a tendon-actuated concentric tube robot.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    import tacter_ctrl.cli as pkg

    for info in sorted(pkgutil.iter_modules(pkg.__path__), key=lambda m: m.name):
        if info.name.startswith("cmd_"):
            module = importlib.import_module(f"tacter_ctrl.cli.{info.name}")
            module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; user errors print one message and return 2 (no traceback)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 1
    try:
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


if __name__ == "__main__":
    sys.exit(main())
