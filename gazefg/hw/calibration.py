"""The two calibrations a robot needs before a first run, and writing them into the robot config.

- Pan zero offsets: with a marker placed at a known point ahead of the robot, each pan is turned until
  the marker sits on its camera's optical axis (the column ``cx``); the shaft angle then, minus the
  direction from the pan axis to the marker, is the servo's offset.
- Intrinsics: ``cv2.calibrateCamera`` on chessboard views.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Sequence
from pathlib import Path

import cv2
import numpy as np

from ..errors import ConfigError, DeviceError
from .devices import Cameras, PanServos

__all__ = ["calibrate_pans", "calibrate_intrinsics", "set_camera_key", "qr_centre_column"]

#: image → the marker's centre column, px (or ``None`` when no marker is seen).
Locator = Callable[[np.ndarray], "float | None"]


def qr_centre_column(image: np.ndarray) -> float | None:
    """Column of the centre of the (one) QR code in view; the calibration target needs no decoding."""
    found, points = cv2.QRCodeDetector().detect(image)
    return float(points.reshape(-1, 2)[:, 0].mean()) if found and points is not None else None


def calibrate_pans(pans: PanServos, cameras: Cameras, locate: Locator, fx: Sequence[float], cx: Sequence[float],
                   mounts_m: Sequence[Sequence[float]], marker_m: Sequence[float], tolerance_rad: float = 1e-3,
                   max_iterations: int = 8, timeout_s: float = 1.0) -> np.ndarray:
    """Zero offsets (C,), rad, of pans whose driver currently applies no offset.

    Args:
        pans, cameras: the devices (pans opened with zero offsets: gaze = shaft angle).
        locate: finds the marker's centre column in an image.
        fx, cx: focal length and principal column of each camera, px.
        mounts_m: pan-axis position of each camera, robot frame, m.
        marker_m: where the marker stands, robot frame, m.
    """
    wanted = np.array([math.atan2(marker_m[1] - m[1], marker_m[0] - m[0]) for m in mounts_m])
    shaft = wanted.copy()
    done = np.zeros(len(shaft), dtype=bool)
    for _ in range(max_iterations):
        pans.command(shaft)
        reading, _ = pans.wait_settled(timeout_s)
        frames = cameras.grab(timeout_s)
        for k, frame in enumerate(frames):
            if done[k]:
                continue
            column = None if frame is None else locate(frame.image)
            if column is None:
                raise DeviceError(f"camera {getattr(cameras, 'names', range(len(frames)))[k]}: no marker seen at "
                                  f"pan {np.rad2deg(reading.positions_rad[k]):.1f}°; place it at {list(marker_m)} m")
            error = math.atan2(cx[k] - column, fx[k])  # left of the axis (u < cx) is a positive angle
            shaft[k] = reading.positions_rad[k] + error
            done[k] = abs(error) <= tolerance_rad
        if done.all():
            return pans.read().positions_rad - wanted
    raise DeviceError(f"pan calibration did not converge in {max_iterations} iterations (cameras "
                      f"{np.flatnonzero(~done).tolist()}); is the marker steady and in view?")


def calibrate_intrinsics(images: Sequence[np.ndarray], board: tuple[int, int], square_m: float) -> tuple[dict, float]:
    """Intrinsics from chessboard views: ``{fx, fy, cx, cy, dist}`` and the RMS reprojection error, px.

    Args:
        images: grey or BGR views of the board, all of one size.
        board: inner corners per row and column, e.g. (9, 6).
        square_m: side of a square, m.
    """
    pattern = np.zeros((board[0] * board[1], 3), np.float32)
    pattern[:, :2] = np.mgrid[0:board[0], 0:board[1]].T.reshape(-1, 2) * square_m
    object_points, image_points, size = [], [], None
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-3)
    for image in images:
        grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        found, corners = cv2.findChessboardCorners(grey, board)
        if not found:
            continue
        corners = cv2.cornerSubPix(grey, corners, (5, 5), (-1, -1), criteria)
        object_points.append(pattern)
        image_points.append(corners)
        size = grey.shape[::-1]
    if len(object_points) < 3:
        raise ConfigError(f"the chessboard ({board[0]}×{board[1]} inner corners) was found in {len(object_points)} "
                          f"of {len(images)} images; at least 3 are needed")
    rms, matrix, dist, _, _ = cv2.calibrateCamera(object_points, image_points, size, None, None)
    return {"fx": float(matrix[0, 0]), "fy": float(matrix[1, 1]), "cx": float(matrix[0, 2]),
            "cy": float(matrix[1, 2]), "dist": [float(v) for v in dist.ravel()]}, float(rms)


def set_camera_key(path: str | Path, camera: int, key: str, value_toml: str) -> None:
    """Set ``key = value_toml`` in the ``camera``-th (0-based) ``[[camera]]`` table of a TOML file,
    keeping everything else (comments, order) as it is."""
    path = Path(path)
    lines = path.read_text().splitlines(keepends=True)
    headers = [k for k, line in enumerate(lines) if line.strip() == "[[camera]]"]
    if camera >= len(headers):
        raise ConfigError(f"has {len(headers)} [[camera]] tables, no camera {camera + 1}", file=str(path))
    start = headers[camera] + 1
    end = next((k for k in range(start, len(lines)) if lines[k].lstrip().startswith("[")), len(lines))
    pattern = re.compile(rf"^\s*{re.escape(key)}\s*=")
    new = f"{key} = {value_toml}\n"
    for k in range(start, end):
        if pattern.match(lines[k]):
            lines[k] = new
            break
    else:
        lines.insert(start, new)
    path.write_text("".join(lines))
