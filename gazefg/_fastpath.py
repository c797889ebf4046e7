"""The fast path: closed forms written out on plain floats where numpy's per-call overhead would cost
more than the arithmetic.

A decision reads two landmarks' 2 × 2 beliefs and a few observation sets; a step of the loop touches a
handful of points and observations. On arrays that small numpy spends several times more in call
overhead than Python floats spend in arithmetic, so that fixed work is written out here, once, and
the callers call it by the name of the maths it computes. What grows with the number of Monte-Carlo
draws stays batched in numpy (``reward/mi.py``); so does everything whose batch grows with N.

Every function restates a readable one, and a test holds the two equal (on random inputs, to
rounding unless said otherwise):

``predicted_landmarks``
    a landmark's EKF prediction ``x⁺ = f(x, û)``, ``P⁺ = F_s P F_sᵀ + F_u Q F_uᵀ`` with
    ``models.transition`` and ``models.transition_jacobians`` (filterpy's
    ``ExtendedKalmanFilter.predict`` fed by them) —
    ``tests/test_fastpath.py::test_prediction_is_filterpys``.
``stereo_update``, ``bearing_update``
    filterpy's ``ExtendedKalmanFilter.update`` (Joseph form) with ``models.stereo`` /
    ``models.bearing`` and their Jacobians, the bearing's residual ``models.angle_residual`` —
    ``tests/test_fastpath.py::test_updates_are_filterpys`` (1e-12); a whole episode against one
    filterpy EKF per landmark (``gazefg.testing.LandmarkFilters``):
    ``tests/test_ekf.py::test_an_episode_equals_one_filterpy_ekf_per_landmark`` (1e-10).
``entropies``
    ``models.gaussian_entropy`` of 2 × 2 blocks —
    ``tests/test_step_floats.py::test_the_ekf_entropy_on_floats_is_gaussian_entropy``.
``cholesky``
    ``numpy.linalg.cholesky`` of a 2 × 2 covariance (and the factor of a singular one, where numpy
    raises) — ``tests/test_reward.py::test_cholesky_of_a_degenerate_or_invalid_covariance``.
``bearing_update_kl``, ``stereo_update_kl``
    ``reward.gaussian.kl_shift_terms`` of the information-form update of one landmark —
    ``tests/test_reward.py::test_closed_form_bearing_kl_matches_the_general_update`` and
    ``…stereo_kl…``.
``bearing_linearisations``
    ``models.bearing_jacobian`` and ``models.bearing`` at each landmark mean from each camera
    position — ``tests/test_fastpath.py::test_bearing_linearisations_are_the_models``.
``kl_tables``
    the per-(landmark, observation set) KL terms of ``reward.mi.landmark_kl_samples`` (the two
    functions above, per landmark and set) — the reward against the per-draw filterpy loop,
    ``tests/test_reward.py`` (``gazefg.testing.reference_kl_samples``).
``draw_kl``
    ``c + q·ι² + ξᵀEξ`` per draw, summed in place — ``tests/test_fastpath.py::test_draw_kl_is_the_sum``.
``index_grids``
    ``numpy.indices`` of the draws, cached, in place of broadcasting — ``tests/test_reward.py``
    (the reward against the per-draw loop).
``all_finite``, ``positive_definite``
    ``numpy.isfinite(...).all()`` and ``numpy.linalg.eigvalsh(A)[0] > 0`` (its lower triangle), the
    checks of an ``Observation`` —
    ``tests/test_step_floats.py::test_an_observation_with_a_noise_eigvalsh_rejects_is_rejected``.
``robot_frame``
    ``models.to_robot_frame``'s array form —
    ``tests/test_step_floats.py::test_to_robot_frame_on_floats_is_the_array_form``.
``visits_along``
    ``world.segment_distance(points, a, b) <= radius`` —
    ``tests/test_step_floats.py::test_the_visit_tracker_is_segment_distance_within_the_radius``.
``shallow_copy``
    ``copy.copy`` of a plain object — ``tests/test_fastpath.py::test_shallow_copy_is_copy_copy``.
``combined_stereo``
    n stereo points of one landmark as one, ``Π_k N(z_k; x, R_k) = N(ẑ; x, A⁻¹)·exp(log_factor)``
    (``sensing.combine_stereo``, the particle beliefs' step) — the stacked numpy form in
    ``tests/test_fastpath.py::test_combined_stereo_is_the_stacked_form``, scipy's densities in
    ``tests/test_particle_kernels.py::test_several_stereo_points_are_one_with_the_same_likelihood``.

A landmark's state here is ``(x, y, P₀₀, P₀₁, P₁₀, P₁₁)``: its mean (m) and covariance (m²) as six
floats, robot frame. Nothing here imports gazefg: the module sits under every layer that uses it.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Iterable, Sequence
from functools import lru_cache

import numpy as np

__all__: list[str] = []  # private: the callers import the names they use

#: a landmark's mean and covariance: (x, y, P₀₀, P₀₁, P₁₀, P₁₁), m and m²
State = tuple[float, float, float, float, float, float]
#: a 2 × 2 matrix as nested floats, ``((a₀₀, a₀₁), (a₁₀, a₁₁))`` — what ``ndarray.tolist()`` gives
Matrix2 = Sequence[Sequence[float]]

_EPS = sys.float_info.epsilon
_SYMMETRY_TOL = 1e-9  # |Σ₁₀ − Σ₀₁| / tr Σ a covariance may have: rounding leaves ~1e-16 per update
_LOG_2PIE = math.log(2.0 * math.pi * math.e)  # ½·d·ln(2πe) for d = 2
_TWO_PI = 2.0 * math.pi


# --- the per-landmark EKF ---------------------------------------------------------------------------
def predicted_landmarks(states: Iterable[State], dx: float, dy: float, dth: float, dt: float,
                        control_cov: Matrix2) -> list[State]:
    """The landmarks after one step of the robot: ``x⁺ = R(−Δθ)·x − (Δx, Δy)``,
    ``P⁺ = F_s P F_sᵀ + F_u Q F_uᵀ`` with ``F_s = R(−Δθ)``, ``F_u = [[−dt·c, dt·y⁺], [dt·s, −dt·x⁺]]``.

    Args:
        states: the landmarks before the step.
        dx, dy, dth: the step's ``models.displacement`` (m, m, rad); dt: its length, s.
        control_cov: the step's effective control noise Q (``models.effective_control_cov``), nested
            floats, (m/s)² and (rad/s)².
    """
    c, s = math.cos(dth), math.sin(dth)  # F_s = R(−Δθ) = [[c, s], [−s, c]]
    (q00, q01), (q10, q11) = control_cov
    u0, u1 = -dt * c, dt * s  # F_u's v column; its ω column is dt·(y′, −x′)
    moved = []
    for x, y, a, b, b_, d in states:
        mx, my = c * x + s * y - dx, -s * x + c * y - dy
        w0, w1 = dt * my, -dt * mx
        r00, r01, r10, r11 = c * a + s * b_, c * b + s * d, -s * a + c * b_, -s * b + c * d  # F_s P
        t00, t01 = u0 * q00 + w0 * q10, u0 * q01 + w0 * q11  # F_u Q
        t10, t11 = u1 * q00 + w1 * q10, u1 * q01 + w1 * q11
        moved.append((mx, my,
                      (r00 * c + r01 * s) + (t00 * u0 + t01 * w0),
                      (-r00 * s + r01 * c) + (t00 * u1 + t01 * w1),
                      (r10 * c + r11 * s) + (t10 * u0 + t11 * w0),
                      (-r10 * s + r11 * c) + (t10 * u1 + t11 * w1)))
    return moved


def _joseph(x: float, y: float, a: float, b: float, b_: float, d: float, k00: float, k01: float, k10: float,
            k11: float, h00: float, h01: float, h10: float, h11: float, r: Matrix2, innovation: tuple[float, float],
            ) -> State:
    """``x + K·y``, ``(I − KH) P (I − KH)ᵀ + K R Kᵀ`` for a gain K and Jacobian H (2 × 2, row-major)."""
    (r00, r01), (r10, r11) = r
    i0, i1 = innovation
    j00, j01, j10, j11 = 1.0 - (k00 * h00 + k01 * h10), -(k00 * h01 + k01 * h11), \
        -(k10 * h00 + k11 * h10), 1.0 - (k10 * h01 + k11 * h11)  # I − KH
    m00, m01, m10, m11 = j00 * a + j01 * b_, j00 * b + j01 * d, j10 * a + j11 * b_, j10 * b + j11 * d  # (I − KH) P
    n00, n01, n10, n11 = k00 * r00 + k01 * r10, k00 * r01 + k01 * r11, k10 * r00 + k11 * r10, k10 * r01 + k11 * r11
    return (x + (k00 * i0 + k01 * i1), y + (k10 * i0 + k11 * i1),
            (m00 * j00 + m01 * j01) + (n00 * k00 + n01 * k01), (m00 * j10 + m01 * j11) + (n00 * k10 + n01 * k11),
            (m10 * j00 + m11 * j01) + (n10 * k00 + n11 * k01), (m10 * j10 + m11 * j11) + (n10 * k10 + n11 * k11))


def stereo_update(state: State, z: Sequence[float], noise: Matrix2) -> State:
    """The EKF update with a stereo point ``z`` (2,), m, noise W (2 × 2, m²): ``h(x) = x``, H = I,
    ``K = P (P + W)⁻¹``, then filterpy's Joseph form. A singular ``P + W`` gives NaN."""
    x, y, a, b, b_, d = state
    (w00, w01), (w10, w11) = noise
    s00, s01, s10, s11 = a + w00, b + w01, b_ + w10, d + w11  # S = H P Hᵀ + R
    det = s00 * s11 - s01 * s10
    if det == 0.0:
        det = math.nan
    i00, i01, i10, i11 = s11 / det, -s01 / det, -s10 / det, s00 / det  # S⁻¹
    k00, k01, k10, k11 = a * i00 + b * i10, a * i01 + b * i11, b_ * i00 + d * i10, b_ * i01 + d * i11  # P Hᵀ S⁻¹
    return _joseph(x, y, a, b, b_, d, k00, k01, k10, k11, 1.0, 0.0, 0.0, 1.0, noise, (z[0] - x, z[1] - y))


