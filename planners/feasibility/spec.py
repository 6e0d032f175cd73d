"""Study definition: scenarios x targets x robot variants, expanded into queries.

A :class:`StudySpec` is what the user asks for (files, target specs, limits); :meth:`StudySpec.
expand` resolves it into :class:`QuerySpec` objects, one per (scenario, target point, robot).
Each query has a stable :attr:`QuerySpec.query_id` (a hash of the scenario and robot file
contents, the target point and the planner settings, not of paths or of the order), so a
re-run of the same study recognises the queries it already finished.

Target specs (strings)
----------------------
``NAME[,NAME...]``
    Named targets of each scenario; ``all`` is every target of the scenario.
``grid:STRUCTURE:SPACING_MM``
    Points of a regular grid (spacing in mm, centred on the structure's bounding box) that lie
    inside the mesh of ``STRUCTURE`` (usually a ``target_region``, e.g.
    ``grid:sphenoid_ostium:1``).
``grid:X0,Y0,Z0:X1,Y1,Z1:N`` or ``grid:X0,Y0,Z0:X1,Y1,Z1:NX,NY,NZ``
    A box in the anatomy frame (mm) sampled with N (or NX x NY x NZ) points per axis,
    corners included (N = 1: the centre).
"""

from __future__ import annotations

import glob as _glob
import hashlib
import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from planners.feasibility.errors import StudySpecError

#: Default OMPL time limit per query, s.
DEFAULT_TIME_LIMIT = 5.0
#: Default wall-clock limit of a whole query (problem build, IK, planning, metrics), s.
DEFAULT_TIMEOUT = 120.0
#: Default tip tolerance of the goal, m.
DEFAULT_GOAL_TOLERANCE = 0.5e-3
#: Grid points per structure grid at most (protects against a typo in the spacing).
MAX_GRID_POINTS = 5000


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def file_hash(path: str | Path) -> str:
    """SHA-256 of a file's bytes (hex)."""
    return _sha(Path(path).read_bytes())


@dataclass(frozen=True)
class QuerySpec:
    """One planning query of a study (picklable; SI except the ``*_mm`` labels).

    Attributes
    ----------
    scenario_path : str — scenario file (as the worker will open it).
    scenario : str — scenario name;  scenario_hash : str — scenario content hash.
    target : str — target label (a name, or ``"<grid spec>#<i>"``).
    target_name : str or None — named target (None for grid points).
    target_point : (3,) tuple of float, m, anatomy frame.
    robot_file : str;  robot : str — variant label;  robot_hash : str — file content hash.
    planner : str;  seed : int;  time_limit : float, s (OMPL);  timeout : float, s (wall).
    goal_tolerance : float, m.
    """

    scenario_path: str
    scenario: str
    scenario_hash: str
    target: str
    target_name: str | None
    target_point: tuple
    robot_file: str
    robot: str
    robot_hash: str
    planner: str = "RRTConnect"
    seed: int = 1
    time_limit: float = DEFAULT_TIME_LIMIT
    timeout: float = DEFAULT_TIMEOUT
    goal_tolerance: float = DEFAULT_GOAL_TOLERANCE

    @property
    def query_id(self) -> str:
        """Stable identity: contents, target and settings (not paths, labels or timeout)."""
        key = {"scenario": self.scenario_hash, "robot": self.robot_hash,
               "target": self.target_name if self.target_name is not None
               else [round(float(x) * 1e3, 6) for x in self.target_point],
               "planner": self.planner, "seed": int(self.seed),
               "time_limit": round(float(self.time_limit), 6),
               "goal_tolerance": round(float(self.goal_tolerance), 9)}
        return _sha(json.dumps(key, sort_keys=True).encode())[:24]

    @property
    def target_point_mm(self) -> tuple:
        return tuple(round(float(x) * 1e3, 4) for x in self.target_point)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["target_point"] = list(self.target_point)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> QuerySpec:
        d = dict(d)
        d["target_point"] = tuple(float(x) for x in d["target_point"])
        return cls(**d)


