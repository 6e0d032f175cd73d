"""The one safe YAML reader and schema checker for robot, rig and scenario files.

Every user-edited YAML file goes through :func:`load_yaml_file` and is then read field by field
with a :class:`Fields` checker, so a bad file ends in one :class:`~tacter_ctrl.errors.TacterError`
line that names the file, the key path and the fix -- never a Python traceback.

What the reader refuses (each with its own message):

* files larger than :data:`MAX_FILE_BYTES` and bytes that are not UTF-8 text (a binary file,
  an image, a mesh given as ``--robot``);
* YAML aliases (``*name``): they are how a few hundred bytes expand into gigabytes (the
  "billion laughs" bomb). ``yaml.safe_load`` builds the whole expansion before anyone can look
  at it; refusing aliases at the composer costs nothing, and our files never need them;
* nesting deeper than :data:`MAX_DEPTH` (a recursion error in PyYAML otherwise);
* duplicate keys in a mapping (YAML keeps the last one silently: a typo or a merge accident).

:class:`Fields` reads one mapping: required / optional keys (unknown keys refused), strict
types (``true``/``false`` only for booleans -- the string ``"false"`` is refused, not truthy),
finite numbers with ranges, whole numbers, names, 3-vectors, ``[min, max]`` pairs and colours
(``'#rrggbb'`` or ``[r, g, b]``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import yaml

#: Robot and scenario files are a few kB; anything near this is not one.
MAX_FILE_BYTES = 4 * 1024 * 1024
#: Deepest nesting of mappings and lists accepted (our schemas need about 5).
MAX_DEPTH = 32

#: Builds the exception: ``error(source, field, problem)``; e.g. RobotFileError, ScenarioError.
ErrorFactory = Callable[[str, str, str], Exception]


class _Refused(yaml.YAMLError):
    """A document the safe reader refuses (alias, depth, duplicate key)."""

    def __init__(self, problem: str, mark=None):
        self.problem, self.mark = problem, mark
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
        super().__init__(where + problem)


class _SafeLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` without aliases, with a depth limit and duplicate-key check."""

    def __init__(self, stream):
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            event = self.get_event()
            raise _Refused(f"YAML aliases (*{event.anchor}) are not accepted in tacter files: "
                           "write the value out in full", event.start_mark)
        if not self.check_event(yaml.SequenceStartEvent, yaml.MappingStartEvent):
            return super().compose_node(parent, index)
        self._depth += 1
        if self._depth > MAX_DEPTH:
            raise _Refused(f"nested deeper than {MAX_DEPTH} levels: this is not a tacter file "
                           "(check for unbalanced brackets)", self.peek_event().start_mark)
        try:
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node, deep=False):
        seen: set = set()
        for key_node, _ in node.value:
            key = key_node.value if isinstance(key_node, yaml.ScalarNode) else None
            if key is not None and key in seen:
                raise _Refused(f"duplicate key {key!r}: keep one", key_node.start_mark)
            seen.add(key)
        return super().construct_mapping(node, deep=deep)


_SafeLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG,
                            _SafeLoader.construct_mapping)


def parse_yaml(text: str, source: str, error: ErrorFactory) -> Any:
    """Parse YAML text with the safe reader; ``error(source, "", problem)`` on any problem."""
    try:
        loader = _SafeLoader(text)
        try:
            return loader.get_single_data()
        finally:
            loader.dispose()
    except _Refused as exc:
        raise error(source, "", str(exc)) from None
    except yaml.YAMLError as exc:
        one_line = " ".join(str(exc).split())
        raise error(source, "", f"not valid YAML: {one_line}") from None
    except RecursionError:  # belt and braces: the depth limit should come first
        raise error(source, "", "nested too deeply: this is not a tacter file") from None