def bearing_update(state: State, z: float, var: float, origin: Sequence[float], floor_m2: float) -> State:
    """The EKF update with a bearing ``z`` (rad) from ``origin`` (2,), m, noise variance σ² (rad²):
    ``h(x) = atan2(y − o_y, x − o_x)``, ``H = [−Δy, Δx]/max(‖Δ‖², floor)``, the innovation wrapped to
    [−π, π), ``K = P Hᵀ/(H P Hᵀ + σ²)``, then filterpy's Joseph form."""
    x, y, a, b, b_, d = state
    ox, oy = origin
    dx, dy = x - ox, y - oy
    d2 = max(dx * dx + dy * dy, floor_m2)
    h0, h1 = -dy / d2, dx / d2
    p0, p1 = a * h0 + b * h1, b_ * h0 + d * h1  # P Hᵀ
    s = (h0 * p0 + h1 * p1) + var
    if s == 0.0:
        s = math.nan
    innovation = (z - math.atan2(dy, dx) + math.pi) % _TWO_PI - math.pi
    return _joseph(x, y, a, b, b_, d, p0 / s, 0.0, p1 / s, 0.0, h0, h1, 0.0, 0.0, ((var, 0.0), (0.0, 0.0)),
                   (innovation, 0.0))


def entropies(blocks: Iterable[Sequence[float]]) -> list[float]:
    """Differential entropy ½·ln((2πe)²·det Σ) of each 2 × 2 covariance ``(Σ₀₀, Σ₀₁, Σ₁₀, Σ₁₁)``,
    nats; NaN where det Σ ≤ 0."""
    out = []
    for a, b, c, d in blocks:
        det = a * d - b * c
        out.append(_LOG_2PIE + 0.5 * math.log(det) if det > 0.0 else math.nan)
    return out


