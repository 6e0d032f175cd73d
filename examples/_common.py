"""Shared by the examples: the fast switch and the output folder (not an example itself).

``--fast`` or ``TACTER_EXAMPLES_FAST=1`` shrinks an example (the test suite runs every
example that way); ``TACTER_EXAMPLES_OUT`` is where they write (default ``./example_output``).
"""

import os
import sys
from pathlib import Path

FAST = "--fast" in sys.argv[1:] or os.environ.get("TACTER_EXAMPLES_FAST") == "1"


def out_dir(name: str) -> Path:
    """A folder for one example's files."""
    root = Path(os.environ.get("TACTER_EXAMPLES_OUT", "example_output"))
    path = root / name
    path.mkdir(parents=True, exist_ok=True)
    return path
