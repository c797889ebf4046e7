"""Find and decode markers in one image, with corners refined to a small fraction of a pixel.

OpenCV finds the codes and decodes them; the corners it reports are good to about a pixel, which
at 640 px is 0.05° of bearing — too coarse for stereo range at a 0.15 m baseline. Each decoded
marker is therefore aligned to its own known pattern (ECC, homography): every edge pixel of the
code votes, and the corners come out good to a few hundredths of a pixel.

OpenCV's detector calls can throw (``cv2.error``, e.g. a convex-hull assertion inside the QR
detector); a failure is reported in the :class:`DetectionReport`, never raised, so one bad frame
cannot end a run.

Image coordinates: x to the right, y down, pixel centres at integer coordinates (OpenCV's).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass

import cv2
import numpy as np

from ..errors import ConfigError
from .markers import ARUCO_DICTIONARY, MarkerPattern, check_marker_ids, marker_pattern

__all__ = ["Detection", "DetectionReport", "MarkerDetector", "quad_centre", "opencv_message"]

#: Largest side of the template the refinement aligns, px: beyond this, more pixels cost time and
#: add little (the image pixels, not the template's, limit the accuracy).
_TEMPLATE_PX = 120
_ECC_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 1e-4)


def quad_side(corners: np.ndarray) -> float:
    """Mean side length of a quad given by its four corners in order (4, 2), px."""
    c = np.asarray(corners, dtype=float)
    return float(np.mean(np.linalg.norm(c - np.roll(c, 1, axis=0), axis=1)))


def quad_centre(corners: np.ndarray) -> np.ndarray:
    """Image of the centre of a square seen in perspective: where its diagonals cross, shape (2,), px.

    (The mean of the four corners is not the centre's image once the square is seen at an angle.)
    """
    c = np.asarray(corners, dtype=float)
    d1, d2 = c[2] - c[0], c[3] - c[1]
    denom = d1[0] * d2[1] - d1[1] * d2[0]
    if abs(denom) < 1e-12:  # degenerate quad: no crossing, fall back to the mean
        return c.mean(axis=0)
    r = c[1] - c[0]
    s = (r[0] * d2[1] - r[1] * d2[0]) / denom
    return c[0] + s * d1


@dataclass(frozen=True, eq=False)
class Detection:
    """One decoded marker of a known id.

    Attributes:
        marker_id: the id it carries.
        corners: the code's corners as printed — top-left, top-right, bottom-right, bottom-left —
            in image coordinates, shape (4, 2), px.
        refined: whether the corners were aligned to the pattern (else: OpenCV's own corners).
    """

    marker_id: int
    corners: np.ndarray
    refined: bool

    @property
    def centre(self) -> np.ndarray:
        """Image of the code's centre, shape (2,), px."""
        return quad_centre(self.corners)


@dataclass(frozen=True, eq=False)
class DetectionReport:
    """Everything one image gave.

    Attributes:
        detections: decoded markers of known ids, upright, each id at most once.
        decode_failures: codes located but not decoded (QR only: ArUco has no such state).
        unknown: payloads decoded but not known marker ids (not a decimal id, or not in the set).
        rejected: decoded known ids thrown out — not upright (a mirrored QR code reads as turned by
            90°), or the same id twice in the image.
        errors: messages of detector calls that threw (the image then gave nothing).
    """

    detections: tuple[Detection, ...] = ()
    decode_failures: int = 0
    unknown: tuple[str, ...] = ()
    rejected: int = 0
    errors: tuple[str, ...] = ()


class MarkerDetector:
    """Detects and decodes markers of one kind.

    Args:
        kind: ``"qr"`` (OpenCV's ``QRCodeDetectorAruco``) or ``"aruco"`` (``DICT_4X4_50``).
        known_ids: marker ids to accept; others are counted as unknown. ``None`` accepts any id.
        refine: align each marker to its pattern for sub-pixel corners.
        max_tilt_deg: reject markers whose printed "up" is further than this from the image's up.
            Markers hang upright and the cameras do not roll, so a marker read as turned is a
            mirror image (OpenCV decodes mirrored QR codes, as turned by 90°) or a misreading.
            ``None`` accepts any orientation.
    """

    def __init__(self, kind: str = "qr", known_ids: Iterable[int] | None = None, refine: bool = True,
                 max_tilt_deg: float | None = 45.0):
        ids = None if known_ids is None else [int(i) for i in known_ids]
        check_marker_ids(kind, ids or (), key="marker")  # in the caller's order: the first bad id is named
        self.known_ids = None if ids is None else frozenset(ids)
        if max_tilt_deg is not None and not 0.0 < max_tilt_deg <= 180.0:
            raise ConfigError(f"must be in (0, 180] degrees or None, got {max_tilt_deg!r}", key="max_tilt_deg")
        self.kind = kind
        self.refine = bool(refine)
        self.max_tilt_deg = max_tilt_deg
        if kind == "qr":
            self._qr = cv2.QRCodeDetectorAruco()
        else:
            self._aruco = cv2.aruco.ArucoDetector(
                cv2.aruco.getPredefinedDictionary(ARUCO_DICTIONARY), cv2.aruco.DetectorParameters()
            )

    def detect(self, image: np.ndarray) -> DetectionReport:
        """Markers in ``image``: grey (H, W), RGB (H, W, 3) or RGBA (H, W, 4), uint8."""
        try:
            gray = _to_gray(image)
            candidates, failures = self._find(gray)
        except cv2.error as exc:
            return DetectionReport(errors=(opencv_message(exc),))
        unknown: list[str] = []
        found: list[tuple[int, np.ndarray]] = []
        rejected = 0
        for payload, corners in candidates:
            marker_id = _parse_id(payload)
            if marker_id is None or (self.known_ids is not None and marker_id not in self.known_ids):
                unknown.append(payload)
            elif not self._upright(corners):
                rejected += 1
            else:
                found.append((marker_id, corners))
        counts = Counter(marker_id for marker_id, _ in found)
        detections: list[Detection] = []
        for marker_id, corners in found:
            if counts[marker_id] > 1:  # the same id twice: which one is the landmark is unknowable
                rejected += 1
                continue
            refined = None
            if self.refine:
                try:
                    refined = _align(gray, corners, marker_pattern(self.kind, marker_id))
                except cv2.error:  # ECC did not converge: keep OpenCV's corners
                    refined = None
            detections.append(Detection(marker_id, corners if refined is None else refined, refined is not None))
        return DetectionReport(tuple(detections), failures, tuple(unknown), rejected)

    def _find(self, gray: np.ndarray) -> tuple[list[tuple[str, np.ndarray]], int]:
        """(payload, corners (4, 2)) of every decoded code, and the number located but not decoded."""
        if self.kind == "qr":
            ok, payloads, points, _ = self._qr.detectAndDecodeMulti(gray)
            if not ok or points is None:
                return [], 0
            points = np.asarray(points, dtype=float).reshape(-1, 4, 2)
            decoded = [(s, c) for s, c in zip(payloads, points) if s]
            return decoded, len(points) - len(decoded)
        corners, ids, _ = self._aruco.detectMarkers(gray)
        if ids is None or len(ids) == 0:
            return [], 0
        return [(str(int(i)), np.asarray(c, dtype=float).reshape(4, 2)) for i, c in zip(np.ravel(ids), corners)], 0

    def _upright(self, corners: np.ndarray) -> bool:
        if self.max_tilt_deg is None:
            return True
        up = corners[0] - corners[3]  # bottom-left → top-left, as printed
        tilt_deg = np.degrees(np.arctan2(up[0], -up[1]))  # 0 when it points to the image's top
        return abs(tilt_deg) <= self.max_tilt_deg


def _to_gray(image: np.ndarray) -> np.ndarray:
    image = np.asarray(image)
    if image.ndim == 3 and image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_RGBA2GRAY)
    if image.ndim == 3 and image.shape[2] == 3:
        return cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    if image.ndim == 3 and image.shape[2] == 1:
        return image[:, :, 0]
    return image  # anything else goes to OpenCV as it is, which rejects it with a cv2.error


def _parse_id(payload: str) -> int | None:
    """The marker id a payload carries: a plain decimal number, else ``None``."""
    return int(payload) if payload.isascii() and payload.isdigit() else None


def opencv_message(exc: Exception) -> str:
    """An OpenCV error in one line: its last line, without the ``OpenCV(version) file:line: error:``
    prefix (what a user can act on, e.g. ``(-215:Assertion failed) … in function 'cvtColor'``)."""
    lines = str(exc).strip().splitlines() or [""]
    return " ".join(lines[-1].split("error: ", 1)[-1].split())


def _align(gray: np.ndarray, corners: np.ndarray, pattern: MarkerPattern) -> np.ndarray | None:
    """Corners of ``pattern`` aligned to ``gray`` by ECC from the initial ``corners``; ``None`` when
    the alignment fits poorly or moves a corner implausibly far (more than a module)."""
    module_px = quad_side(corners) / pattern.code_modules
    scale = int(max(1, min(round(module_px), _TEMPLATE_PX // pattern.modules.shape[0])))
    template = pattern.image(scale).astype(np.float32)
    template_corners = pattern.code_corners(scale).astype(np.float32)
    H = cv2.getPerspectiveTransform(template_corners, corners.astype(np.float32))
    # Work on a crop around the whole marker (quiet zone included) and a margin of one module.
    n = template.shape[0]
    outline = cv2.perspectiveTransform(np.array([[[0, 0]], [[n, 0]], [[n, n]], [[0, n]]], np.float32), H)
    lo = np.maximum(np.floor(outline.reshape(4, 2).min(axis=0) - module_px), 0).astype(int)
    hi = np.minimum(np.ceil(outline.reshape(4, 2).max(axis=0) + module_px), gray.shape[::-1]).astype(int)
    if np.any(hi - lo < 8):
        return None
    patch = gray[lo[1]:hi[1], lo[0]:hi[0]].astype(np.float32)
    shift = np.array([[1, 0, -lo[0]], [0, 1, -lo[1]], [0, 0, 1]], dtype=float)
    warp = (shift @ H).astype(np.float32)
    warp /= warp[2, 2]
    mask = np.full(patch.shape, 255, np.uint8)  # lets ECC ignore what falls outside the crop
    cc, warp = cv2.findTransformECC(template, patch, warp, cv2.MOTION_HOMOGRAPHY, _ECC_CRITERIA, mask, 3)
    refined = cv2.perspectiveTransform(
        template_corners.reshape(-1, 1, 2).astype(np.float64), np.linalg.inv(shift) @ warp.astype(np.float64)
    ).reshape(4, 2)
    # OpenCV's guess of a QR code's fourth corner (the one without a finder pattern) is often a few
    # pixels off, so a corner may move by up to a module; a worse fit shows as a low correlation.
    if not np.all(np.isfinite(refined)) or cc < 0.8 or np.max(np.abs(refined - corners)) > max(2.0, module_px):
        return None
    return refined