# --- the reward's per-landmark terms ----------------------------------------------------------------
def cholesky(cov: Matrix2) -> Matrix2:
    """Lower Cholesky factor L (``LLᵀ = Σ``) of a 2 × 2 covariance as nested floats, m.

    A singular Σ (positive semi-definite; in rounding, ``det Σ ≥ −4ε·(tr Σ)²``, whatever its
    orientation) gets the factor of its degenerate Gaussian. A Σ that is not symmetric (beyond
    ``1e-9·tr Σ``), not positive semi-definite or NaN gives NaN entries; an infinite variance
    gives infinite ones.
    """
    (a, upper), (b, d) = cov
    if not abs(b - upper) <= _SYMMETRY_TOL * (abs(a) + abs(d)):  # also False for NaN
        return (math.nan, 0.0), (math.nan, math.nan)
    if a > 0.0:
        l11 = math.sqrt(a)
        l21 = b / l11
        rest = d - l21 * l21
        if rest < 0.0 and a * d - b * b >= -4.0 * _EPS * (a + d) ** 2:  # singular, a rounding below zero
            rest = 0.0
        return (l11, 0.0), (l21, math.sqrt(rest) if rest >= 0.0 else math.nan)
    if a == 0.0 and b == 0.0 and d >= 0.0:  # no spread along x
        return (0.0, 0.0), (0.0, math.sqrt(d))
    return (math.nan, 0.0), (math.nan, math.nan)


