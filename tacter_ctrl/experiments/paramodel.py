"""The closed-form model (no external load) with calibration parameters as CasADi symbols.

Same equations as :mod:`tacter_ctrl.model.closed_form` and
:func:`tacter_ctrl.model.symbolic.closed_form_expressions` (piecewise constant curvature,
``u = (sum Kbt)^-1 sum lambda_j (e3 x r_j)``, ``v3 = 1 - sum lambda / sum EA``, strokes as in
:func:`tacter_ctrl.model.shooting.ca_strokes`), but here the *translations are data* and the
robot constants are functions of a parameter vector theta:

* ``e_scale[k]`` — factor on tube k's Young's (and shear) modulus,
* ``offset_scale[j]`` — factor on tendon j's offset (moment arm),
* ``base_offset`` (3,) m, ``base_roll`` rad, ``base_tilt`` (2,) rad — where the true base sits
  in the nominal base frame: ``p = Rx(tilt_x) Ry(tilt_y) Rz(roll) p_model + base_offset``,
* ``compliance[j]`` m/N — series compliance between the motor carriage and the robot
  (carriage, pulleys, sheath): ``motor stroke = model stroke + compliance lambda``,
* ``friction[j]`` — the tension sensor reads ``lambda (1 + friction h)``, h = +1 while the
  tendon is being pulled in (loading) and -1 while it is let out (unloading).

Region structure: for given translations the arc length splits at 0, every tube tip and every
tendon termination; a region holds the tubes and tendons present at its midpoint. Data points
that share a structure share one CasADi function (lengths are inputs).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from tacter_ctrl.model.lie import ca_se3_exp
from tacter_ctrl.robot import Robot

#: Names of parameter groups, in theta order. Sizes depend on the robot.
GROUPS = ("youngs_modulus", "tendon_offset", "base_offset", "base_roll", "base_tilt",
          "tendon_compliance", "friction")


@dataclass(frozen=True)
class ParamLayout:
    """Where each named scalar parameter sits in theta.

    names : tuple of str, e.g. ``"youngs_modulus.inner"``, ``"base_offset.x"``.
    group : tuple of str, the group of each name (see :data:`GROUPS`).
    nominal : (n_theta,) float — the nominal value (SI; scales are 1).
    scale : (n_theta,) float — a typical size, for solver scaling and reports.
    unit : tuple of str — report unit per name; factor : (n_theta,) SI -> report unit.
    """

    names: tuple[str, ...]
    group: tuple[str, ...]
    nominal: np.ndarray
    scale: np.ndarray
    unit: tuple[str, ...]
    factor: np.ndarray

    def index(self, name: str) -> int:
        return self.names.index(name)

    def select(self, groups_or_names) -> np.ndarray:
        """Indices of every name in the given groups or exact names (KeyError if unknown)."""
        idx = []
        for g in groups_or_names:
            hits = [i for i, (n, gr) in enumerate(zip(self.names, self.group, strict=True))
                    if gr == g or n == g]
            if not hits:
                raise KeyError(g)
            idx.extend(i for i in hits if i not in idx)
        return np.array(sorted(idx), dtype=int)


def param_layout(robot: Robot, compliance: float = 0.0) -> ParamLayout:
    """Parameter layout of ``robot``; ``compliance`` m/N is the nominal series compliance."""
    names, group, nom, scale, unit, fac = [], [], [], [], [], []

    def add(n, g, v, s, u, f):
        names.append(n)
        group.append(g)
        nom.append(v)
        scale.append(s)
        unit.append(u)
        fac.append(f)

    for t in robot.tubes:
        add(f"youngs_modulus.{t.name}", "youngs_modulus", 1.0, 0.1, "GPa",
            t.youngs_modulus * 1e-9)
    for td in robot.tendons:
        add(f"tendon_offset.{td.name}", "tendon_offset", 1.0, 0.05, "mm", td.offset * 1e3)
    for ax in "xyz":
        add(f"base_offset.{ax}", "base_offset", 0.0, 0.5e-3, "mm", 1e3)
    add("base_roll", "base_roll", 0.0, math.radians(1.0), "deg", math.degrees(1.0))
    for ax in "xy":
        add(f"base_tilt.{ax}", "base_tilt", 0.0, math.radians(1.0), "deg", math.degrees(1.0))
    for td in robot.tendons:
        add(f"tendon_compliance.{td.name}", "tendon_compliance", compliance, 10e-6, "um/N",
            1e6)
    for td in robot.tendons:
        add(f"friction.{td.name}", "friction", 0.0, 0.05, "", 1.0)
    return ParamLayout(tuple(names), tuple(group), np.array(nom), np.array(scale), tuple(unit),
                       np.array(fac))


def _rot(axis: int, a):
    c, s = ca.cos(a), ca.sin(a)
    if axis == 0:
        return ca.vertcat(ca.horzcat(1, 0, 0), ca.horzcat(0, c, -s), ca.horzcat(0, s, c))
    if axis == 1:
        return ca.vertcat(ca.horzcat(c, 0, s), ca.horzcat(0, 1, 0), ca.horzcat(-s, 0, c))
    return ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(s, c, 0), ca.horzcat(0, 0, 1))


class ParamModel:
    """Closed-form tip and strokes of ``robot`` as functions of theta (see module docstring).

    Parameters
    ----------
    robot : Robot — the nominal robot (its tubes are not rotated: TACTER's are keyed).
    compliance : m/N — nominal series compliance (the rig file's ``drive_train``).
    """

    def __init__(self, robot: Robot, compliance: float = 0.0):
        self.robot = robot
        self.layout = param_layout(robot, compliance)
        self.n_t = len(robot.tendons)
        self.n_tubes = len(robot.tubes)
        self.n_theta = len(self.layout.names)
        self._funcs: dict[tuple, ca.Function] = {}
        lay = self.layout
        self._i = {g: lay.select([g]) for g in GROUPS}

    # -- region structure ---------------------------------------------------------------------
    def structure(self, translations: np.ndarray) -> tuple[tuple, np.ndarray]:
        """(key, lengths (n_r,) m) of the regions for translations (n_tubes,) m."""
        rb = self.robot
        tips, acc = [], rb.tubes[0].length
        for k in range(self.n_tubes):
            if k > 0:
                acc = acc + float(translations[k])
            tips.append(acc)
        bases = [tips[k] - t.length for k, t in enumerate(rb.tubes)]
        terms = [bases[i] + td.end for i, td in zip(rb.tendon_tube, rb.tendons, strict=True)]
        cuts = sorted({0.0, *[x for x in tips + terms if x > 0]})
        key, lengths = [], []
        for a, b in zip(cuts[:-1], cuts[1:], strict=True):
            if b - a <= 1e-12:
                continue
            mid = 0.5 * (a + b)
            tubes = tuple(k for k in range(self.n_tubes) if bases[k] <= mid <= tips[k])
            if not tubes:
                continue
            tend = tuple(j for j, i in enumerate(rb.tendon_tube)
                         if i in tubes and mid <= terms[j])
            key.append((tubes, tend))
            lengths.append(b - a)
        return tuple(key), np.array(lengths)

    def _function(self, key: tuple) -> ca.Function:
        f = self._funcs.get(key)
        if f is None:
            f = self._build(key)
            self._funcs[key] = f
        return f

    def _build(self, key: tuple) -> ca.Function:
        """f(theta, d) -> (p_tip 3, motor strokes n_t, robot tensions n_t).

        d = [sensor tensions (n_t) N, h (n_t), translations (n_tubes) m, lengths (n_r) m].
        """
        rb, n_t = self.robot, self.n_t
        n_r = len(key)
        th = ca.SX.sym("theta", self.n_theta)
        d = ca.SX.sym("d", 2 * n_t + self.n_tubes + n_r)
        t_sens = d[0:n_t]
        h = d[n_t:2 * n_t]
        trans = d[2 * n_t:2 * n_t + self.n_tubes]
        length = d[2 * n_t + self.n_tubes:]
        ie, io, ic, iff = (self._i[g] for g in ("youngs_modulus", "tendon_offset",
                                                "tendon_compliance", "friction"))
        e = [th[int(i)] for i in ie]
        lam = [t_sens[j] / (1 + th[int(iff[j])] * h[j]) for j in range(n_t)]
        rxy = []
        for j, td in enumerate(rb.tendons):
            s = th[int(io[j])]
            rxy.append((s * td.offset * math.cos(td.angle), s * td.offset * math.sin(td.angle)))
        kb = [np.diag(t.kbt) for t in rb.tubes]
        ea = [t.youngs_modulus * t.section.area for t in rb.tubes]
        pos = ca.DM.zeros(3)
        rot = ca.DM.eye(3)
        ell = [0] * n_t
        for i, (tubes, tend) in enumerate(key):
            k0 = sum(e[k] * kb[k][0] for k in tubes)
            k1 = sum(e[k] * kb[k][1] for k in tubes)
            eat = sum(e[k] * ea[k] for k in tubes)
            m0 = sum(-lam[j] * rxy[j][1] for j in tend) if tend else 0
            m1 = sum(lam[j] * rxy[j][0] for j in tend) if tend else 0
            u = ca.vertcat(m0 / k0, m1 / k1, 0)
            v3 = 1 - (sum(lam[j] for j in tend) if tend else 0) / eat
            for j in tend:
                ell[j] = ell[j] + (v3 + u[0] * rxy[j][1] - u[1] * rxy[j][0]) * length[i]
            dr, dp = ca_se3_exp(length[i] * ca.vertcat(0, 0, v3), length[i] * u)
            pos = pos + ca.mtimes(rot, dp)
            rot = ca.mtimes(rot, dr)
        ib = self._i["base_offset"]
        roll = th[int(self._i["base_roll"][0])]
        tx, ty = (th[int(i)] for i in self._i["base_tilt"])
        rbase = ca.mtimes([_rot(0, tx), _rot(1, ty), _rot(2, roll)])
        p = ca.mtimes(rbase, pos) + ca.vertcat(*[th[int(i)] for i in ib])
        # strokes (ca_strokes with theta-dependent axial compliance) + series compliance
        tips, acc = [], rb.tubes[0].length
        for k in range(self.n_tubes):
            if k > 0:
                acc = acc + trans[k]
            tips.append(acc)
        strokes = []
        for j, td in enumerate(rb.tendons):
            i = rb.tendon_tube[j]
            base = tips[i] - rb.tubes[i].length
            end = base + td.end
            routed = ca.fmax(end, 0.0)
            shaft = ca.fmax(ca.fmax(-base, 0.0) - ca.fmax(-end, 0.0), 0.0)
            own = sum(lam[k] for k in range(n_t) if rb.tendon_tube[k] == i)
            comp = shaft * own / (e[i] * ea[i])
            stretch = lam[j] * (td.free_length + td.end) / (td.youngs_modulus * td.wire_area)
            strokes.append(routed - ell[j] + comp + stretch + th[int(ic[j])] * lam[j])
        return ca.Function("tact_param", [th, d], [p, ca.vertcat(*strokes), ca.vertcat(*lam)],
                           ["theta", "d"], ["p_tip", "strokes", "tensions"])

    # -- batch evaluation ---------------------------------------------------------------------
    def data_rows(self, tensions: np.ndarray, h: np.ndarray, translations: np.ndarray):
        """Group data points by region structure.

        tensions, h : (n, n_t); translations : (n, n_tubes) m.
        Returns dict key -> (indices (m,), D (n_d, m) data matrix).
        """
        groups: dict[tuple, list] = {}
        for i in range(len(tensions)):
            key, lengths = self.structure(translations[i])
            row = np.concatenate([tensions[i], h[i], translations[i], lengths])
            groups.setdefault(key, []).append((i, row))
        return {k: (np.array([i for i, _ in v]), np.array([r for _, r in v]).T)
                for k, v in groups.items()}

    def batch(self, groups: dict):
        """CasADi Function theta -> (P (3, n), S (n_t, n)) over every point of ``groups``
        (order of the original indices), plus its Jacobian function theta -> (dP, dS)."""
        th = ca.SX.sym("theta", self.n_theta)
        n = sum(len(ix) for ix, _ in groups.values())
        order = np.concatenate([ix for ix, _ in groups.values()])
        ps, ss = [], []
        for key, (_ix, D) in groups.items():
            f = self._function(key).map(D.shape[1])
            p, s, _ = f(th, ca.DM(D))
            ps.append(p)
            ss.append(s)
        P = ca.horzcat(*ps)
        S = ca.horzcat(*ss)
        inv = np.empty(n, dtype=int)
        inv[order] = np.arange(n)
        P = P[:, inv.tolist()]
        S = S[:, inv.tolist()]
        return ca.Function("batch", [th], [P, S])
