"""``gazefg calibrate-camera CONFIG --camera NAME --images GLOB``: intrinsics from chessboard views.

Runs ``cv2.calibrateCamera`` on the views, prints fx, fy, cx, cy, the distortion coefficients and the
RMS reprojection error, and with ``--write`` stores them as the camera's ``intrinsics`` in the config.
"""

from __future__ import annotations

import argparse
import glob
import math
import sys

HELP = "calibrate a camera's intrinsics from chessboard images (cv2.calibrateCamera)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("config", help="robot config (TOML)")
    parser.add_argument("--camera", required=True, help="camera name in the config")
    parser.add_argument("--images", required=True, help="glob of chessboard images, e.g. 'calib/left_*.png'")
    parser.add_argument("--board", default="9x6", help="inner corners per row x column (default 9x6)")
    parser.add_argument("--square-m", type=float, default=0.025, help="square size, m (default 0.025)")
    parser.add_argument("--write", action="store_true", help="store the intrinsics in the config file")


def run(args: argparse.Namespace) -> int:
    import cv2

    from ..errors import ConfigError
    from ..hw.calibration import calibrate_intrinsics, set_camera_key
    from ..hw.config import load_robot_config

    config = load_robot_config(args.config)
    names = [c.name for c in config.cameras]
    if args.camera not in names:
        raise ConfigError(f"no camera {args.camera!r}; the config has {', '.join(names)}", file=args.config)
    parts = args.board.lower().split("x")
    if len(parts) != 2 or not all(p.isdigit() and int(p) >= 3 for p in parts):
        raise ConfigError(f"must look like 9x6 (inner corners per row x column, each at least 3), got {args.board!r}",
                          key="--board")
    board = (int(parts[0]), int(parts[1]))
    if not (math.isfinite(args.square_m) and args.square_m > 0):
        raise ConfigError(f"must be a number > 0 (the side of a square, m), got {args.square_m:g}", key="--square-m")
    files = sorted(glob.glob(args.images))
    if not files:
        raise ConfigError(f"no files match {args.images!r}", key="--images")
    read = [(f, cv2.imread(f, cv2.IMREAD_GRAYSCALE)) for f in files]
    images = [image for _, image in read if image is not None]
    unread = [f for f, image in read if image is None]
    if not images:
        raise ConfigError(f"none of the {len(files)} files matching {args.images!r} reads as an image: "
                          + ", ".join(unread), key="--images")
    if unread:
        print(f"gazefg: warning: {len(unread)} of {len(files)} files do not read as images, left out: "
              + ", ".join(unread), file=sys.stderr)
    intrinsics, rms = calibrate_intrinsics(images, board, args.square_m)
    dist = ", ".join(f"{v:.6g}" for v in intrinsics["dist"])
    value = (f"{{ fx = {intrinsics['fx']:.3f}, fy = {intrinsics['fy']:.3f}, cx = {intrinsics['cx']:.3f}, "
             f"cy = {intrinsics['cy']:.3f}, dist = [{dist}], width = {intrinsics['width']}, "
             f"height = {intrinsics['height']} }}")
    print(f"{args.camera}: intrinsics = {value}\nRMS reprojection error {rms:.3f} px over {len(images)} images")
    if args.write:
        set_camera_key(args.config, names.index(args.camera), "intrinsics", value)
        print(f"written to {args.config}")
    return 0