def bearing_update_kl(cov: Matrix2, jacobian: Sequence[float], var: float) -> tuple[float, float]:
    """KL terms of a 2-D Gaussian prior after one scalar observation (a bearing), in closed form.

    For a prior Σ and an observation ``z = h(x) + noise`` linearised at the mean with Jacobian H (2,),
    noise variance σ²: let ``β = HΣHᵀ/σ²``. The update adds ``Λ = HᵀH/σ²`` and ``η = ι·Hᵀ/σ²`` for an
    innovation ι; then ``det(I + ΣΛ) = 1 + β``, ``Σ_post Hᵀ = ΣHᵀ/(1 + β)``, and
    KL(posterior ‖ prior) = ``c + q·ι²`` with

        c = ½·(ln(1 + β) − β/(1 + β)),    q = ½·β / (σ²·(1 + β)²).

    Args:
        cov: Σ as nested floats ``((Σ₀₀, Σ₀₁), (Σ₁₀, Σ₁₁))`` (``ndarray.tolist()``), m².
        jacobian: H, rad/m.
        var: σ², rad².
    Returns:
        ``c``, nats, and ``q``, nats/rad²; both NaN if β ≤ −1 or NaN, which only a Σ that is not a
        covariance gives (others such may give finite values: the reward rejects them by their
        :func:`cholesky` factor).
    """
    (a, b), (b_, d) = cov
    hx, hy = jacobian
    beta = (hx * (hx * a + hy * b_) + hy * (hx * b + hy * d)) / var
    if not beta > -1.0:
        return math.nan, math.nan
    grow = 1.0 + beta
    ratio = beta / grow
    return 0.5 * (math.log1p(beta) - ratio), 0.5 / var * ratio / grow  # log1p: exact for a faint bearing


def stereo_update_kl(cov: Matrix2, noise_cov: Matrix2, count: float) -> tuple[float, Matrix2]:
    """KL terms of a 2-D Gaussian prior after n direct looks at the point, in closed form.

    For a prior Σ and n looks ``z_i = x + noise`` with noise W: the update adds ``Λ = n·W⁻¹`` and
    ``η = W⁻¹ξ``, ξ the sum of the n innovations ``z_i − μ``. With ``D = W + nΣ``:
    ``det(I + ΣΛ) = det D / det W``, ``tr (I + ΣΛ)⁻¹ = tr(W D⁻¹)`` and the posterior mean moves by
    ``Σ D⁻¹ ξ``, so KL(posterior ‖ prior) = ``c + ξᵀ E ξ`` with

        c = ½·(tr(W D⁻¹) − 2 + ln(det D / det W)),    E = ½·D⁻¹ Σ D⁻¹.

    Args:
        cov: Σ as nested floats (``ndarray.tolist()``), m².
        noise_cov: W, likewise, m².
        count: the number of looks n.
    Returns:
        ``c``, nats, and ``E`` as nested floats, nats/m²; all NaN if ``det D ≤ 0`` or NaN, which only a
        Σ that is not a covariance gives (others such may give finite values, as for
        :func:`bearing_update_kl`).
    """
    (a, b), (b_, d) = cov
    (w00, w01), (w10, w11) = noise_cov
    D00, D01, D10, D11 = count * a + w00, count * b + w01, count * b_ + w10, count * d + w11
    det = D00 * D11 - D01 * D10
    if not det > 0.0:
        return math.nan, ((math.nan, math.nan), (math.nan, math.nan))
    i00, i01, i10, i11 = D11 / det, -D01 / det, -D10 / det, D00 / det  # D⁻¹ = adj D / det D
    trace = w00 * i00 + w01 * i10 + w10 * i01 + w11 * i11
    c = 0.5 * (trace - 2.0 + math.log(det / (w00 * w11 - w01 * w10)))
    t00, t01, t10, t11 = i00 * a + i01 * b_, i00 * b + i01 * d, i10 * a + i11 * b_, i10 * b + i11 * d  # D⁻¹Σ
    return c, ((0.5 * (t00 * i00 + t01 * i10), 0.5 * (t00 * i01 + t01 * i11)),
               (0.5 * (t10 * i00 + t11 * i10), 0.5 * (t10 * i01 + t11 * i11)))