@dataclass(frozen=True)
class StudySpec:
    """What to study (paths and target specs as given by the user).

    Attributes
    ----------
    scenarios : tuple of str — scenario files, folders holding ``scenario.yaml``, glob
        patterns of either, or shipped scenario names (``typical``).
    targets : tuple of str — target specs (see the module docstring).
    robots : tuple of str — robot files; empty: each scenario's own robot.
    planner : str;  seed : int — base seed (each query's seed is derived from it).
    time_limit : float, s — OMPL time limit per query.
    timeout : float, s — wall-clock limit per query (then it is recorded as ``timeout``).
    goal_tolerance : float, m.
    """

    scenarios: tuple
    targets: tuple
    robots: tuple = ()
    planner: str = "RRTConnect"
    seed: int = 1
    time_limit: float = DEFAULT_TIME_LIMIT
    timeout: float = DEFAULT_TIMEOUT
    goal_tolerance: float = DEFAULT_GOAL_TOLERANCE
    _cache: dict = field(default_factory=dict, compare=False, repr=False, hash=False)

    def __post_init__(self):
        for name in ("scenarios", "targets", "robots"):
            v = getattr(self, name)
            if isinstance(v, str):
                object.__setattr__(self, name, (v,))
            else:
                object.__setattr__(self, name, tuple(str(x) for x in v))
        if not self.scenarios:
            raise StudySpecError("a study needs at least one scenario (--scenarios GLOB)")
        if not self.targets:
            raise StudySpecError("a study needs targets (--targets NAMES or grid:SPEC)")
        for name in ("time_limit", "timeout", "goal_tolerance"):
            v = float(getattr(self, name))
            if not (v > 0 and math.isfinite(v)):
                raise StudySpecError(f"{name} must be a positive number, got {v}")
        if self.timeout <= self.time_limit:
            raise StudySpecError(f"the query timeout ({self.timeout:g} s) must exceed the "
                                 f"planning time limit ({self.time_limit:g} s)")

    def to_dict(self) -> dict:
        d = {k: getattr(self, k) for k in ("scenarios", "targets", "robots", "planner", "seed",
                                           "time_limit", "timeout", "goal_tolerance")}
        for k in ("scenarios", "targets", "robots"):
            d[k] = list(d[k])
        return d

    def scenario_files(self) -> list[Path]:
        """The scenario files, resolved and de-duplicated, in a stable order."""
        return resolve_scenarios(self.scenarios)

    def robot_files(self) -> list[Path]:
        out = []
        for r in self.robots:
            p = Path(r).expanduser()
            if not p.is_file():
                raise StudySpecError(f"--robot {r}: file not found")
            out.append(p.resolve())
        return out

    def expand(self) -> list[QuerySpec]:
        """All queries, grouped by scenario then robot (workers reuse their environments).

        Raises
        ------
        StudySpecError
            Unknown target names, bad grid specs, missing files.
        """
        from tacter_ctrl.anatomy import load_scenario

        robots = self.robot_files()
        labels = robot_labels(robots)
        out: list[QuerySpec] = []
        for sp in self.scenario_files():
            sc = load_scenario(sp)
            s_hash = scenario_hash(sc, sp)
            targets = expand_targets(sc, self.targets)
            variants = list(zip(robots, labels, strict=True))
            if not variants:
                if sc.robot_file is None:
                    raise StudySpecError(f"{sp}: the scenario names no robot file; pass --robot")
                variants = [(Path(sc.robot_file), robot_labels([Path(sc.robot_file)])[0])]
            for rf, rlabel in variants:
                r_hash = file_hash(rf)
                for label, name, point in targets:
                    out.append(QuerySpec(
                        scenario_path=str(sp), scenario=sc.name, scenario_hash=s_hash,
                        target=label, target_name=name,
                        target_point=tuple(float(x) for x in point), robot_file=str(rf),
                        robot=rlabel, robot_hash=r_hash, planner=self.planner,
                        seed=derive_seed(self.seed, sc.name, label, rlabel),
                        time_limit=float(self.time_limit), timeout=float(self.timeout),
                        goal_tolerance=float(self.goal_tolerance)))
        ids = [q.query_id for q in out]
        if len(set(ids)) != len(ids):
            seen, dup = set(), None
            for q in out:
                if q.query_id in seen:
                    dup = q
                    break
                seen.add(q.query_id)
            raise StudySpecError(f"the study lists query {dup.scenario}/{dup.target}/"
                                 f"{dup.robot} twice (duplicate scenario, robot or target)")
        return out


