"""Architecture rules read from the source with ``ast`` (no imports executed).

* Layers (docs/architecture.md): a module may import its own layer and the layers below it,
  never one above. Imports inside functions count too (a lazy import is still a dependency).
* No function in the package is longer than :data:`MAX_FUNCTION_LINES` lines, except the
  known ones listed here with the issue that splits them (a new long function fails; a listed
  one that got short fails too, so the list stays true).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("tacter_ctrl", "planners", "estimators", "hardware", "scenarios", "tacter")

#: docs/architecture.md, bottom to top; a group imports only groups of its rank or below
LAYERS: tuple[tuple[str, ...], ...] = (
    ("tacter_ctrl.fileio", "tacter_ctrl.errors", "tacter_ctrl.version", "scenarios"),
    ("tacter_ctrl.yaml_io",),
    ("tacter_ctrl.robot", "tacter_ctrl.sections", "tacter_ctrl.robot_file"),
    ("tacter_ctrl.model",),
    ("tacter_ctrl.plans",),
    ("tacter_ctrl.anatomy",),
    ("tacter_ctrl.ik",),
    ("hardware",),
    ("estimators",),
    ("planners",),
    ("tacter_ctrl.control",),
    ("tacter_ctrl.experiments",),
    ("tacter_ctrl.workflow",),
    ("tacter_ctrl.cli",),
    ("tacter", "tacter_ctrl"),        # the front doors: alias package, lazy re-exports
)
RANK = {g: r for r, groups in enumerate(LAYERS) for g in groups}
#: the layers that must never see the workflow or the CLI (issue 15's acceptance)
LOWER = ("tacter_ctrl.model", "tacter_ctrl.plans", "tacter_ctrl.anatomy", "tacter_ctrl.ik",
         "planners", "estimators",
         "hardware", "tacter_ctrl.robot", "tacter_ctrl.sections", "tacter_ctrl.robot_file",
         "tacter_ctrl.fileio", "tacter_ctrl.errors", "tacter_ctrl.yaml_io", "tacter_ctrl.control",
         "tacter_ctrl.experiments")

MAX_FUNCTION_LINES = 120
#: "path:function" -> issue that splits it (none left: add one only with its issue number)
KNOWN_LONG_FUNCTIONS: dict[str, int] = {}


def group(module: str) -> str | None:
    """The layer group of a dotted module name (None: not ours)."""
    parts = module.split(".")
    if parts[0] not in PACKAGES:
        return None
    if parts[0] == "tacter_ctrl" and len(parts) > 1:
        return f"tacter_ctrl.{parts[1]}"
    return parts[0]


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported_modules(module: str, source: str, is_package: bool = False) -> list[tuple[str, int]]:
    """(imported module, line) for every import statement in ``source``, relative ones
    resolved against ``module``."""
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out.extend((a.name, node.lineno) for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".") if is_package else module.split(".")[:-1]
                base = base[:len(base) - (node.level - 1)]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            out.append((name, node.lineno))
    return out


def violations(module: str, source: str, is_package: bool = False) -> list[str]:
    """Imports in ``source`` (of ``module``) that reach above its layer."""
    g = group(module)
    bad = []
    for name, line in imported_modules(module, source, is_package):
        h = group(name)
        if h is None or h == g:
            continue
        if h not in RANK or g not in RANK:
            bad.append(f"{module}:{line}: {name} (group {h!r} or {g!r} is in no layer: add "
                       "it to LAYERS and docs/architecture.md)")
        elif RANK[h] > RANK[g]:
            bad.append(f"{module}:{line}: imports {name} (layer {h} is above {g})")
    return bad


def _sources():
    for pkg in PACKAGES:
        for f in sorted((ROOT / pkg).rglob("*.py")):
            yield f, module_name(f), f.read_text()


def test_no_layer_imports_a_layer_above_it():
    bad = [v for f, m, src in _sources() for v in violations(m, src, f.name == "__init__.py")]
    assert not bad, "\n".join(bad)


def test_lower_layers_never_import_workflow_or_cli():
    bad = []
    for f, m, src in _sources():
        if group(m) in LOWER:
            for name, line in imported_modules(m, src, f.name == "__init__.py"):
                if group(name) in ("tacter_ctrl.workflow", "tacter_ctrl.cli", "tacter"):
                    bad.append(f"{f.relative_to(ROOT)}:{line}: {name}")
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("module, source", [
    ("tacter_ctrl.model.rod", "from tacter_ctrl.workflow import run\n"),
    ("hardware.sim_rig", "def f():\n    import tacter_ctrl.cli.main\n"),
    ("planners.pipeline", "from tacter_ctrl.control.executor import execute_plan\n"),
    ("tacter_ctrl.ik.solver", "from ..anatomy import load_scenario\nfrom ..workflow import x\n"),
    ("estimators.kalman", "import planners.pipeline as p\n"),
    ("tacter_ctrl.anatomy.sdf", "from tacter_ctrl.ik import IKSolver\n"),
])
def test_the_checker_catches_a_planted_upward_import(module, source):
    assert violations(module, source)


def test_the_checker_allows_downward_and_sideways_imports():
    assert not violations("tacter_ctrl.workflow", "from planners.pipeline import plan\n"
                          "import tacter_ctrl.control.engine\nimport numpy\n")
    assert not violations("tacter_ctrl.robot", "from tacter_ctrl.sections import Section\n")
    assert not violations("tacter_ctrl.control.engine", "from . import executor\n")


def long_functions(source: str, limit: int = MAX_FUNCTION_LINES) -> dict[str, int]:
    """name -> lines of every function (methods too) longer than ``limit`` lines."""
    out = {}
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            n = node.end_lineno - node.lineno + 1
            if n > limit:
                out[node.name] = n
    return out


def test_no_new_function_over_120_lines():
    found = {f"{f.relative_to(ROOT).as_posix()}:{name}": n
             for f, _, src in _sources() for name, n in long_functions(src).items()}
    new = {k: n for k, n in found.items() if k not in KNOWN_LONG_FUNCTIONS}
    assert not new, (f"functions over {MAX_FUNCTION_LINES} lines (split them into phases or "
                     f"helpers): {new}")
    stale = set(KNOWN_LONG_FUNCTIONS) - set(found)
    assert not stale, f"no longer over {MAX_FUNCTION_LINES} lines: drop {stale} from the list"


def test_long_function_counter_counts_lines():
    body = "".join(f"    x{i} = {i}\n" for i in range(MAX_FUNCTION_LINES))
    assert long_functions(f"def long():\n{body}") == {"long": MAX_FUNCTION_LINES + 1}
    assert long_functions("class A:\n    def short(self):\n        return 1\n") == {}
