"""The model (docs/model.md) as pure, vectorised functions: motion, landmark transition, sensors, Jacobians.

Shapes: points are ``(..., 2)`` arrays in the robot frame (m); any leading dimensions (landmarks,
samples, ...) broadcast. Controls are scalars ``v`` (m/s) and ``omega`` (rad/s) held for ``dt`` (s).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from ._fastpath import robot_frame
from .types import Control

__all__ = [
    "MIN_VARIANCE",
    "MAX_VARIANCE",
    "wrap_angle",
    "displacement",
    "transition",
    "transition_jacobians",
    "pose_step",
    "control_between",
    "to_robot_frame",
    "stereo",
    "stereo_jacobian",
    "bearing",
    "bearing_jacobian",
    "gaussian_entropy",
    "effective_control_cov",
    "executed_control",
    "control_noise_root",
    "angle_residual",
    "PAPER_CONTROL_COV",
    "BEARING_FLOOR_M2",
]

#: The paper's control noise Q = diag(σv², σω²) = diag(0.01, 0.01), (m/s)² and (rad/s)²; read-only,
#: so it can serve as a default argument.
PAPER_CONTROL_COV = np.diag([0.01, 0.01])
PAPER_CONTROL_COV.setflags(write=False)

#: The floor of ‖d‖² in the bearing Jacobian :func:`bearing_jacobian`, m².
BEARING_FLOOR_M2 = 1e-12
#: The smallest and the largest noise variance a config or a rig may give (of a position, m², an
#: angle, rad², or a speed, (m/s)², (rad/s)²): σ from 10 µm to 100 m — beyond any sensor or base
#: either way, and far from what makes the Gaussian algebra of the update and the reward lose a
#: matrix (an inverse of 5e-324 is infinite).
MIN_VARIANCE, MAX_VARIANCE = 1e-10, 1e4


def wrap_angle(angle_rad: np.ndarray | float, out: np.ndarray | None = None) -> np.ndarray:
    """Wrap angles to [-π, π); into ``out`` if given (it may be ``angle_rad`` itself)."""
    if out is None:
        return (np.asarray(angle_rad) + np.pi) % (2.0 * np.pi) - np.pi
    np.add(angle_rad, np.pi, out=out)
    np.remainder(out, 2.0 * np.pi, out=out)
    out -= np.pi
    return out


def angle_residual(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a − b`` for angles, wrapped to [-π, π) — the innovation of a bearing (filterpy's ``residual``)."""
    return wrap_angle(np.subtract(a, b))


def displacement(v: float, omega: float, dt: float) -> tuple[float, float, float]:
    """The robot's motion over one step, expressed in the *new* robot frame.

    Forward ``v·dt`` along the old heading, then a rotation by ``omega·dt``. Returns
    ``(Δx, Δy, Δθ) = (v·dt·cos(ω·dt), −v·dt·sin(ω·dt), ω·dt)``; the minus sign is the old origin's
    offset seen from the rotated frame (docs/model.md).
    """
    dth = omega * dt
    c, s = _cos_sin(dth)
    return v * dt * c, -v * dt * s, dth


def _cos_sin(angle_rad):
    """cos and sin; plain floats for a scalar (math's functions cost far less per call than numpy's)."""
    if isinstance(angle_rad, (float, int)):
        return math.cos(angle_rad), math.sin(angle_rad)
    return np.cos(angle_rad), np.sin(angle_rad)


def transition(points: np.ndarray, v: float, omega: float, dt: float) -> np.ndarray:
    """Static points seen from the robot after one step: ``l' = R(−Δθ)·l − (Δx, Δy)``.

    Args:
        points: robot-frame positions before the step, shape (..., 2), m.
        v, omega: the control; arrays broadcasting against ``points[..., 0]`` are allowed.
    Returns:
        robot-frame positions after the step, same shape.
    """
    points = np.asarray(points, dtype=float)
    c, s = _cos_sin(omega * dt)
    dx, dy = v * dt * c, -v * dt * s  # displacement(v, omega, dt), without its cos and sin twice
    if isinstance(c, float):  # one control for every point: one small matmul (the policy's hot path)
        out = points @ np.array([[c, -s], [s, c]])
        out -= (dx, dy)
        return out
    x, y = points[..., 0], points[..., 1]
    out = np.empty(np.broadcast_shapes(points.shape, np.shape(c) + (2,)))
    out[..., 0] = c * x + s * y - dx
    out[..., 1] = -s * x + c * y - dy
    return out