def derive_seed(base: int, *parts: str) -> int:
    """A per-query seed from the study seed and the query labels (stable, 31-bit)."""
    h = _sha(json.dumps([int(base), *parts]).encode())
    return int(h[:8], 16) % (2**31 - 1) + 1


def scenario_hash(scenario, path: Path) -> str:
    """Hash of the scenario file text and its structures' geometry."""
    parts = [Path(path).read_bytes()]
    parts += [s.content_hash.encode() for s in scenario.structures]
    return _sha(b"\0".join(parts))


def robot_labels(paths: list[Path]) -> list[str]:
    """Variant labels: file stems, made unique with a suffix when two stems collide."""
    stems = [p.stem for p in paths]
    out = []
    for i, s in enumerate(stems):
        out.append(s if stems.count(s) == 1 else f"{s}_{stems[:i + 1].count(s)}")
    return out


def resolve_scenarios(patterns) -> list[Path]:
    """Scenario files from paths, folders, glob patterns or shipped names."""
    from tacter_ctrl.anatomy import list_shipped_scenarios, shipped_scenario

    found: list[Path] = []
    for pat in patterns:
        pat = str(pat)
        hits = sorted(_glob.glob(str(Path(pat).expanduser()), recursive=True))
        if not hits and pat in list_shipped_scenarios():
            hits = [str(shipped_scenario(pat))]
        if not hits:
            raise StudySpecError(f"--scenarios {pat}: matches no file or folder (give scenario "
                                 "files, folders with scenario.yaml, a glob such as "
                                 "'scenarios/phantoms/*', or a shipped name: "
                                 f"{', '.join(list_shipped_scenarios())})")
        for h in hits:
            p = Path(h)
            if p.is_dir():
                p = p / "scenario.yaml"
                if not p.is_file():
                    continue
            if p.suffix.lower() not in (".yaml", ".yml"):
                continue
            p = p.resolve()
            if p not in found:
                found.append(p)
    if not found:
        raise StudySpecError(f"--scenarios {' '.join(patterns)}: no scenario YAML file found")
    return found


def expand_targets(scenario, specs) -> list[tuple[str, str | None, np.ndarray]]:
    """(label, name or None, point (3,) m) for every target spec in one scenario."""
    out: list = []
    for spec in specs:
        spec = str(spec).strip()
        if spec.startswith("grid:"):
            pts = grid_points(scenario, spec)
            out += [(f"{spec}#{i}", None, p) for i, p in enumerate(pts)]
            continue
        names = [n.strip() for n in spec.split(",") if n.strip()]
        if names == ["all"]:
            names = [t.name for t in scenario.targets]
        known = [t.name for t in scenario.targets]
        for n in names:
            if n not in known:
                raise StudySpecError(f"--targets: scenario {scenario.name!r} has no target "
                                     f"{n!r}; it has {', '.join(known)} (or use 'all', or "
                                     "grid:STRUCTURE:SPACING_MM)")
            out.append((n, n, np.asarray(scenario.target(n).point, float)))
    labels = [o[0] for o in out]
    if len(set(labels)) != len(labels):
        raise StudySpecError(f"--targets: a target is listed twice in {list(specs)}")
    return out


