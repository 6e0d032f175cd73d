"""The paper's validation table: mean and max tip error per group (mm), left/right pooled.

Groups are (OS|OB) x (IN|IH|IF); the inner robot alone (IO) gets its own line. Only loading
poses with tracker data count (the paper: "tip position during loading").
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass

import numpy as np

from tacter_ctrl.experiments.protocol import INNER_STATES

#: The paper's numbers (mean, max) mm, for reference in reports.
PAPER_TABLE = {("OS", "IN"): (0.75, 1.30), ("OS", "IH"): (2.14, 4.59), ("OS", "IF"): (4.05, 10.53),
               ("OB", "IN"): (0.69, 1.68), ("OB", "IH"): (1.33, 4.04), ("OB", "IF"): (2.38, 11.86)}


@dataclass(frozen=True)
class GroupError:
    """Tip error of one group: mean, max (m), number of poses."""

    mean: float
    max: float
    n: int


@dataclass(frozen=True)
class ValidationTable:
    """groups : dict (outer, inner) -> GroupError (m); ``("IO", "IO")`` is the inner alone."""

    groups: dict

    def get(self, outer: str, inner: str) -> GroupError:
        return self.groups.get((outer, inner), GroupError(math.nan, math.nan, 0))

    @property
    def overall_mean(self) -> float:
        """Mean over every pose of every group, m."""
        n = sum(g.n for g in self.groups.values())
        if n == 0:
            return math.nan
        return sum(g.mean * g.n for g in self.groups.values() if g.n) / n


def errors_table(config_of, errors) -> ValidationTable:
    """Table from per-pose (configuration, error m) pairs.

    config_of : sequence of Configuration (one per pose); errors : (n,) m (NaN skipped).
    """
    buckets: dict = {}
    for conf, e in zip(config_of, errors, strict=True):
        if not np.isfinite(e):
            continue
        key = ("IO", "IO") if conf.inner == "IO" else conf.group
        buckets.setdefault(key, []).append(float(e))
    return ValidationTable({k: GroupError(float(np.mean(v)), float(np.max(v)), len(v))
                            for k, v in buckets.items()})


def validation_table(run_steps, configurations) -> ValidationTable:
    """Table of recorded poses against the model they carry (``StepRecord.model_tip``)."""
    by_name = {c.name: c for c in configurations}
    poses = [s for s in run_steps if s.loading and s.config in by_name]
    return errors_table([by_name[s.config] for s in poses], [s.error for s in poses])


def format_table(table: ValidationTable, title: str = "TACTER mechanical model validation",
                 paper: bool = False) -> str:
    """The table as text, laid out like the paper's (mm)."""
    def f(x):
        return "   -  " if not np.isfinite(x) else f"{x * 1e3:6.2f}"
    cols = [(o, i) for o in ("OS", "OB") for i in INNER_STATES]
    lines = [title + " (tip error, mm; loading poses, L/R pooled)",
             f"{'':12s}|{'Outer Straight':^21s}|{'Outer Bent':^21s}|",
             f"{'Error (mm)':12s}|" + "".join(f"{i:>7s}" for _, i in cols[:3]) + "|"
             + "".join(f"{i:>7s}" for _, i in cols[3:]) + "|"]
    g = [table.get(*c) for c in cols]
    lines.append(f"{'Avg.':12s}|" + "".join(f" {f(x.mean)}" for x in g[:3]) + "|"
                 + "".join(f" {f(x.mean)}" for x in g[3:]) + "|")
    lines.append(f"{'Max':12s}|" + "".join(f" {f(x.max)}" for x in g[:3]) + "|"
                 + "".join(f" {f(x.max)}" for x in g[3:]) + "|")
    lines.append(f"{'poses':12s}|" + "".join(f" {x.n:6d}" for x in g[:3]) + "|"
                 + "".join(f" {x.n:6d}" for x in g[3:]) + "|")
    if paper:
        lines.append(f"{'paper avg.':12s}|" + "".join(f" {PAPER_TABLE[c][0]:6.2f}"
                                                      for c in cols[:3]) + "|"
                     + "".join(f" {PAPER_TABLE[c][0]:6.2f}" for c in cols[3:]) + "|")
        lines.append(f"{'paper max':12s}|" + "".join(f" {PAPER_TABLE[c][1]:6.2f}"
                                                     for c in cols[:3]) + "|"
                     + "".join(f" {PAPER_TABLE[c][1]:6.2f}" for c in cols[3:]) + "|")
    io_ = table.get("IO", "IO")
    if io_.n:
        lines.append(f"Inner robot alone (IO): avg {f(io_.mean).strip()} mm, max "
                     f"{f(io_.max).strip()} mm over {io_.n} poses")
    return "\n".join(lines)


def format_stops(stops) -> str:
    """Where each stroke series stopped and why (one line each)."""
    lines = ["Series stops (target -> reached, tension there, reason):"]
    for s in stops:
        lines.append(f"  {s.config:8s} {s.axis:12s} {s.target * 1e3:5.2f} -> "
                     f"{s.reached * 1e3:6.3f} mm  {s.tension:5.2f} N  {s.reason} "
                     f"({s.steps} poses)")
    return "\n".join(lines)


def table_csv(table: ValidationTable) -> str:
    """CSV: outer, inner, mean_mm, max_mm, poses."""
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["outer", "inner", "mean_mm", "max_mm", "poses"])
    for (o, i), g in sorted(table.groups.items()):
        w.writerow([o, i, round(g.mean * 1e3, 4), round(g.max * 1e3, 4), g.n])
    return buf.getvalue()
