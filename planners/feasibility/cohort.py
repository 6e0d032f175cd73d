"""Cohort study: generated people with closed sphenoid faces, reachability with and without a
standard sphenoidotomy.

:func:`write_cohort_study` writes ``count`` literature-sampled phantoms
(:func:`tacter_ctrl.anatomy.phantom.cohort_params`) twice each -- closed, and the same person
with the standard opening declared as a scenario edit -- into ``DIR/phantoms`` and returns the
:class:`~planners.feasibility.spec.StudySpec` over them (``COHORT_TARGETS``).
:func:`run_cohort` builds their distance grids on the workers, runs the study like any other
(``DIR/results.sqlite``, ``results.csv``, ``report.html``) and writes ``DIR/reachability.csv``
and ``reachability.md``: per target, how many people it is reachable in, closed and opened.
The shipped spec is ``scenarios/cohort_study.yaml``; the CLI is ``tacter feasibility --cohort N``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from planners.feasibility.spec import StudySpec

#: The study's targets (named in every cohort phantom).
COHORT_TARGETS = ("sphenoid_ostium", "sphenoid_sinus_center", "sellar_face")
_NAME = re.compile(r"^cohort_(\d+)_(closed|sphenoidotomy[0-9.]+)$")


@dataclass(frozen=True)
class CohortSummary:
    """Reachability of a cohort study.

    table : dict opening -> target -> (planned, total) — opening ``"closed"`` or
        ``"sphenoidotomy12"``;  people : int;  folder : Path;  files : list of Path.
    """

    table: dict
    people: int
    folder: Path
    files: list

    def lines(self) -> list[str]:
        """The table as text lines (for people)."""
        openings = sorted(self.table, key=lambda o: (o != "closed", o))
        targets = sorted({t for o in self.table.values() for t in o})
        out = [f"reachable (planned and re-verified) in {self.people} generated people:"]
        for t in targets:
            cells = []
            for o in openings:
                k, n = self.table[o].get(t, (0, 0))
                cells.append(f"{o} {k}/{n}")
            out.append(f"  {t:24s} " + "   ".join(cells))
        return out


def write_cohort_study(folder: str | Path, count: int = 20, seed: int = 0, *,
                       opening_mm: float = 12.0, targets=COHORT_TARGETS,
                       time_limit: float = 5.0, timeout: float = 120.0) -> StudySpec:
    """Write the cohort's phantoms into ``folder/phantoms`` and return the study spec."""
    from tacter_ctrl.anatomy.phantom import write_cohort

    root = Path(folder) / "phantoms"
    files = write_cohort(root, count, seed, sphenoidotomy_mm=opening_mm)
    return StudySpec(scenarios=tuple(str(p) for p in files), targets=(",".join(targets),),
                     seed=seed + 1, time_limit=time_limit, timeout=timeout)


def reachability(results) -> dict:
    """opening -> target -> (planned, total) from cohort query results."""
    table: dict = {}
    for r in results:
        m = _NAME.match(r.scenario)
        if m is None:
            continue
        row = table.setdefault(m.group(2), {})
        k, n = row.get(r.target, (0, 0))
        row[r.target] = (k + int(bool(r.planned)), n + 1)
    return table


def run_cohort(folder: str | Path, count: int = 20, seed: int = 0, *, opening_mm: float = 12.0,
               targets=COHORT_TARGETS, workers: int = 2, time_limit: float = 5.0,
               timeout: float = 120.0, progress: bool = False,
               report: bool = True) -> CohortSummary:
    """Write, warm and run the cohort study in ``folder``; returns its reachability."""
    from planners.feasibility.store import ResultStore
    from planners.feasibility.study import run_study
    from tacter_ctrl.anatomy.clearance import warm_cache
    from tacter_ctrl.fileio import atomic_write

    out = Path(folder)
    spec = write_cohort_study(out, count, seed, opening_mm=opening_mm, targets=targets,
                              time_limit=time_limit, timeout=timeout)
    warm_cache(spec.scenarios, workers=max(1, workers))
    run_study(spec, out, workers=workers, progress=progress, report=report)
    with ResultStore(out, readonly=True) as store:
        ids = {q.query_id for q in spec.expand()}
        table = reachability(store.results(ids))
    summary = CohortSummary(table, count, out, [])
    rows = ["opening,target,planned,total"]
    for o, row in sorted(table.items()):
        rows += [f"{o},{t},{k},{n}" for t, (k, n) in sorted(row.items())]
    csv = out / "reachability.csv"
    atomic_write(csv, "\n".join(rows) + "\n")
    md = out / "reachability.md"
    atomic_write(md, "\n".join(summary.lines()) + "\n")
    return CohortSummary(table, count, out, [csv, md])