def bearing_linearisations(means: Matrix2, origins: Matrix2, floor_m2: float
                           ) -> tuple[list[tuple[float, float]], list[float]]:
    """The bearing Jacobian ``H = [−Δy, Δx]/max(‖Δ‖², floor)`` (rad/m) and the bearing ``atan2(Δy, Δx)``
    (rad) of every mean (L, 2) from every camera position (U, 2), ``Δ = mean − origin``: two lists of
    L·U entries, landmark-major."""
    jacobians, predicted = [], []
    for mx, my in means:
        for ox, oy in origins:
            dx, dy = mx - ox, my - oy
            d2 = max(dx * dx + dy * dy, floor_m2)  # NaN stays NaN
            jacobians.append((-dy / d2, dx / d2))
            predicted.append(math.atan2(dy, dx))
    return jacobians, predicted


def kl_tables(covs: Iterable[Matrix2], jacobians: Iterable[Sequence[Sequence[float]]], var: float,
              noise_cov: Matrix2, counts: Sequence[float]) -> tuple[list[float], ...]:
    """c, q, E₀₀, E₀₁ + E₁₀, E₁₁ of every (landmark, observation set): for each landmark Σ (2 × 2)
    with its U bearing Jacobians, the sets nothing (zeros), a bearing from each camera position
    (:func:`bearing_update_kl`; no E) and each stereo pair count n (:func:`stereo_update_kl`; no q).
    Five lists of L·(1 + U + S) entries, landmark-major."""
    c: list[float] = []
    q: list[float] = []
    e00: list[float] = []
    e01: list[float] = []
    e11: list[float] = []
    for cov, hs in zip(covs, jacobians):
        c.append(0.0)
        q.append(0.0)
        for h in hs:
            c_v, q_v = bearing_update_kl(cov, h, var)
            c.append(c_v)
            q.append(q_v)
        none = [0.0] * (1 + len(hs))  # no quadratic form in ξ: nothing seen, or a bearing
        e00 += none
        e01 += none
        e11 += none
        for n in counts:
            c_v, ((a, b), (b_, d)) = stereo_update_kl(cov, noise_cov, n)
            c.append(c_v)
            q.append(0.0)
            e00.append(a)
            e01.append(b + b_)
            e11.append(d)
    return c, q, e00, e01, e11


def draw_kl(c: np.ndarray, q: np.ndarray, e00: np.ndarray, e01: np.ndarray, e11: np.ndarray,
            innovation: np.ndarray, sx: np.ndarray, sy: np.ndarray) -> np.ndarray:
    """``c + q·ι² + (E₀₀ξx² + (E₀₁ + E₁₀)ξxξy + E₁₁ξy²)`` per draw (same-shape arrays), computed in
    place in ``e00`` (which it returns; ``q``, ``e01`` and ``e11`` are overwritten too): one
    temporary fewer per term."""
    e00 *= sx
    e01 *= sy
    e00 += e01
    e00 *= sx  # E₀₀ξx² + (E₀₁ + E₁₀)ξxξy
    e11 *= sy
    e11 *= sy
    e00 += e11
    q *= innovation
    q *= innovation
    e00 += q
    e00 += c
    return e00