def load_yaml_file(path: str | Path, error: ErrorFactory, *, what: str = "file") -> Any:
    """Read and parse one YAML file safely.

    Parameters
    ----------
    path : str or Path
    error : callable(source, field, problem) -> Exception (raised, never returned).
    what : str, what the file is, for messages ("robot file", "scenario file").

    Returns
    -------
    The parsed document (plain dicts, lists, str, int, float, bool, None).
    """
    path = Path(path)
    src = str(path)
    if not path.is_file():
        raise error(src, "", f"{what} not found: check the path")
    try:
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise error(src, "", f"{size / 2**20:.1f} MiB is far too large for a {what} "
                        f"(limit {MAX_FILE_BYTES // 2**20} MiB): is this the right file?")
        raw = path.read_bytes()
    except OSError as exc:
        raise error(src, "", f"cannot read the {what}: {exc.strerror}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(src, "", f"not a text file (byte 0x{raw[exc.start]:02x} at offset "
                    f"{exc.start} is not UTF-8): give the YAML {what}, not a binary "
                    "file") from None
    if "\x00" in text:
        raise error(src, "", f"not a text file (contains NUL bytes): give the YAML {what}")
    return parse_yaml(text, src, error)


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


class Fields:
    """Field-aware reader of one mapping of a file; errors name the dotted key path.

    Parameters
    ----------
    source : str, the file (for messages).
    where : str, dotted path of this mapping in the file (``""`` at the top).
    data : the parsed mapping.
    required, optional : sets of key names; other keys are refused (typos surface).
    error : callable(source, field, problem) -> Exception.
    """

    def __init__(self, source: str, where: str, data: Any, required=(), optional=(), *,
                 error: ErrorFactory):
        self.source, self.where, self.error = source, where, error
        if not isinstance(data, Mapping):
            self.fail("", f"expected a mapping (key: value lines), got {_kind(data)}")
        required, optional = set(required), set(optional)
        bad = sorted(repr(k) for k in data if not isinstance(k, str))
        if bad:
            self.fail("", f"key {bad[0]} is not a name")
        missing = sorted(required - set(data))
        if missing:
            self.fail(missing[0], "required key is missing")
        if required or optional:
            unknown = sorted(set(data) - required - optional)
            if unknown:
                allowed = ", ".join(sorted(required | optional))
                self.fail(unknown[0], f"unknown key; allowed here: {allowed}")
        self.data = data

    # -- paths and errors --------------------------------------------------------------------
    def path(self, key: str) -> str:
        if not key:
            return self.where
        return f"{self.where}.{key}" if self.where else key

    def fail(self, key: str, problem: str):
        raise self.error(self.source, self.path(key), problem)

    def sub(self, key: str, required=(), optional=()) -> Fields:
        """Checker of the nested mapping at ``key``."""
        return Fields(self.source, self.path(key), self.data.get(key), required, optional,
                      error=self.error)

    def get(self, key: str, default: Any = None) -> Any:
        return self.data.get(key, default)

    def __contains__(self, key: str) -> bool:
        return key in self.data

    # -- typed values ------------------------------------------------------------------------
    def number(self, key: str, default: float | None = None, *, positive: bool = False,
               nonnegative: bool = False, lo: float | None = None, hi: float | None = None,
               unit: str = "", why: str = "") -> float:
        """A finite number (int or float; not bool, not a string), optionally in [lo, hi]."""
        value = self.data.get(key, default)
        if value is None:
            self.fail(key, "required key is missing")
        return check_number(value, lambda p: self.fail(key, p), positive=positive,
                            nonnegative=nonnegative, lo=lo, hi=hi, unit=unit, why=why)

    def integer(self, key: str, default: int | None = None, *, lo: int | None = None,
                hi: int | None = None) -> int:
        value = self.data.get(key, default)
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(key, f"expected a whole number, got {_show(value)}")
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            self.fail(key, f"must be in [{lo if lo is not None else '-inf'}, "
                      f"{hi if hi is not None else 'inf'}], got {value}")
        return value

    def boolean(self, key: str, default: bool | None = None) -> bool:
        """``true`` or ``false`` only (the string ``"false"`` is refused, not truthy)."""
        value = self.data.get(key, default)
        if not isinstance(value, bool):
            self.fail(key, f"expected true or false (without quotes), got {_show(value)}")
        return value

    def string(self, key: str, default: str | None = None, *, choices=None) -> str:
        value = self.data.get(key, default)
        if not isinstance(value, str) or not value.strip():
            self.fail(key, f"expected a non-empty name, got {_show(value)}")
        if choices is not None and value not in choices:
            self.fail(key, f"unknown value {value!r}: use one of {', '.join(choices)}")
        return value

    def text(self, key: str, default: str = "") -> str:
        """Free text: a string, or a list of strings (joined by newlines)."""
        value = self.data.get(key, default)
        if value is None:
            return default
        if isinstance(value, list) and all(isinstance(v, str) for v in value):
            return "\n".join(value)
        if not isinstance(value, str | int | float) or isinstance(value, bool):
            self.fail(key, f"expected text, got {_kind(value)}")
        return str(value)

    def pair(self, key: str, default: tuple[float, float] | None = None, *,
             strict: bool = False) -> tuple[float, float]:
        """``[min, max]`` of finite numbers, ``min <= max`` (``min < max`` with ``strict``)."""
        value = self.data.get(key, default)
        if (not isinstance(value, list | tuple) or len(value) != 2
                or not all(_is_number(v) for v in value)):
            self.fail(key, f"expected [min, max] numbers, got {_show(value)}")
        lo, hi = float(value[0]), float(value[1])
        if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi or (strict and lo == hi):
            rel = "<" if strict else "<="
            self.fail(key, f"expected finite [min, max] with min {rel} max, got {_show(value)}")
        return lo, hi

    def vector(self, key: str, n: int = 3, default=None) -> list[float]:
        value = self.data.get(key, default)
        return check_vector(value, n, lambda p: self.fail(key, p))

    def color(self, key: str) -> tuple[float, float, float] | None:
        """``'#rrggbb'``, ``[r, g, b]`` in [0, 1] or [0, 255]; None when absent."""
        value = self.data.get(key)
        if value is None:
            return None
        return check_color(value, lambda p: self.fail(key, p))

    def mapping(self, key: str) -> Mapping:
        value = self.data.get(key, {})
        if value is None:
            return {}
        if not isinstance(value, Mapping):
            self.fail(key, f"expected a mapping (name: value lines), got {_kind(value)}")
        return value

    def sequence(self, key: str, *, nonempty: bool = False) -> list:
        value = self.data.get(key, [])
        if not isinstance(value, list):
            self.fail(key, f"expected a list (- item lines or [a, b]), got {_kind(value)}")
        if nonempty and not value:
            self.fail(key, "expected a non-empty list")
        return value


def check_number(value: Any, fail: Callable[[str], Any], *, positive: bool = False,
                 nonnegative: bool = False, lo: float | None = None, hi: float | None = None,
                 unit: str = "", why: str = "") -> float:
    """``value`` as a float, or ``fail(problem)``; see :meth:`Fields.number`."""
    u = f" {unit}" if unit else ""
    if not _is_number(value):
        fail(f"expected a number{' in ' + unit if unit else ''}, got {_show(value)}")
    value = float(value)
    if not math.isfinite(value):
        fail(f"must be finite, got {value}")
    if positive and value <= 0:
        fail(f"must be > 0{u}, got {value:g}")
    if nonnegative and value < 0:
        fail(f"must be >= 0{u}, got {value:g}")
    why = f" ({why})" if why else ""
    if lo is not None and value < lo:
        fail(f"{value:g}{u} is below the limit {lo:g}{u}{why}")
    if hi is not None and value > hi:
        fail(f"{value:g}{u} is above the limit {hi:g}{u}{why}")
    return value


def check_vector(value: Any, n: int, fail: Callable[[str], Any]) -> list[float]:
    """``n`` finite numbers, or ``fail(problem)``."""
    if (not isinstance(value, list | tuple) or len(value) != n
            or not all(_is_number(v) for v in value)
            or not all(math.isfinite(float(v)) for v in value)):
        fail(f"expected {n} finite numbers [x, y, z], got {_show(value)}")
    return [float(v) for v in value]


def check_color(value: Any, fail: Callable[[str], Any]) -> tuple[float, float, float]:
    """A colour as (r, g, b) in [0, 1], or ``fail(problem)``."""
    fix = "colour must be '#rrggbb' (hex digits 0-9 a-f) or [r, g, b]"
    if isinstance(value, str):
        h = value[1:] if value.startswith("#") else ""
        if len(h) != 6 or any(c not in "0123456789abcdefABCDEF" for c in h):
            fail(f"{fix}, got {value!r}")
        return (int(h[0:2], 16) / 255.0, int(h[2:4], 16) / 255.0, int(h[4:6], 16) / 255.0)
    if (not isinstance(value, list | tuple) or len(value) != 3
            or not all(_is_number(v) and math.isfinite(v) for v in value)):
        fail(f"{fix}, got {_show(value)}")
    rgb = [float(v) for v in value]
    if min(rgb) < 0 or max(rgb) > 255:
        fail(f"{fix} with components in [0, 1] or [0, 255], got {_show(value)}")
    if max(rgb) > 1:
        rgb = [v / 255.0 for v in rgb]
    return (rgb[0], rgb[1], rgb[2])


def _kind(v: Any) -> str:
    return {dict: "a mapping", list: "a list", str: "text", bool: "true/false",
            type(None): "nothing"}.get(type(v), type(v).__name__)


def _show(v: Any, limit: int = 60) -> str:
    s = repr(v)
    return s if len(s) <= limit else s[: limit - 3] + "..."
