"""The sensor model as probabilities over point hypotheses: what a belief made of samples (particles)
needs to weigh a step's outcome — whether a landmark was detected, and what was measured — and what
the full mutual-information reward needs to simulate outcomes.

Each camera detects a landmark inside its cone independently with the rig's p_d
(:class:`~gazefg.rig.DetectionModel`), so the chance that no camera detects a landmark at x is

    π(x) = ∏_c (1 − p_c(x)),   p_c(x) = p_d(‖x − o_c‖)·[x inside cone c].

A step's outcome for one landmark is either *not detected* (likelihood π(x)) or *detected*, with the
measurements the rig's observation rule makes of it — one bearing from the camera if one camera saw
it, one stereo point per camera pair if several did (likelihood (1 − π(x))·p(z | x)). Which of the
cameras in view did or did not decode a detected landmark is not weighed: a real detector misses a
marker in one camera for reasons the cone model does not know (a plate cut by the image edge, a
distractor in front of it), and the measurement itself says where the landmark is.

A belief never treats the model as certain: every p_c is clipped to [ε, 1 − ε] (``floor`` = ε), so a
landmark the model says cannot be seen may still be (a detector that reads a code beyond the modelled
range) and one the model says must be seen may be missed — one unexpected outcome never rules out a
hypothesis outright, a repeated one does (by a factor ε per look).

Measurement likelihoods drop every factor that does not depend on x: they are compared across the
hypotheses of one outcome only.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from ._fastpath import combined_stereo
from .models import wrap_angle
from .rig import Look, Rig
from .types import Observation

__all__ = ["DETECTION_FLOOR", "CombinedStereo", "combine_stereo", "detection_probabilities",
           "measurement_log_likelihood",
           "detection_log_likelihood", "outcome_log_likelihood", "camera_bearings"]

#: ε, the smallest chance a belief gives any camera to detect, or to miss, a landmark.
DETECTION_FLOOR = 1e-3


def detection_probabilities(rig: Rig, points: np.ndarray, gazes: np.ndarray,
                            floor: float = DETECTION_FLOOR) -> np.ndarray:
    """p_c of every camera for every point under every gaze, clipped to [floor, 1 − floor].

    Args:
        rig: cameras, cones and detection model.
        points: robot-frame points, shape (..., P, 2), m.
        gazes: pan angles, shape (G, C), rad.
        floor: ε.
    Returns:
        shape (..., G, P, C).
    """
    return np.clip(rig.detection_probabilities(points, np.atleast_2d(gazes)), floor, 1.0 - floor)


def camera_bearings(rig: Rig, points: np.ndarray) -> np.ndarray:
    """Direction of each point from each camera's position, shape (..., C, P) for points (..., P, 2)
    (rows of points, as the MI's kernel reads them), rad."""
    points = np.asarray(points, dtype=float)
    dx = points[..., None, :, 0] - rig.camera_offsets[:, 0, None]
    dy = points[..., None, :, 1] - rig.camera_offsets[:, 1, None]
    return np.arctan2(dy, dx)


class CombinedStereo(NamedTuple):
    """Several stereo points of one landmark as one (:func:`combine_stereo`).

    Attributes:
        value: ẑ = A⁻¹ Σ_k R_k⁻¹ z_k, (2,), m.
        noise: A⁻¹ = (Σ_k R_k⁻¹)⁻¹, (2, 2), m².
        scatter: s = Σ_k z_kᵀR_k⁻¹z_k − ẑᵀAẑ ≥ 0 (the points' spread about ẑ).
        log_factor: log of everything in Π_k N(z_k; x, R_k) free of x beyond N(ẑ; x, A⁻¹):
            −½ s − (n − 1) log 2π − ½ (log det A + Σ_k log det R_k), nats.
    """

    value: np.ndarray
    noise: np.ndarray
    scatter: float
    log_factor: float


def combine_stereo(observations: Sequence[Observation]) -> CombinedStereo:
    """n stereo points of one landmark as one measurement with the same likelihood in x:
    Π_k N(z_k; x, R_k) = N(ẑ; x, A⁻¹) · exp(log_factor). A Kalman update with (ẑ, A⁻¹) is the n
    updates in turn (H = I for all of them), in one pass over the hypotheses. One point is itself.
    Written out on floats (``_fastpath.combined_stereo``): a step combines a few points a landmark."""
    if len(observations) == 1:
        return CombinedStereo(observations[0].value, observations[0].noise, 0.0, 0.0)
    value, noise, scatter, log_factor = combined_stereo([obs.value.tolist() for obs in observations],
                                                        [obs.noise.tolist() for obs in observations])
    return CombinedStereo(np.array(value), np.array(noise), scatter, log_factor)


def measurement_log_likelihood(points: np.ndarray, observations: Sequence[Observation]) -> np.ndarray:
    """Σ log N(z; h(x), R) over one landmark's observations, without the terms free of x (the
    stereo points' scatter about their combination, :func:`combine_stereo`, is kept).

    Args:
        points: hypotheses of the landmark's robot-frame position, shape (..., 2), m.
        observations: its observations of one step (stereo points, bearings with their origin).
    Returns:
        shape (...,), nats.
    """
    points = np.asarray(points, dtype=float)
    out = np.zeros(points.shape[:-1])
    stereo = [obs for obs in observations if obs.kind == "stereo"]
    if stereo:  # Σ_k −½(z_k − x)ᵀR_k⁻¹(z_k − x) = −½(ẑ − x)ᵀA(ẑ − x) − ½ s
        one = combine_stereo(stereo)
        d0, d1 = one.value[0] - points[..., 0], one.value[1] - points[..., 1]
        (r00, r01), (r10, r11) = one.noise.tolist()
        det = r00 * r11 - r01 * r10  # R⁻¹ = [[r11, −r01], [−r10, r00]] / det
        out -= (0.5 / det) * (r11 * d0 * d0 - (r01 + r10) * d0 * d1 + r00 * d1 * d1) + 0.5 * one.scatter
    for obs in observations:
        if obs.kind != "stereo":
            d = points - obs.origin
            residual = wrap_angle(obs.value[0] - np.arctan2(d[..., 1], d[..., 0]))
            out -= 0.5 * residual**2 / obs.noise[0, 0]
    return out


def detection_log_likelihood(points: np.ndarray, detected: bool | np.ndarray, look: Look | None,
                             floor: float = DETECTION_FLOOR, p: np.ndarray | None = None) -> np.ndarray:
    """log(1 − π(x)) if the landmark was detected, log π(x) if not, under ``look``; zeros without a look.

    Args:
        points: hypotheses (..., 2), robot frame, m.
        detected: whether any camera detected the landmark; or one such flag per set of hypotheses,
            an array broadcasting against ``points.shape[:-2]`` (several landmarks' sets at once).
        look: the gaze the images were taken with, or ``None``.
        floor: ε of :func:`detection_probabilities`.
        p: ``look.detection_probability(points)`` if the caller has it already, (..., C).
    Returns:
        shape (...,), nats.
    """
    points = np.asarray(points, dtype=float)
    if look is None:
        return np.zeros(points.shape[:-1])
    p = look.detection_probability(points) if p is None else p
    miss = np.prod(1.0 - np.clip(p, floor, 1.0 - floor), axis=-1)  # π ≥ ε^C: its log is exact enough
    if np.ndim(detected) == 0:
        return np.log1p(-miss) if detected else np.log(miss)
    rows = np.broadcast_to(detected, miss.shape[:-1])
    out = np.log(miss)
    out[rows] = np.log1p(-miss[rows])
    return out


def outcome_log_likelihood(points: np.ndarray, observations: Sequence[Observation], look: Look | None,
                           floor: float = DETECTION_FLOOR, p: np.ndarray | None = None) -> np.ndarray:
    """log p(outcome | x) of one landmark's step: detected (its measurements, and 1 − π(x)) or not
    (π(x)) under ``look``.

    Without a look only the measurements count (where the cameras pointed is unknown), and an empty
    ``observations`` says nothing (zeros).

    Args:
        points: hypotheses (..., 2), robot frame, m.
        observations: the landmark's observations of the step (possibly none).
        look: the gaze the images were taken with, or ``None``.
        floor: ε of :func:`detection_probabilities`.
        p: ``look.detection_probability(points)`` if the caller has it already, (..., C).
    Returns:
        shape (...,), nats.
    """
    return (measurement_log_likelihood(points, observations)
            + detection_log_likelihood(points, bool(observations), look, floor, p))