@lru_cache(maxsize=64)
def index_grids(L: int, K: int, M: int, V: int, mode_shift: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each draw's landmark l, its mode's shift ``mode_shift·m`` and its table offset l·V, each (L, K, M),
    read-only: per-landmark and per-mode values are gathered or added onto the draws with these,
    because numpy's broadcasting costs three times a plain elementwise operation on arrays this small."""
    lane, _, mode = np.indices((L, K, M), dtype=np.intp)
    grids = (lane, mode_shift * mode, V * lane)
    for a in grids:
        a.setflags(write=False)
    return grids


# --- the loop's per-step pieces ---------------------------------------------------------------------
def all_finite(values: Iterable[float]) -> bool:
    """Whether every number is finite."""
    return all(map(math.isfinite, values))


def positive_definite(matrix: Matrix2) -> bool:
    """Whether a 1 × 1 or 2 × 2 symmetric matrix is positive definite as ``numpy.linalg.eigvalsh``
    judges it (from its lower triangle): a positive leading entry and determinant."""
    a = matrix[0][0]
    if len(matrix) == 1:
        return a > 0.0
    c, d = matrix[1]
    return a > 0.0 and a * d - c * c > 0.0


def robot_frame(points: Matrix2, x: float, y: float, c: float, s: float) -> list[tuple[float, float]]:
    """World points ``(px, py)`` seen from a robot at ``(x, y)`` heading θ (``c, s = cos θ, sin θ``):
    ``R(θ)ᵀ·(p − (x, y))``, m."""
    return [(c * (px - x) + s * (py - y), -s * (px - x) + c * (py - y)) for px, py in points]


def visits_along(points: Matrix2, visited: np.ndarray, a: Sequence[float], b: Sequence[float],
                 radius: float) -> None:
    """Mark in ``visited`` (bool, one per point) every point not yet visited within ``radius`` (m) of
    the segment from ``a`` to ``b`` (2,), m (a segment of no length is its one point)."""
    (ax, ay), (bx, by) = a, b
    abx, aby = bx - ax, by - ay
    length2 = abx * abx + aby * aby
    for j, (px, py) in enumerate(points):
        if visited[j]:
            continue
        along = (px - ax) * abx + (py - ay) * aby
        t = min(max(along / (length2 if length2 > 0.0 else 1.0), 0.0), 1.0)
        if math.hypot(px - (ax + t * abx), py - (ay + t * aby)) <= radius:
            visited[j] = True


def shallow_copy(obj):
    """``copy.copy(obj)`` for an object whose state is its ``__dict__``, without the copy protocol's
    overhead (which costs more than a decision's arithmetic)."""
    twin = object.__new__(type(obj))
    twin.__dict__.update(obj.__dict__)
    return twin


# --- the particle beliefs' step ---------------------------------------------------------------------
def combined_stereo(values: Iterable[Sequence[float]], noises: Iterable[Matrix2]
                    ) -> tuple[tuple[float, float], Matrix2, float, float]:
    """Stereo points z_k (m) with noises R_k (m², nested floats) of one landmark as one: the
    information-weighted mean ẑ = A⁻¹ Σ_k R_k⁻¹ z_k, its noise A⁻¹ = (Σ_k R_k⁻¹)⁻¹, the points'
    scatter s = Σ_k z_kᵀR_k⁻¹z_k − ẑᵀAẑ ≥ 0 about it, and log_factor =
    −½ s − (n − 1) log 2π − ½ (log det A + Σ_k log det R_k), nats (each R_k's off-diagonal taken as
    the mean of its two entries)."""
    a00 = a01 = a11 = b0 = b1 = quadratic = log_det_r = 0.0
    n = 0
    for (z0, z1), ((r00, r01), (r10, r11)) in zip(values, noises):
        r01 = 0.5 * (r01 + r10)
        det = r00 * r11 - r01 * r01
        i00, i01, i11 = r11 / det, -r01 / det, r00 / det  # R⁻¹
        a00, a01, a11 = a00 + i00, a01 + i01, a11 + i11
        b0, b1 = b0 + i00 * z0 + i01 * z1, b1 + i01 * z0 + i11 * z1
        quadratic += i00 * z0 * z0 + 2.0 * i01 * z0 * z1 + i11 * z1 * z1
        log_det_r += math.log(det)
        n += 1
    det_a = a00 * a11 - a01 * a01
    n00, n01, n11 = a11 / det_a, -a01 / det_a, a00 / det_a  # A⁻¹
    z0, z1 = n00 * b0 + n01 * b1, n01 * b0 + n11 * b1
    scatter = max(quadratic - (z0 * b0 + z1 * b1), 0.0)
    log_factor = -0.5 * scatter - (n - 1) * math.log(_TWO_PI) - 0.5 * (math.log(det_a) + log_det_r)
    return (z0, z1), ((n00, n01), (n01, n11)), scatter, log_factor
