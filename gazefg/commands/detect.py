"""``gazefg detect IMAGE...``: the markers in camera images, with their bearings — to check a camera.

The bearing is the horizontal direction to the marker's centre, counter-clockwise positive (left of
the optical axis is positive), plus the camera's pan angle when ``--pan-deg`` gives it, wrapped to
[−180°, 180°) (:meth:`PanCamera.bearing <gazefg.perception.geometry.PanCamera.bearing>`).
"""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = "detect and decode markers in images and print their ids and bearings"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("images", nargs="+", metavar="IMAGE", help="image files (PNG, JPEG, …)")
    parser.add_argument("--marker", default="qr", help="marker kind: qr (default) or aruco")
    parser.add_argument("--hfov-deg", type=float, default=50.0, help="horizontal angle of view (default 50)")
    parser.add_argument("--pan-deg", type=float, default=0.0, help="the camera's pan angle, added to bearings")
    parser.add_argument("--cx", type=float, help="principal point column, px (default: the image centre, "
                                                  "(W − 1)/2; pybullet's TinyRenderer images: W/2)")
    parser.add_argument("--ids", help="comma-separated marker ids to accept (default: any)")


def _ids(text: str | None) -> list[int] | None:
    from ..errors import ConfigError

    if text is None:
        return None
    try:
        return [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise ConfigError(f"must be comma-separated integers, got {text!r}", key="--ids") from None


def run(args: argparse.Namespace) -> int:
    import cv2
    import numpy as np

    from ..errors import ConfigError
    from ..perception.detect import MarkerDetector, quad_side
    from ..perception.geometry import Intrinsics, PanCamera
    from ..perception.markers import check_marker_ids

    for option, value, ok, what in (("--hfov-deg", args.hfov_deg, 0.0 < args.hfov_deg < 180.0, "in (0, 180), degrees"),
                                    ("--pan-deg", args.pan_deg, np.isfinite(args.pan_deg), "a finite angle, degrees"),
                                    ("--cx", args.cx, args.cx is None or np.isfinite(args.cx), "a finite column, px")):
        if not ok:
            raise ConfigError(f"must be {what}, got {value}", key=option)
    ids = _ids(args.ids)
    check_marker_ids(args.marker, ids or (), key="--marker", ids_key="--ids")
    detector = MarkerDetector(args.marker, known_ids=ids)
    pan_rad = np.radians(args.pan_deg)
    for name in args.images:
        if not Path(name).is_file():
            raise ConfigError("image file not found", file=name)
        bgr = cv2.imread(name, cv2.IMREAD_COLOR)
        if bgr is None:
            raise ConfigError("not an image OpenCV can read", file=name)
        height, width = bgr.shape[:2]
        camera = PanCamera(Intrinsics.from_hfov(width, height, np.radians(args.hfov_deg), cx=args.cx), (0.0, 0.0))
        report = detector.detect(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
        print(f"{name}: {width}×{height}, {len(report.detections)} marker(s); {report.decode_failures} not decoded, "
              f"{len(report.unknown)} unknown, {report.rejected} rejected"
              + (f", detector error: {'; '.join(report.errors)}" if report.errors else ""))
        if report.detections:
            print(f"  {'id':>5} {'u [px]':>9} {'v [px]':>9} {'bearing [deg]':>14} {'size [px]':>10}  refined")
        for det in sorted(report.detections, key=lambda d: d.marker_id):
            u, v = det.centre
            bearing_deg = np.degrees(camera.bearing(u, pan_rad))
            size = quad_side(det.corners)
            print(f"  {det.marker_id:>5} {u:>9.2f} {v:>9.2f} {bearing_deg:>14.3f} {size:>10.1f}  "
                  f"{'yes' if det.refined else 'no'}")
        for payload in report.unknown:
            print(f"  unknown payload {payload!r}")
    return 0