def transition_jacobians(points: np.ndarray, v: float, omega: float, dt: float,
                         moved: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Jacobians of :func:`transition` with respect to the point and to the control ``(v, ω)``.

    Args:
        points, v, omega, dt: as for :func:`transition`.
        moved: ``transition(points, v, omega, dt)`` if the caller has it already: the ω column of
            ``F_u`` is ``dt·(l'_y, −l'_x)`` of the moved point ``l'``.
    Returns:
        ``F_s`` shape (2, 2) (the same for every point: ``R(−Δθ)``) and ``F_u`` shape (..., 2, 2).
    """
    points = np.asarray(points, dtype=float)
    if moved is None:
        moved = transition(points, v, omega, dt)
    c, s = _cos_sin(omega * dt)
    F_s = np.array([[c, s], [-s, c]])
    F_u = np.empty(points.shape + (2,))
    # column 0: d/dv of −(Δx, Δy); column 1: d/dω of R(−ωdt)·l − (Δx, Δy)
    F_u[..., 0, 0] = -dt * c
    F_u[..., 1, 0] = dt * s
    F_u[..., 1] = moved[..., ::-1] * (dt, -dt)
    return F_s, F_u


def pose_step(pose: np.ndarray, v: float, omega: float, dt: float) -> np.ndarray:
    """A world-frame pose ``(x, y, θ)`` after one step of the motion model (forward, then rotate)."""
    x, y, th = np.asarray(pose, dtype=float).tolist()  # on floats: the worlds call it every step
    d = v * dt
    return np.array([x + d * math.cos(th), y + d * math.sin(th), float(wrap_angle(th + omega * dt))])


def control_between(start: np.ndarray, end: np.ndarray, dt: float) -> Control:
    """The (v, ω) held for ``dt`` whose :func:`pose_step` best explains a motion from world pose
    ``start`` to ``end`` (x, y, θ; m, rad): the motion model's inverse, for odometry.

    ``ω·dt`` is the heading change (wrapped). The model moves only along the start heading, so no
    ``v`` reproduces a sideways displacement; ``v·dt`` is the displacement's component along the start
    heading, which puts the model's end point nearest the true one (least squares). It is exact for
    motion the model can make (forward, then turn); for an arc of length ``s`` turning by ``φ`` it is
    ``s·sin φ/φ`` and the model's end misses the true one sideways by ``s·(1 − cos φ)/φ ≈ s·φ/2``,
    which Q must cover. (The chord, ``|end − start|``, is longer by ``s·φ²/8`` and misses by more.)
    """
    x0, y0, th0 = np.asarray(start, dtype=float)
    x1, y1, th1 = np.asarray(end, dtype=float)
    forward = math.cos(th0) * (x1 - x0) + math.sin(th0) * (y1 - y0)
    return Control(forward / dt, float(wrap_angle(th1 - th0)) / dt)


def to_robot_frame(points_world: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """World-frame points (..., 2) seen from a robot at world pose ``(x, y, θ)``."""
    x, y, th = (float(p) for p in pose)
    c, s = math.cos(th), math.sin(th)
    points = np.asarray(points_world, dtype=float)
    if points.ndim == 2 and len(points) <= 8:  # a scenario's landmarks, every step
        return np.array(robot_frame(points.tolist(), x, y, c, s)).reshape(points.shape)
    d = points - np.array([x, y])
    return np.stack((c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]), axis=-1)


def stereo(points: np.ndarray) -> np.ndarray:
    """Stereo measurement function: the point itself, shape (..., 2)."""
    return np.asarray(points, dtype=float)


def stereo_jacobian(points: np.ndarray) -> np.ndarray:
    """Jacobian of :func:`stereo`: the identity, shape (..., 2, 2)."""
    points = np.asarray(points, dtype=float)
    return np.broadcast_to(np.eye(2), points.shape[:-1] + (2, 2))


def bearing(points: np.ndarray, origin: np.ndarray = (0.0, 0.0)) -> np.ndarray:
    """Bearing measurement function: direction from ``origin`` to each point, shape (...,), rad."""
    d = np.asarray(points, dtype=float) - np.asarray(origin, dtype=float)
    return np.arctan2(d[..., 1], d[..., 0])


def bearing_jacobian(points: np.ndarray, origin: np.ndarray = (0.0, 0.0)) -> np.ndarray:
    """Jacobian of :func:`bearing` with respect to the point: ``[−dy, dx]/‖d‖²``, shape (..., 1, 2).

    At the origin itself the bearing is undefined; ‖d‖² is floored at :data:`BEARING_FLOOR_M2` so a
    belief sitting on the sensor gives a huge but finite Jacobian instead of NaN.
    """
    d = np.asarray(points, dtype=float) - np.asarray(origin, dtype=float)
    r2 = np.maximum(d[..., 0] ** 2 + d[..., 1] ** 2, BEARING_FLOOR_M2)
    return np.stack((-d[..., 1] / r2, d[..., 0] / r2), axis=-1)[..., None, :]


def gaussian_entropy(covs: np.ndarray) -> np.ndarray:
    """Differential entropy ½·ln((2πe)^d·det Σ) of Gaussians with covariances (..., d, d), nats."""
    covs = np.asarray(covs, dtype=float)
    d = covs.shape[-1]
    sign, logdet = np.linalg.slogdet(covs)
    return 0.5 * (d * np.log(2.0 * np.pi * np.e) + np.where(sign > 0, logdet, np.nan))


def effective_control_cov(v: float, omega: float, control_cov: np.ndarray) -> np.ndarray:
    """The control noise a step really has: Q while driving, none when the robot is told to stand
    still (a stopped robot does not drift — the paper's entropy is flat once the robot stops)."""
    if v == 0.0 and omega == 0.0:
        return np.zeros((2, 2))
    return np.asarray(control_cov, dtype=float)


@lru_cache(maxsize=32)
def _control_root(q: tuple[float, float, float, float]) -> np.ndarray:
    """A lower-triangular square root of Q = ``q`` (row-major): Cholesky's, or for a semi-definite Q
    (e.g. no noise on v) the factor with a zero pivot. Cached: a world's Q is one of a few."""
    Q = np.array(q).reshape(2, 2)
    try:
        root = np.linalg.cholesky(Q)
    except np.linalg.LinAlgError:
        l11 = np.sqrt(Q[0, 0])
        l21 = Q[1, 0] / l11 if l11 > 0.0 else 0.0
        root = np.array([[l11, 0.0], [l21, np.sqrt(max(Q[1, 1] - l21 * l21, 0.0))]])
    root.setflags(write=False)
    return root


def control_noise_root(control_cov: np.ndarray) -> np.ndarray:
    """A lower-triangular L with L·Lᵀ = Q for a (2, 2) positive semi-definite Q (read-only): the
    Cholesky factor, or for a semi-definite Q the factor with a zero pivot."""
    return _control_root(tuple(np.asarray(control_cov, dtype=float).ravel().tolist()))


def executed_control(control: Control, control_cov: np.ndarray, draw: np.ndarray) -> Control:
    """The control a world really executes: ``û + chol(Q')·draw`` ~ N(û, Q'), with Q' the
    :func:`effective_control_cov` (no noise when the robot is told to stand still).

    Args:
        control: the commanded (v, ω), m/s and rad/s.
        control_cov: Q, (2, 2), (m/s)² and (rad/s)².
        draw: two standard normal numbers, (2,). Worlds draw them every step, stopped or not, so
            the noise of step t is the same whatever happened before.
    """
    Q = effective_control_cov(control.v, control.omega, control_cov)
    if not Q.any():
        return control
    noise = _control_root(tuple(Q.ravel().tolist())) @ np.asarray(draw, dtype=float)
    return Control(control.v + float(noise[0]), control.omega + float(noise[1]))
