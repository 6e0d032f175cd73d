"""Per-region mechanical constants of the stack, numeric (numpy) and symbolic (CasADi).

Where tubes overlap they share the centerline and a common material frame; tube i's section
frame is the common frame turned by its rotation alpha_i about z, so its stiffness adds as
``Rz(alpha_i) K_i Rz(alpha_i)^T`` and its tendons sit at ``Rz(alpha_i) r_j`` (DESIGN.md,
Mechanics). Here relative twist between tubes along s is neglected (the option
``TactModel(twist=True)`` adds it, :mod:`tacter_ctrl.model.twist`): the tubes are straight, and on
TACTER the outer tendon runs in a groove of the inner robot that keys the two together.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from tacter_ctrl.model.layout import Topology
from tacter_ctrl.model.lie import ca_rot_z, rot_z
from tacter_ctrl.robot import Robot


@dataclass(frozen=True)
class StackConstants:
    """Robot constants gathered once (numpy arrays, SI)."""

    kbt: np.ndarray  # (n_tubes, 3, 3)
    kse: np.ndarray  # (n_tubes, 3, 3)
    tendon_xy: np.ndarray  # (n_t, 2) tendon position in its tube's section frame
    tendon_tube: np.ndarray  # (n_t,) int
    density: np.ndarray  # (n_tubes,) kg/m (0 where not given)
    has_density: np.ndarray  # (n_tubes,) bool
    lengths: np.ndarray  # (n_tubes,)
    wire_compliance: np.ndarray  # (n_t,) 1 / (E A) of the tendon wire, 1/N
    free_length: np.ndarray  # (n_t,) m
    tendon_end: np.ndarray  # (n_t,) termination from the tube's flexible base, m
    axial_compliance: np.ndarray  # (n_tubes,) 1 / (E A), 1/N


def stack_constants(robot: Robot) -> StackConstants:
    """Collect the numbers the model needs from ``robot``."""
    return StackConstants(
        kbt=np.array([t.kbt for t in robot.tubes]),
        kse=np.array([t.kse for t in robot.tubes]),
        tendon_xy=np.array([td.position for td in robot.tendons]).reshape(-1, 2),
        tendon_tube=np.array(robot.tendon_tube, dtype=int),
        density=np.array([t.linear_density or 0.0 for t in robot.tubes]),
        has_density=np.array([t.linear_density is not None for t in robot.tubes]),
        lengths=np.array([t.length for t in robot.tubes]),
        wire_compliance=np.array([1.0 / (td.youngs_modulus * td.wire_area)
                                  for td in robot.tendons]),
        free_length=np.array([td.free_length for td in robot.tendons]),
        tendon_end=np.array([td.end for td in robot.tendons]),
        axial_compliance=np.array([1.0 / (t.youngs_modulus * t.section.area)
                                   for t in robot.tubes]),
    )


@dataclass(frozen=True)
class RegionValues:
    """Numeric per-region values for one actuation (lists over regions)."""

    start: np.ndarray  # (n_r,) m
    end: np.ndarray  # (n_r,) m
    kbt: np.ndarray  # (n_r, 3, 3)
    kse: np.ndarray  # (n_r, 3, 3)
    tendon_r: np.ndarray  # (n_t, 3) tendon positions in the common frame
    mask: np.ndarray  # (n_r, n_t) 1 where the tendon runs
    density: np.ndarray  # (n_r,) kg/m


def event_positions(topo: Topology, translations):
    """Positions of the topology's region ends (numpy or CasADi, by the input type)."""
    return [float(topo.events[r.end].offset) + sum(float(c) * translations[k] for k, c in
                                                   enumerate(topo.events[r.end].coeffs) if c)
            for r in topo.regions]


def region_values(c: StackConstants, topo: Topology, translations: np.ndarray,
                  rotations: np.ndarray) -> RegionValues:
    """Numeric region values (numpy)."""
    n_r, n_t = len(topo.regions), len(c.tendon_tube)
    rz = [rot_z(a) for a in rotations]
    kbt_t = np.array([r @ k @ r.T for r, k in zip(rz, c.kbt, strict=True)])
    kse_t = np.array([r @ k @ r.T for r, k in zip(rz, c.kse, strict=True)])
    tendon_r = np.zeros((n_t, 3))
    for j in range(n_t):
        tendon_r[j, :2] = rz[c.tendon_tube[j]][:2, :2] @ c.tendon_xy[j]
    ends = np.array(event_positions(topo, translations), dtype=float)
    starts = np.concatenate([[0.0], ends[:-1]])
    mask = np.zeros((n_r, n_t))
    kbt = np.zeros((n_r, 3, 3))
    kse = np.zeros((n_r, 3, 3))
    dens = np.zeros(n_r)
    for i, reg in enumerate(topo.regions):
        mask[i, list(reg.tendons)] = 1.0
        kbt[i] = kbt_t[list(reg.tubes)].sum(0)
        kse[i] = kse_t[list(reg.tubes)].sum(0)
        dens[i] = c.density[list(reg.tubes)].sum()
    return RegionValues(starts, ends, kbt, kse, tendon_r, mask, dens)


def ca_region_values(c: StackConstants, topo: Topology, translations, rotations):
    """Symbolic region values (CasADi MX/SX): lists of starts, ends, Kbt^-1, Kse^-1, tendon r."""
    n_t = len(c.tendon_tube)
    rz = [ca_rot_z(rotations[i]) for i in range(len(c.kbt))]
    kbt_t = [ca.mtimes([r, ca.DM(k), r.T]) for r, k in zip(rz, c.kbt, strict=True)]
    kse_t = [ca.mtimes([r, ca.DM(k), r.T]) for r, k in zip(rz, c.kse, strict=True)]
    tendon_r = []
    for j in range(n_t):
        xy = ca.mtimes(rz[c.tendon_tube[j]][:2, :2], ca.DM(c.tendon_xy[j]))
        tendon_r.append(ca.vertcat(xy, 0))
    ends = event_positions(topo, translations)
    starts = [0] + ends[:-1]
    regions = []
    for i, reg in enumerate(topo.regions):
        kbt = sum((kbt_t[k] for k in reg.tubes[1:]), kbt_t[reg.tubes[0]])
        kse = sum((kse_t[k] for k in reg.tubes[1:]), kse_t[reg.tubes[0]])
        mask = np.zeros(n_t)
        mask[list(reg.tendons)] = 1.0
        regions.append(dict(start=starts[i], end=ends[i], kbt=kbt, kse=kse,
                            kbt_inv=ca.inv(kbt), kse_inv=ca.inv(kse), mask=mask,
                            density=float(c.density[list(reg.tubes)].sum()),
                            steps=reg.steps))
    return regions, tendon_r