def _floats(text: str, n: int, spec: str) -> list[float]:
    try:
        vals = [float(x) for x in text.split(",")]
    except ValueError:
        vals = []
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise StudySpecError(f"{spec}: expected {n} comma-separated numbers in {text!r}")
    return vals


def _inside(structure, pts: np.ndarray) -> np.ndarray:
    """(k,) bool: points strictly inside a closed structure mesh."""
    from tacter_ctrl.anatomy.sdf import inside_mesh

    return inside_mesh(structure.vertices, structure.faces, pts)


def grid_points(scenario, spec: str) -> np.ndarray:
    """Points (k, 3), m, of a ``grid:`` target spec in a scenario (see the module docstring).

    Raises
    ------
    StudySpecError
        Malformed spec, unknown structure, or no grid point inside the structure.
    """
    body = spec[len("grid:"):]
    parts = body.split(":")
    if len(parts) == 3:
        lo = np.array(_floats(parts[0], 3, spec)) * 1e-3
        hi = np.array(_floats(parts[1], 3, spec)) * 1e-3
        ns = parts[2].split(",")
        try:
            n = [int(x) for x in ns]
        except ValueError:
            n = []
        if len(n) == 1:
            n = n * 3
        if len(n) != 3 or min(n) < 1:
            raise StudySpecError(f"{spec}: N must be a positive integer or NX,NY,NZ")
        if int(np.prod(n)) > MAX_GRID_POINTS:
            raise StudySpecError(f"{spec}: {int(np.prod(n))} points > {MAX_GRID_POINTS}")
        axes = [np.array([0.5 * (lo[a] + hi[a])]) if n[a] == 1 else
                np.linspace(lo[a], hi[a], n[a]) for a in range(3)]
        g = np.meshgrid(*axes, indexing="ij")
        return np.stack([c.ravel() for c in g], 1)
    if len(parts) == 2:
        name = parts[0]
        try:
            spacing = float(parts[1]) * 1e-3
        except ValueError:
            spacing = -1.0
        if not (spacing > 0 and math.isfinite(spacing)):
            raise StudySpecError(f"{spec}: SPACING_MM must be a positive number")
        names = [s.name for s in scenario.structures]
        if name not in names:
            regions = ", ".join(s.name for s in scenario.with_role("target_region"))
            raise StudySpecError(f"{spec}: scenario {scenario.name!r} has no structure "
                                 f"{name!r}; target regions: {regions or 'none'}")
        s = scenario.structure(name)
        b = np.asarray(s.bounds, float)
        ext = b[1] - b[0]
        n = np.floor(ext / spacing).astype(int) + 1
        if int(np.prod(n)) > 20 * MAX_GRID_POINTS:
            raise StudySpecError(f"{spec}: spacing too fine for {name} ({int(np.prod(n))} grid "
                                 "nodes); use a larger SPACING_MM")
        start = b[0] + 0.5 * (ext - (n - 1) * spacing)
        axes = [start[a] + spacing * np.arange(n[a]) for a in range(3)]
        g = np.meshgrid(*axes, indexing="ij")
        pts = np.stack([c.ravel() for c in g], 1)
        pts = pts[_inside(s, pts)]
        if not len(pts):
            raise StudySpecError(f"{spec}: no grid point falls inside {name} (extent "
                                 f"{np.round(ext * 1e3, 2).tolist()} mm); use a smaller "
                                 "SPACING_MM")
        if len(pts) > MAX_GRID_POINTS:
            raise StudySpecError(f"{spec}: {len(pts)} points > {MAX_GRID_POINTS}; use a larger "
                                 "SPACING_MM")
        return pts
    raise StudySpecError(f"{spec}: expected grid:STRUCTURE:SPACING_MM or "
                         "grid:X0,Y0,Z0:X1,Y1,Z1:N (mm)")
