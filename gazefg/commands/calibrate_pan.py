"""``gazefg calibrate-pan CONFIG --marker X Y``: find each pan servo's zero offset by centring a marker.

Place one QR code upright at the robot-frame point (X, Y) — e.g. 2 m straight ahead — in view of all
cameras. Each pan turns until the code is on its camera's optical axis; the offsets are printed and,
with ``--write``, stored as ``pan_offset_deg`` in the config. Needs the cameras' intrinsics.
"""

from __future__ import annotations

import argparse
from contextlib import ExitStack
from dataclasses import replace

import numpy as np

HELP = "find each pan servo's zero offset by centring a marker ahead of the robot"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("config", help="robot config (TOML)")
    parser.add_argument("--marker", nargs=2, type=float, metavar=("X", "Y"), default=(2.0, 0.0),
                        help="where the marker stands in the robot frame, m (default: 2 0)")
    parser.add_argument("--write", action="store_true", help="store the offsets in the config file")


def run(args: argparse.Namespace) -> int:
    from ..errors import ConfigError
    from ..hw.calibration import calibrate_pans, qr_centre_column, set_camera_key
    from ..hw.config import load_robot_config
    from ..hw.setup import open_devices

    config = load_robot_config(args.config)
    missing = [c.name for c in config.cameras if c.intrinsics is None]
    if missing:
        raise ConfigError(f"cameras {', '.join(missing)} have no intrinsics; run gazefg calibrate-camera first",
                          file=args.config, key="camera.intrinsics")
    # Measure with zero offsets: the driver then reports raw shaft angles.
    raw = replace(config, cameras=tuple(replace(c, pan_offset_rad=0.0) for c in config.cameras))
    with ExitStack() as stack:
        cameras, pans, base = open_devices(raw, stack)
        base.stop()
        offsets = calibrate_pans(pans, cameras, qr_centre_column, [c.intrinsics["fx"] for c in config.cameras],
                                 [c.intrinsics["cx"] for c in config.cameras], [c.mount_m for c in config.cameras],
                                 args.marker)
    for k, (camera, offset) in enumerate(zip(config.cameras, np.rad2deg(offsets))):
        print(f"{camera.name} (servo {camera.servo_id}): pan_offset_deg = {offset:.3f}")
        if args.write:
            set_camera_key(args.config, k, "pan_offset_deg", f"{offset:.3f}")
    if args.write:
        print(f"written to {args.config}")
    return 0
