"""The robot the simulated rig pulls on ("plant"): strokes in, tendon tensions and tip pose out.

* :class:`ModelPlant` — the Cosserat model (:class:`tacter_ctrl.model.TactModel`) of a *true*
  robot whose parameters differ from the nominal robot file (:class:`TruthPerturbation`), so
  that a controller using the nominal model sees realistic model error.
* :class:`StiffnessPlant` — a cheap linear-spring surrogate (tests of the rig plumbing, and the
  baseline of the benchmark).

Both take tendon strokes at the robot (m, after the drive train) and tube translations (m).

Stroke -> tension with the model. Without external load the model's stroke map is exactly
affine in the tensions, ``stroke = s0(q) + C(q) T`` (the model's closed form; TactModel's own
``solve_strokes`` relies on it), where q are the translations. ModelPlant therefore evaluates
s0 and C with the model on a translation grid (default 0.5 mm, lazily, linear interpolation)
and solves the small complementarity problem (T >= 0, stroke >= command, one tight per tendon)
at every step. With a load (gravity) it calls ``TactModel.solve_strokes`` at ``model_rate_hz``
and interpolates between solves along the last secant. The tip pose is computed on demand
(``tip_pose``) from the tensions, with the base misalignment of the perturbation applied.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass

import numpy as np

from tacter_ctrl.model.lcp import solve_tension_lcp


@dataclass(frozen=True)
class TruthPerturbation:
    """How the simulated true robot differs from the nominal robot file.

    Attributes
    ----------
    youngs_modulus_scale : dict tube name -> factor (inner 0.7: "inner E 30 % off").
    tendon_offset_scale : dict tendon name -> factor on its offset (moment arm).
    base_roll : rad — extra roll of the true base about z.
    base_tilt : (2,) rad — tilt of the true base about x and y.
    base_offset : (3,) m — position error of the true base.
    """

    youngs_modulus_scale: tuple[tuple[str, float], ...] = (("outer", 1.08), ("inner", 0.70))
    tendon_offset_scale: tuple[tuple[str, float], ...] = (("outer", 0.96), ("inner_left", 1.06),
                                                          ("inner_right", 0.94))
    base_roll: float = math.radians(1.5)
    base_tilt: tuple[float, float] = (math.radians(1.3), math.radians(-1.0))
    base_offset: tuple[float, float, float] = (0.3e-3, -0.2e-3, 0.4e-3)

    @classmethod
    def none(cls) -> TruthPerturbation:
        """No perturbation: the true robot is the nominal one."""
        return cls((), (), 0.0, (0.0, 0.0), (0.0, 0.0, 0.0))

    @classmethod
    def random(cls, robot, rng: np.random.Generator, e_rel: float = 0.3,
               offset_rel: float = 0.06, angle: float = math.radians(1.5),
               offset: float = 0.5e-3) -> TruthPerturbation:
        """A random draw: E of every tube off by up to ``e_rel`` (the innermost by exactly
        ``e_rel`` with random sign), offsets by ``offset_rel`` RMS, base angles ``angle`` RMS,
        base position ``offset`` RMS per axis."""
        e = []
        for k, t in enumerate(robot.tubes):
            if k == len(robot.tubes) - 1:
                e.append((t.name, 1.0 + e_rel * rng.choice([-1.0, 1.0])))
            else:
                e.append((t.name, 1.0 + rng.uniform(-e_rel / 3, e_rel / 3)))
        o = tuple((td.name, 1.0 + offset_rel * rng.standard_normal()) for td in robot.tendons)
        return cls(tuple(e), o, angle * rng.standard_normal(),
                   tuple(angle * rng.standard_normal(2)), tuple(offset * rng.standard_normal(3)))

    def apply(self, robot):
        """The perturbed robot (``dataclasses.replace`` of tubes and tendons)."""
        es, os_ = dict(self.youngs_modulus_scale), dict(self.tendon_offset_scale)
        unknown = (set(es) - set(robot.tube_names)) | (set(os_) - set(robot.tendon_names))
        if unknown:
            raise ValueError(f"perturbation names unknown tubes/tendons: {sorted(unknown)}")
        tubes = []
        for t in robot.tubes:
            tendons = tuple(dataclasses.replace(td, offset=td.offset * os_.get(td.name, 1.0))
                            for td in t.tendons)
            f = es.get(t.name, 1.0)
            tubes.append(dataclasses.replace(t, youngs_modulus=t.youngs_modulus * f,
                                             shear_modulus=t.shear_modulus * f,
                                             tendons=tendons))
        return dataclasses.replace(robot, tubes=tuple(tubes))

    def base_transform(self) -> tuple[np.ndarray, np.ndarray]:
        """(R (3, 3), p (3,) m): true base frame in the nominal base frame."""
        ax, ay = self.base_tilt
        c, s = math.cos(self.base_roll), math.sin(self.base_roll)
        rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
        c, s = math.cos(ax), math.sin(ax)
        rx = np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])
        c, s = math.cos(ay), math.sin(ay)
        ry = np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])
        return rx @ ry @ rz, np.array(self.base_offset, dtype=float)


def solve_affine_lcp(C: np.ndarray, s0: np.ndarray, cmd: np.ndarray) -> np.ndarray:
    """Tensions T >= 0 with s0 + C T >= cmd, complementary per tendon. (n,) N.

    The model's :func:`~tacter_ctrl.model.lcp.solve_tension_lcp`; all slack when no active
    set is consistent.
    """
    T = solve_tension_lcp(C, s0 - cmd)
    return np.zeros(len(cmd)) if T is None else T


class StiffnessPlant:
    """Linear springs: ``T = k max(0, stroke)`` per tendon; tip pose from constant curvature.

    A surrogate for tests of the rig plumbing and the benchmark's baseline; not the robot.
    stiffness : (n_t,) N/m or None (defaults put each tendon's max tension at 0.6 of its
    max stroke).
    """

    name = "stiffness"

    def __init__(self, robot, stiffness=None, perturbation: TruthPerturbation | None = None):
        self.robot = robot
        self.tendon_names = robot.tendon_names
        if stiffness is None:
            stiffness = [0.6 * td.max_tension / td.max_stroke for td in robot.tendons]
        self.k = np.asarray(stiffness, dtype=float)
        self.perturbation = perturbation or TruthPerturbation.none()

    def tensions(self, strokes, translations, t: float) -> np.ndarray:
        return self.k * np.maximum(np.asarray(strokes, dtype=float), 0.0)

    def set_base(self, insertion: float, roll: float) -> None:
        """Base-stage pose (m, rad) for the following calls."""
        self.base = (float(insertion), float(roll))

    def tip_pose(self, tensions, translations, base=None) -> tuple[np.ndarray, np.ndarray]:
        """Planar piecewise-constant curvature (x-z plane): each tube's exposed part bends by
        sum(T r sin) / EI of its tendons; then the base stage (insertion along z, roll about
        z; ``base`` = (m, rad), default the last :meth:`set_base`). (3,) m, (3, 3)."""
        p = np.zeros(3)
        R = np.eye(3)
        i_t = 0
        for k, tube in enumerate(self.robot.tubes):
            length = tube.length if k == 0 else translations.get(tube.name, 0.0)
            ei = tube.youngs_modulus * float(np.max(np.diag(tube.kbt)[:2])
                                             / tube.youngs_modulus)
            moment = 0.0
            for td in tube.tendons:
                moment += tensions[i_t] * td.offset * math.cos(td.angle)
                i_t += 1
            kappa = moment / ei
            th = kappa * length
            if abs(kappa) < 1e-9:
                dp = np.array([0.0, 0.0, length])
            else:
                dp = np.array([(1 - math.cos(th)) / kappa, 0.0, math.sin(th) / kappa])
            c, s = math.cos(th), math.sin(th)
            p = p + R @ dp
            R = R @ np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])
        ins, roll = base if base is not None else getattr(self, "base", (0.0, 0.0))
        c, s = math.cos(roll), math.sin(roll)
        Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
        p = Rz @ p + np.array([0.0, 0.0, ins])
        R = Rz @ R
        Rb, pb = self.perturbation.base_transform()
        return Rb @ p + pb, Rb @ R


class ModelPlant:
    """The Cosserat model of the (perturbed) true robot in the loop.

    Parameters
    ----------
    robot : Robot — the *nominal* robot (the file).
    perturbation : TruthPerturbation — applied to make the true robot.
    gravity : (3,) m/s^2 or None — in the base frame; None or zero uses the exact affine
        stroke map at every step, else periodic full solves.
    model_rate_hz : Hz of simulated time between full solves when loaded.
    grid : m — translation grid of the affine stroke map.
    """

    name = "model"

    def __init__(self, robot, perturbation: TruthPerturbation | None = None,
                 gravity=None, model_rate_hz: float = 100.0, grid: float = 0.5e-3,
                 model=None):
        from tacter_ctrl.model import TactModel

        self.nominal = robot
        self.perturbation = perturbation if perturbation is not None else TruthPerturbation()
        self.true_robot = self.perturbation.apply(robot)
        self.model = model if model is not None else TactModel(self.true_robot)
        self.tendon_names = self.true_robot.tendon_names
        self.n_t = len(self.tendon_names)
        g = None if gravity is None else np.asarray(gravity, dtype=float)
        self.gravity = None if g is None or not np.any(g) else g
        self.period = 1.0 / model_rate_hz
        self.grid = grid
        self._cache: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}
        self._last_solve_t = -math.inf
        self._last = None                   # (strokes, tensions) of the last full solve
        self._slope = None
        self.solves = 0
        self.base_insertion = 0.0
        self.base_roll = 0.0

    def set_base(self, insertion: float, roll: float) -> None:
        """Base-stage pose (m, rad): the true base follows the rig's base axes."""
        self.base_insertion, self.base_roll = float(insertion), float(roll)

    def _act(self, translations, tensions=None, base=None):
        names = self.true_robot.tendon_names
        tens = None if tensions is None else dict(zip(names, map(float, tensions), strict=True))
        ins, roll = base if base is not None else (self.base_insertion, self.base_roll)
        return self.model.actuation(tensions=tens, translations=self._clamp(translations),
                                    base_insertion=ins, base_roll=roll, gravity=self.gravity)

    def _affine_at(self, key: tuple) -> tuple[np.ndarray, np.ndarray]:
        hit = self._cache.get(key)
        if hit is None:
            trans = self._clamp(dict(zip(self._trans_names, (k * self.grid for k in key),
                                         strict=True)))
            act = self._act(trans)
            s0 = self.model.solve(act.replace(tensions=np.zeros(self.n_t)),
                                  nodes=False).tendon_strokes
            cols = []
            for j in range(self.n_t):
                e = np.zeros(self.n_t)
                e[j] = 1.0
                cols.append(self.model.solve(act.replace(tensions=e),
                                             nodes=False).tendon_strokes - s0)
            hit = (np.asarray(s0, dtype=float), np.array(cols).T)
            self._cache[key] = hit
            self.solves += self.n_t + 1
        return hit

    def _clamp(self, translations) -> dict:
        """Translations inside each tube's range (a carriage may overrun its soft travel)."""
        out = {}
        for name, v in translations.items():
            lo, hi = self.true_robot.tubes[self.true_robot.tube_index(name)].translation
            out[name] = min(max(float(v), lo), hi)
        return out

    def affine(self, translations) -> tuple[np.ndarray, np.ndarray]:
        """(s0 (n_t,) m, C (n_t, n_t) m/N) of the stroke map at these translations."""
        translations = self._clamp(translations)
        self._trans_names = tuple(sorted(translations))
        g = [translations[n] / self.grid for n in self._trans_names]
        lo = [math.floor(x) for x in g]
        if not g:
            return self._affine_at(())
        # multilinear interpolation over the grid cell (one translated tube: linear)
        s0 = np.zeros(self.n_t)
        C = np.zeros((self.n_t, self.n_t))
        for corner in itertools.product((0, 1), repeat=len(g)):
            w = 1.0
            key = []
            for x, l0, c in zip(g, lo, corner, strict=True):
                frac = x - l0
                w *= frac if c else 1.0 - frac
                key.append(l0 + c)
            if w == 0.0:
                continue
            a, b = self._affine_at(tuple(key))
            s0 += w * a
            C += w * b
        return s0, C

    def tensions(self, strokes, translations, t: float) -> np.ndarray:
        cmd = np.asarray(strokes, dtype=float)
        if self.gravity is None:
            s0, C = self.affine(translations)
            return solve_affine_lcp(C, s0, cmd)
        if self._last is None or t - self._last_solve_t >= self.period:
            T, _ = self.model.solve_strokes(cmd, self._act(translations))
            self.solves += 1
            if self._last is not None:
                ds = cmd - self._last[0]
                with np.errstate(divide="ignore", invalid="ignore"):
                    k = np.where(np.abs(ds) > 1e-7, (T - self._last[1]) / ds, np.nan)
                self._slope = np.where(np.isfinite(k) & (k >= 0), k,
                                       self._slope if self._slope is not None else 0.0)
            self._last = (cmd.copy(), np.asarray(T, dtype=float))
            self._last_solve_t = t
            return self._last[1].copy()
        s_last, T_last = self._last
        slope = self._slope if self._slope is not None else np.zeros(self.n_t)
        return np.maximum(T_last + slope * (cmd - s_last), 0.0)

    def body(self, tensions, translations, base=None) -> tuple[np.ndarray, np.ndarray]:
        """True backbone: nodes (k, 3) m in the nominal base frame (at zero insertion, the
        base stage and the perturbation's base misalignment applied) and radii (k,) m."""
        res = self.model.solve(self._act(translations, tensions, base), nodes=True)
        Rb, pb = self.perturbation.base_transform()
        return np.asarray(res.backbone) @ Rb.T + pb, np.asarray(res.radius, dtype=float)

    def tip_pose(self, tensions, translations, base=None) -> tuple[np.ndarray, np.ndarray]:
        """True tip (position (3,) m, rotation (3, 3)) in the nominal base frame (at zero
        insertion); ``base`` = (insertion m, roll rad) of the base stage (default: the last
        :meth:`set_base`)."""
        res = self.model.solve(self._act(translations, tensions, base), nodes=False)
        Rb, pb = self.perturbation.base_transform()
        return Rb @ np.asarray(res.tip_position) + pb, Rb @ np.asarray(res.tip_rotation)
