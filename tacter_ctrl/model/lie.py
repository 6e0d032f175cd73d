"""SO(3)/SE(3) helpers in numpy (batched) and CasADi (symbolic), shared by the model."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

#: Below this squared angle the exponential's coefficients use their Taylor series.
_SMALL_ANGLE_SQ = 1e-2


def skew(w: np.ndarray) -> np.ndarray:
    """(..., 3) -> (..., 3, 3) cross-product matrices."""
    w = np.asarray(w, dtype=float)
    z = np.zeros(w.shape[:-1])
    return np.stack([np.stack([z, -w[..., 2], w[..., 1]], -1),
                     np.stack([w[..., 2], z, -w[..., 0]], -1),
                     np.stack([-w[..., 1], w[..., 0], z], -1)], -2)


def exp_coefficients(th2: np.ndarray):
    """a = sin t / t, b = (1 - cos t) / t^2, c = (t - sin t) / t^3 at t^2 = th2 (arrays).

    Taylor series below ``_SMALL_ANGLE_SQ`` (no cancellation, no 0/0).
    """
    small = th2 < _SMALL_ANGLE_SQ
    safe = np.where(small, 1.0, th2)
    th = np.sqrt(safe)
    a = np.where(small, 1 - th2 / 6 + th2**2 / 120 - th2**3 / 5040, np.sin(th) / th)
    b = np.where(small, 0.5 - th2 / 24 + th2**2 / 720 - th2**3 / 40320,
                 (1 - np.cos(th)) / safe)
    c = np.where(small, 1 / 6 - th2 / 120 + th2**2 / 5040 - th2**3 / 362880,
                 (th - np.sin(th)) / (safe * th))
    return a, b, c


def se3_exp_one(v, u) -> tuple[np.ndarray, np.ndarray]:
    """Exponential of one body twist with scalar math (fast for a single 3-vector pair)."""
    ux, uy, uz = float(u[0]), float(u[1]), float(u[2])
    th2 = ux * ux + uy * uy + uz * uz
    if th2 < _SMALL_ANGLE_SQ:
        a = 1 - th2 / 6 + th2**2 / 120 - th2**3 / 5040
        b = 0.5 - th2 / 24 + th2**2 / 720 - th2**3 / 40320
        c = 1 / 6 - th2 / 120 + th2**2 / 5040 - th2**3 / 362880
    else:
        th = math.sqrt(th2)
        a = math.sin(th) / th
        b = (1 - math.cos(th)) / th2
        c = (th - math.sin(th)) / (th2 * th)
    k = np.array([[0.0, -uz, uy], [uz, 0.0, -ux], [-uy, ux, 0.0]])
    k2 = k @ k
    rot = a * k + b * k2
    vm = b * k + c * k2
    rot[0, 0] += 1.0
    rot[1, 1] += 1.0
    rot[2, 2] += 1.0
    vm[0, 0] += 1.0
    vm[1, 1] += 1.0
    vm[2, 2] += 1.0
    return rot, vm @ np.asarray(v, dtype=float)


def rot_z(angle: float) -> np.ndarray:
    """(3, 3) rotation about z by ``angle`` rad."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


# ---------------------------------------------------------------- CasADi (SX or MX) versions


def ca_skew(w):
    """3-vector -> 3x3 cross-product matrix (CasADi)."""
    return ca.vertcat(ca.horzcat(0, -w[2], w[1]), ca.horzcat(w[2], 0, -w[0]),
                      ca.horzcat(-w[1], w[0], 0))


def ca_se3_exp(v, u):
    """Exponential of the body twist (v, u) (CasADi): returns (R 3x3, p 3x1).

    Both branches are evaluated by CasADi, so the exact branch is fed a safe angle when the
    angle is small (no NaN in values or derivatives at u = 0).
    """
    th2 = ca.dot(u, u)
    small = th2 < _SMALL_ANGLE_SQ
    safe = ca.if_else(small, 1.0, th2)
    th = ca.sqrt(safe)
    a = ca.if_else(small, 1 - th2 / 6 + th2**2 / 120 - th2**3 / 5040, ca.sin(th) / th)
    b = ca.if_else(small, 0.5 - th2 / 24 + th2**2 / 720 - th2**3 / 40320,
                   (1 - ca.cos(th)) / safe)
    c = ca.if_else(small, 1 / 6 - th2 / 120 + th2**2 / 5040 - th2**3 / 362880,
                   (th - ca.sin(th)) / (safe * th))
    k = ca_skew(u)
    k2 = ca.mtimes(k, k)
    eye = ca.DM.eye(3)
    rot = eye + a * k + b * k2
    p = ca.mtimes(eye + b * k + c * k2, v)
    return rot, p


def ca_rot_z(angle):
    """3x3 rotation about z (CasADi)."""
    c, s = ca.cos(angle), ca.sin(angle)
    return ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(s, c, 0), ca.horzcat(0, 0, 1))
