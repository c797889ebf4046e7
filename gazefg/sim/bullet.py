"""The pybullet world: the scenario rendered, observed through the robot's own perception pipeline.

A two-wheeled differential-drive robot (``gazefg/data/diffbot.urdf``) drives on a ground plane among
upright plates carrying markers (QR by default, ArUco as an option) and a few plain distractor
objects. Its three cameras sit on pan joints whose speed is limited, so a mode change takes time.
Each step the world renders the three cameras (pybullet's CPU TinyRenderer, no display), runs
:mod:`gazefg.perception` on the images — the same code the robot runs — and returns what it found.

What differs from the kinematic world, on purpose:

- Observations are what the detector decoded, not what the rig's cones contain. Both are recorded
  per step (:meth:`BulletWorld.step_info`), so a study can count where they disagree (occlusion,
  decode failures, range, viewing angle).
- The odometry returned by :meth:`BulletWorld.apply` comes from the wheel encoders, not from the
  commanded control (``odometry = "commanded"`` restores the kinematic world's choice). The
  executed wheel speeds carry noise whose (v, ω) covariance is the model's Q.
  The robot drives an arc, while the estimator's model moves forward then turns: the encoders' arc
  is turned into (v, ω) by the model's inverse (:func:`gazefg.models.control_between`), and what
  the model cannot reproduce — the arc's sideways offset, ``≈ v·dt·ω·dt/2``, 3 cm at 0.1 m/s and
  0.6 rad/s — is left to Q, as on the real robot. The estimator still predicts with Q as its process
  noise (``World.apply`` returns a control, not its uncertainty): its means follow the measured
  motion, its covariances grow as if the motion were unmeasured.
- The cameras are the rig's: their positions and angle of view come from it (``[rig].offsets_m``,
  ``[rig].fov_deg``), so the reward's cones and the rendered cameras are the same cameras.
- Bearings use each camera's *measured* pan angle, and an image taken while a camera still moves
  is flagged.

Landmark plates and distractors have no collision shape: the robot is told to drive to the
landmarks' positions and passes through them, as the paper's point landmarks allow. Each plate
faces the point the robot comes from (the previous landmark, the start for the first), since a
QR code cannot be decoded beyond ~50° off its normal.
"""

from __future__ import annotations

import tempfile
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass, replace
from importlib import resources
from itertools import combinations
from pathlib import Path

import cv2
import numpy as np

from ..belief import check_control_cov
from ..errors import ConfigError, GazefgError
from ..models import PAPER_CONTROL_COV, executed_control, to_robot_frame, wrap_angle
from ..perception import (
    Intrinsics,
    MarkerDetector,
    PanCamera,
    Perception,
    PerceptionResult,
    marker_pattern,
)
from ..rig import Rig
from ..scenario import Scenario
from ..schema import checked
from ..types import Control, Observation
from ..world import Truth, VisitRadius, VisitTracker, segment_distance
from ._pybullet import connect_direct, pybullet

__all__ = ["BulletWorld", "BulletFrame", "robot_rig", "DEFAULT_BEARING_SIGMA_DEG", "FLOORS"]

#: Per-camera bearing noise the estimator is told, deg: the pipeline's measured bearing error at
#: 640×480 (``bench/perception.py``, docs/bullet.md), rounded up to cover its tail.
DEFAULT_BEARING_SIGMA_DEG = 0.01

FLOORS = ("plain", "mesh", "none")
ODOMETRY = ("encoders", "commanded")

# The robot as the URDF builds it (m).
_WHEEL_RADIUS_M = 0.05
_TRACK_M = 0.26
_PAN_JOINTS = ("left_pan", "middle_pan", "right_pan")
_WHEEL_JOINTS = ("left_wheel_joint", "right_wheel_joint")
_WHEEL_TORQUE_NM = 0.5  # below what the tyres' grip takes: the wheels accelerate without slipping
_PAN_TORQUE_NM = 2.0
# A camera is "moving" when its pan is this far from the target or turns at least this fast.
_PAN_SETTLED_RAD = np.radians(0.2)
_PAN_STILL_RAD_S = np.radians(1.0)
_NEAR_M, _FAR_M = 0.05, 30.0
# Light from above and in front; a high ambient term keeps plates facing any way readable.
_LIGHT = dict(lightDirection=[1.0, 0.5, 2.0], lightColor=[1.0, 1.0, 1.0], lightAmbientCoeff=0.75,
              lightDiffuseCoeff=0.35, lightSpecularCoeff=0.0)
# The "mesh" floor is a grid of cells: TinyRenderer drops a triangle with a vertex behind the camera
# and scans each triangle's whole screen bounding box, so one big quad is both holed and slow.
_FLOOR_CELL_M = 0.5
_FLOOR_MARGIN_M = 6.0
_FLOOR_RGBA = (0.55, 0.55, 0.5, 1.0)
# A marker plate's dark frame around the quiet zone, in modules, and its grey level.
_FRAME_MODULES = 1
_FRAME_GREY = 51
_MAX_TEXTURE_PX = 4096  # a plate texture of 4096² px is ~50 MB as pybullet holds it
#: The "plain" floor's colour: what TinyRenderer draws the "mesh" floor as under _LIGHT.
_FLOOR_RGB = np.array([147, 147, 134], dtype=np.uint8)


@dataclass(frozen=True, eq=False)
class BulletFrame:
    """One observation's images and what perception made of them (kept for figures and inspection;
    not :class:`gazefg.hw.devices.Frame`, which is one camera's image).

    Attributes:
        images: one RGB image per camera, (H, W, 3) uint8, as the detector saw it (blur/noise applied).
        gaze_rad: the pan angle the mode asked of each camera, (C,), rad.
        pan_rad: measured pan angle of each camera, (C,), rad.
        moving: whether each camera was still panning when its image was taken, (C,).
        cone: which cameras' cones (the rig's model) contain each landmark, (N, C).
        result: the perception result (observations, detector reports, what was seen).
    """

    images: tuple[np.ndarray, ...]
    gaze_rad: np.ndarray
    pan_rad: np.ndarray
    moving: np.ndarray
    cone: np.ndarray
    result: PerceptionResult


def robot_rig(baseline_m: float = 0.15, fov_deg: float = 50.0, range_m: float = 2.5) -> Rig:
    """The paper's rig (:meth:`Rig.paper`: modes a–f, α, r_max, sensor noise) with its cameras
    mounted as on the pybullet robot: left, middle, right at robot-frame (0, +b), (0, 0), (0, −b), m.

    The same as a study config's ``[rig]`` with ``offsets_m = [[0, b], [0, 0], [0, -b]]``.
    """
    paper = Rig.paper(fov_deg, range_m)
    cameras = tuple(replace(c, offset_m=(0.0, baseline_m * (1 - i))) for i, c in enumerate(paper.cameras))
    return Rig(cameras, paper.modes, paper.stereo_cov, paper.bearing_var)


def _robot_urdf() -> ET.ElementTree:
    return ET.parse(resources.files("gazefg").joinpath("data/diffbot.urdf"))


def _check_cameras(rig: Rig) -> None:
    """A :class:`ConfigError` unless the rig's cameras can be the robot's: three, each with an angle of
    view below 180° (a pinhole image), at three distinct positions (stereo needs a baseline), and
    every mode within the pan joints' travel."""
    if len(rig.cameras) != len(_PAN_JOINTS):
        raise ConfigError(f"the bullet world's robot carries {len(_PAN_JOINTS)} cameras; the rig has "
                          f"{len(rig.cameras)} ([rig].offsets_m)")
    limits = {j.get("name"): j.find("limit") for j in _robot_urdf().getroot().iter("joint")}
    for mode, gaze in rig.modes.items():
        for c, joint, angle in zip(rig.cameras, _PAN_JOINTS, gaze):
            lower, upper = float(limits[joint].get("lower")), float(limits[joint].get("upper"))
            if not lower <= angle <= upper:
                raise ConfigError(f"camera {c.name!r} would pan to {np.degrees(angle):g}°, beyond its joint's "
                                  f"travel [{np.degrees(lower):.1f}°, {np.degrees(upper):.1f}°]",
                                  key=f"rig.gaze_deg.{mode}")
    if rig.continuous is not None:
        lower, upper = (float(limits[_PAN_JOINTS[0]].get(k)) for k in ("lower", "upper"))
        low, high = rig.continuous.limits_rad
        if low < lower - 1e-9 or high > upper + 1e-9:
            raise ConfigError(f"the pans turn within [{np.degrees(lower):.1f}°, {np.degrees(upper):.1f}°]; [rig] "
                              f"pan_limits_deg gives [{np.degrees(low):g}°, {np.degrees(high):g}°]",
                              key="rig.pan_limits_deg")
    for c in rig.cameras:
        if not c.fov_rad < np.pi:
            raise ConfigError(f"the bullet world renders pinhole images: camera {c.name!r} needs an angle of view "
                              f"below 180°, [rig].fov_deg gives {np.degrees(c.fov_rad):g}°")
    for a, b in combinations(rig.cameras, 2):
        if np.allclose(a.offset_m, b.offset_m):
            raise ConfigError(f"the bullet world's cameras need distinct positions (stereo needs a baseline), but "
                              f"[rig].offsets_m puts {a.name!r} and {b.name!r} both at {list(a.offset_m)} m; the "
                              f"robot's default is {robot_rig().camera_offsets.tolist()} (sim.bullet.robot_rig())")


def _finite(key: str, value, low: float, *, strict: bool = True) -> float:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and np.isfinite(value)
    if not ok or (value <= low if strict else value < low):
        raise ConfigError(f"must be a finite number {'>' if strict else '>='} {low:g}, got {value!r}", key=key)
    return float(value)


@checked
class BulletWorld:
    """The scenario in pybullet, seen through rendered cameras and the marker detector.

    Args:
        scenario: start pose, true landmark positions and their marker ids.
        rig: the cameras: the robot's are built from it — three (left, middle, right), each with its
            optical centre on its pan axis at the camera's ``offset_m`` (distinct positions: stereo
            needs a baseline) and its angle of view ``fov_rad`` (< 180°) — and it stays the reward's
            model (cones, modes), whose cone test is recorded beside what the detector found. In a
            study config: ``[rig].offsets_m`` and ``[rig].fov_deg`` (:func:`robot_rig` builds the
            paper's rig with the default 0.15 m baseline).
        control_cov: Q, covariance of the executed (v, ω) around the commanded one, (2, 2),
            (m/s)² and (rad/s)²; realised as noise on the two wheel speeds.
        dt: step length, s.
        resolution: image width and height, px.
        marker: ``"qr"`` or ``"aruco"``.
        marker_size_m: side of the code (without its quiet zone), m.
        marker_height_m: height of the marker's centre above the ground, m (the cameras' optical
            centres are at 0.40 m).
        texture_px: approximate side of each marker's texture, px (whole modules are kept).
        pan_rate_deg_s: the pan joints' top speed, deg/s.
        blur_sigma_px: Gaussian blur of each image (σ, px); 0 = none.
        noise_sigma: Gaussian pixel noise (σ, grey levels of 255); 0 = none.
        floor: how the ground looks: ``"plain"`` (uniform grey, painted into the pixels where the
            renderer drew nothing and the view ray points down — what a flat, evenly lit plane
            renders as, without its cost), ``"mesh"`` (the same plane as rendered geometry, at the
            cost of rendering it: docs/bullet.md) or ``"none"`` (invisible).
        distractors: number of plain boxes and cylinders placed off the path at each reset.
        bearing_sigma_deg: the bearing noise the observations declare to the estimator, deg.
        physics_hz: physics steps per second.
        encoder_ticks: wheel encoder resolution, ticks per revolution.
        odometry: what :meth:`apply` returns for the estimator to predict with: ``"encoders"`` (the
            wheel encoders' measurement of what was driven, as on the robot) or ``"commanded"`` (the
            commanded control, as in the kinematic world and the paper's simulation — the motion
            noise then goes unmeasured, which isolates what perception alone changes).
        visit_radius: a landmark is visited once the true robot is this close to it, m.

    Attributes:
        perception: the pipeline the images go through (cameras, detector, id → landmark map).
        camera_offsets: robot-frame positions of the cameras' optical centres, (3, 2), m.
        last_frame: the latest observation's images and results (``None`` before the first).
    """

    def __init__(
        self,
        scenario: Scenario,
        rig: Rig,
        *,
        control_cov: np.ndarray = PAPER_CONTROL_COV,
        dt: float = 1.0,
        resolution: tuple[int, int] = (640, 480),
        marker: str = "qr",
        marker_size_m: float = 0.30,
        marker_height_m: float = 0.40,
        texture_px: int = 256,
        pan_rate_deg_s: float = 60.0,
        blur_sigma_px: float = 0.0,
        noise_sigma: float = 0.0,
        floor: str = "plain",
        distractors: int = 4,
        bearing_sigma_deg: float = DEFAULT_BEARING_SIGMA_DEG,
        physics_hz: int = 240,
        encoder_ticks: int = 4096,
        odometry: str = "encoders",
        visit_radius: VisitRadius = 0.3,
    ):
        _check_cameras(rig)
        if (not isinstance(resolution, (list, tuple)) or len(resolution) != 2
                or not all(isinstance(r, int) and not isinstance(r, bool) and r >= 16 for r in resolution)):
            raise ConfigError(f"must be [width, height], two integers >= 16 px, got {resolution!r}", key="resolution")
        detector = MarkerDetector(marker, known_ids=scenario.marker_ids)  # checks the kind and every id
        if floor not in FLOORS:
            raise ConfigError(f"unknown floor {floor!r}; allowed: {', '.join(FLOORS)}", key="floor")
        if odometry not in ODOMETRY:
            raise ConfigError(f"unknown odometry {odometry!r}; allowed: {', '.join(ODOMETRY)}", key="odometry")
        for key, value, low in (("texture_px", texture_px, 8), ("physics_hz", physics_hz, 10),
                                ("encoder_ticks", encoder_ticks, 1), ("distractors", distractors, 0)):
            if not isinstance(value, int) or isinstance(value, bool) or value < low:
                raise ConfigError(f"must be an integer >= {low}, got {value!r}", key=key)
        if texture_px > _MAX_TEXTURE_PX:  # each plate's texture is held in memory, by OpenCV and pybullet
            raise ConfigError(f"must be <= {_MAX_TEXTURE_PX} px, got {texture_px}", key="texture_px")
        self.scenario = scenario
        self.rig = rig
        self.control_cov = check_control_cov(control_cov)
        self.dt = _finite("dt", dt, 0.0)
        self.substeps = int(round(self.dt * physics_hz))
        if self.substeps < 1 or abs(self.substeps - self.dt * physics_hz) > 1e-6:
            raise ConfigError(f"dt·physics_hz must be a whole number of physics steps, got {self.dt}·{physics_hz}",
                              key="physics_hz")
        self.resolution = (int(resolution[0]), int(resolution[1]))
        self.marker = marker
        self.marker_size_m = _finite("marker_size_m", marker_size_m, 0.0)
        self.marker_height_m = _finite("marker_height_m", marker_height_m, 0.0)
        half_plate = self._plate_half_m(marker_pattern(marker, scenario.marker_ids[0]))
        if self.marker_height_m <= half_plate:
            raise ConfigError(f"must exceed half the plate's side ({half_plate:.3f} m) so the plate clears the "
                              f"ground, got {marker_height_m!r}", key="marker_height_m")
        self.texture_px = texture_px
        self.pan_rate_rad_s = np.radians(_finite("pan_rate_deg_s", pan_rate_deg_s, 0.0))
        self.blur_sigma_px = _finite("blur_sigma_px", blur_sigma_px, 0.0, strict=False)
        self.noise_sigma = _finite("noise_sigma", noise_sigma, 0.0, strict=False)
        self.floor = floor
        self.n_distractors = distractors
        self.bearing_sigma_rad = np.radians(_finite("bearing_sigma_deg", bearing_sigma_deg, 0.0))
        self.physics_hz = physics_hz
        self.encoder_ticks = encoder_ticks
        self.odometry = odometry
        self.visit_radius = float(visit_radius)

        width, height = self.resolution
        # TinyRenderer's principal point sits at (W/2, H/2 − 1) in OpenCV's pixel convention (notes).
        self.perception = Perception(
            [PanCamera(Intrinsics.from_hfov(width, height, c.fov_rad, cx=width / 2.0, cy=height / 2.0 - 1.0), tuple(o))
             for c, o in zip(rig.cameras, rig.camera_offsets)],
            detector,
            scenario.marker_ids,
            self.bearing_sigma_rad,
        )
        self._rows = np.arange(height, dtype=np.float32)[:, None]  # v, px (the floor painter's)
        self._columns = np.arange(width, dtype=np.float32)  # u, px
        self._projections = tuple(
            pybullet.computeProjectionMatrixFOV(np.degrees(2.0 * np.arctan(np.tan(0.5 * c.fov_rad) * height / width)),
                                                width / height, _NEAR_M, _FAR_M)  # takes the vertical FOV
            for c in rig.cameras)

        self._files = tempfile.TemporaryDirectory(prefix="gazefg-bullet-")
        self._p = connect_direct()
        self._build_scene()
        self.last_frame: BulletFrame | None = None
        self.reset(0)

    @property
    def camera_offsets(self) -> np.ndarray:
        """Robot-frame positions of the cameras' optical centres, (3, 2), m: the rig's."""
        return self.rig.camera_offsets

    # --- the scene -------------------------------------------------------------------------------
    def _build_scene(self) -> None:
        p = self._p
        p.setGravity(0.0, 0.0, -9.81)
        p.setTimeStep(1.0 / self.physics_hz)
        points = np.vstack([self.scenario.start[:2], self.scenario.landmarks])
        self._course = (points.min(axis=0), points.max(axis=0))  # bounding box of start and landmarks, m
        ground = p.createMultiBody(0, p.createCollisionShape(pybullet.GEOM_PLANE), self._floor_visual(), [0, 0, 0])
        p.changeDynamics(ground, -1, lateralFriction=1.0)

        self._robot = self._load_robot()
        joints = {p.getJointInfo(self._robot, j)[1].decode(): j for j in range(p.getNumJoints(self._robot))}
        self._wheels = [joints[name] for name in _WHEEL_JOINTS]
        self._com_offset = np.array(p.getDynamicsInfo(self._robot, -1)[3])  # base link frame → centre of mass
        self._pans = [joints[name] for name in _PAN_JOINTS]
        for j, (mark, marker_id) in enumerate(zip(self.scenario.landmarks, self.scenario.marker_ids)):
            came_from = self.scenario.start[:2] if j == 0 else self.scenario.landmarks[j - 1]
            facing = came_from - mark
            yaw = float(np.arctan2(facing[1], facing[0])) if np.hypot(*facing) > 1e-9 else 0.0
            self._add_plate(mark, yaw, marker_id)
        self._distractor_ids: list[int] = []

    def _floor_visual(self) -> int:
        p = self._p
        if self.floor != "mesh":
            # A body without a visual shape is drawn from its collision shape: give it an invisible one.
            return p.createVisualShape(pybullet.GEOM_SPHERE, radius=1e-3, rgbaColor=[0, 0, 0, 0])
        lo, hi = self._course[0] - _FLOOR_MARGIN_M, self._course[1] + _FLOOR_MARGIN_M
        xs = np.arange(lo[0], hi[0] + _FLOOR_CELL_M, _FLOOR_CELL_M)
        ys = np.arange(lo[1], hi[1] + _FLOOR_CELL_M, _FLOOR_CELL_M)
        nx, ny = len(xs), len(ys)
        vertices = [[x, y, 0.0] for y in ys for x in xs]
        indices = []
        for iy in range(ny - 1):
            for ix in range(nx - 1):
                a = iy * nx + ix
                indices += [a, a + 1, a + nx + 1, a, a + nx + 1, a + nx]  # counter-clockwise from above
        return p.createVisualShape(pybullet.GEOM_MESH, vertices=vertices, indices=indices,
                                   normals=[[0.0, 0.0, 1.0]] * len(vertices), rgbaColor=list(_FLOOR_RGBA))

    def _load_robot(self) -> int:
        # The shipped URDF has the default 0.15 m baseline; put the pan joints where the rig has them.
        tree = _robot_urdf()
        for joint in tree.getroot().iter("joint"):
            name = joint.get("name")
            if name in _PAN_JOINTS:
                origin = joint.find("origin")
                z = origin.get("xyz").split()[2]
                x, y = self.camera_offsets[_PAN_JOINTS.index(name)]
                origin.set("xyz", f"{x:.6f} {y:.6f} {z}")
        path = Path(self._files.name) / "diffbot.urdf"
        tree.write(path)
        return self._p.loadURDF(str(path), [0.0, 0.0, _WHEEL_RADIUS_M], flags=pybullet.URDF_USE_INERTIA_FROM_FILE)

    def _plate_half_m(self, pattern) -> float:
        """Half the side of a marker's plate: the code, its quiet zone and a one-module dark frame, m."""
        return 0.5 * self.marker_size_m / pattern.code_modules * (pattern.modules.shape[0] + 2 * _FRAME_MODULES)

    def _add_plate(self, position: np.ndarray, yaw: float, marker_id: int) -> None:
        """A marker plate facing ``yaw`` on a post (visual only).

        The front is one textured quad — the code, its quiet zone and a dark frame, all in the texture
        — and the back another quad facing the other way. TinyRenderer culls faces turned away, so a
        plate costs one quad's pixels (a box behind the marker would be drawn, then hidden, too).
        """
        p = self._p
        pattern = marker_pattern(self.marker, marker_id)
        n = pattern.modules.shape[0] + 2 * _FRAME_MODULES
        px = max(1, round(self.texture_px / n))
        framed = np.pad(pattern.image(px), _FRAME_MODULES * px, constant_values=_FRAME_GREY)
        texture = Path(self._files.name) / f"marker_{marker_id}.png"
        if not cv2.imwrite(str(texture), cv2.cvtColor(framed, cv2.COLOR_GRAY2BGR)):
            raise GazefgError(f"could not write the texture of marker {marker_id} to {texture} (disk full?)")
        h = self._plate_half_m(pattern)
        z = self.marker_height_m
        quat = pybullet.getQuaternionFromEuler([0.0, 0.0, yaw])
        back = -np.array([np.cos(yaw), np.sin(yaw)])  # behind the face
        corners = [[0, -h, h], [0, h, h], [0, h, -h], [0, -h, -h]]
        # Seen from its front (+x), the triangles run counter-clockwise (else culled); uv (0, 1) is the
        # PNG's top-left, so the code is upright and not mirrored (notes).
        face = p.createVisualShape(pybullet.GEOM_MESH, vertices=corners, indices=[0, 3, 2, 0, 2, 1],
                                   uvs=[[0, 1], [1, 1], [1, 0], [0, 0]], normals=[[1, 0, 0]] * 4)
        body = p.createMultiBody(0, -1, face, [position[0], position[1], z], quat)
        p.changeVisualShape(body, -1, textureUniqueId=p.loadTexture(str(texture)))
        rear = p.createVisualShape(pybullet.GEOM_MESH, vertices=corners, indices=[0, 2, 3, 0, 1, 2],
                                   normals=[[-1, 0, 0]] * 4, rgbaColor=[0.2, 0.2, 0.22, 1.0])
        behind = position + back * 0.01
        p.createMultiBody(0, -1, rear, [behind[0], behind[1], z], quat)
        post_len = z - h
        post = p.createVisualShape(pybullet.GEOM_CYLINDER, radius=0.015, length=post_len,
                                   rgbaColor=[0.3, 0.3, 0.3, 1.0])
        foot = position + back * 0.03
        p.createMultiBody(0, -1, post, [foot[0], foot[1], post_len / 2])

    def _place_distractors(self, rng: np.random.Generator) -> None:
        """Plain boxes and cylinders within 1.5 m of the course, at least 0.6 m from the straight path
        through the landmarks (so from every landmark too): they may hide a landmark from some poses."""
        p = self._p
        for body in self._distractor_ids:
            p.removeBody(body)
        self._distractor_ids = []
        waypoints = np.vstack([self.scenario.start[:2], self.scenario.landmarks])
        lo, hi = self._course[0] - 1.5, self._course[1] + 1.5
        for _ in range(self.n_distractors):
            for _attempt in range(50):
                xy = rng.uniform(lo, hi)
                if segment_distance(xy, waypoints[:-1], waypoints[1:]).min() >= 0.6:
                    break
            else:
                continue  # a crowded course: leave this one out
            height = rng.uniform(0.3, 1.0)
            colour = [*rng.uniform(0.2, 0.9, 3), 1.0]
            if rng.random() < 0.5:
                half = rng.uniform(0.08, 0.25, 2)
                shape = p.createVisualShape(pybullet.GEOM_BOX, halfExtents=[*half, height / 2], rgbaColor=colour)
            else:
                shape = p.createVisualShape(pybullet.GEOM_CYLINDER, radius=rng.uniform(0.08, 0.2), length=height,
                                            rgbaColor=colour)
            yaw = rng.uniform(-np.pi, np.pi)
            self._distractor_ids.append(
                p.createMultiBody(0, -1, shape, [xy[0], xy[1], height / 2],
                                  pybullet.getQuaternionFromEuler([0, 0, yaw]))
            )

    # --- the World protocol ----------------------------------------------------------------------
    def reset(self, seed: int) -> None:
        # The motion stream is the kinematic world's: the same seed gives the same executed-control
        # draws in both worlds. Image noise and the distractor layout have streams of their own.
        motion, sensing, scene = np.random.SeedSequence([int(seed), 0]).spawn(3)
        self._motion_rng = np.random.default_rng(motion)
        self._sensing_rng = np.random.default_rng(sensing)
        self._place_distractors(np.random.default_rng(scene))
        self._t_physics_ms = 0.0
        self._visits = VisitTracker(self.scenario.landmarks, self.visit_radius)
        self.teleport(self.scenario.start, np.zeros(len(self._pans)))
        for _ in range(self.physics_hz // 10):  # let the contacts settle (0.1 s, wheels held)
            self._p.stepSimulation()
        self._ticks = self._encoder_ticks()
        self._visits.update(self._pose())

    def teleport(self, pose: np.ndarray, pan_rad: np.ndarray) -> None:
        """Put the robot at rest at world pose ``(x, y, θ)`` (m, rad) with its cameras at ``pan_rad``
        (C,), rad — for calibration and tests; it does not count as driving (no visits, no odometry)."""
        p = self._p
        x, y, heading = np.asarray(pose, dtype=float)
        orientation = pybullet.getQuaternionFromEuler([0.0, 0.0, heading])
        axes = np.array(pybullet.getMatrixFromQuaternion(orientation)).reshape(3, 3)
        p.resetBasePositionAndOrientation(self._robot, np.array([x, y, _WHEEL_RADIUS_M]) + axes @ self._com_offset,
                                          orientation)
        p.resetBaseVelocity(self._robot, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
        self._pan_target = self._gaze(pan_rad)
        for joint in range(p.getNumJoints(self._robot)):
            p.resetJointState(self._robot, joint, 0.0, 0.0)
        for joint, angle in zip(self._pans, self._pan_target):
            p.resetJointState(self._robot, joint, float(angle), 0.0)
        self._command_wheels(np.zeros(2))
        self._command_pans(self._pan_target)
        self._ticks = self._encoder_ticks()
        self._visits.jump(self._pose())
        self.last_frame = None
        self._info = self._stats(None, 0.0, 0.0)

    def render(self, pose: np.ndarray, pan_rad: np.ndarray) -> tuple[np.ndarray, ...]:
        """The cameras' images with the robot at world pose ``(x, y, θ)`` (m, rad) and the cameras
        panned to ``pan_rad`` (C,), rad — what a camera emulator or a calibration needs, without the
        detection :meth:`observe` adds.

        The robot is put there at rest (:meth:`teleport`: no visits, no odometry, ``last_frame``
        cleared) and stays there. Returns one RGB image per camera, rig order, each (H, W, 3) uint8,
        with the configured blur and pixel noise (drawn from the world's sensing stream).
        """
        self.teleport(pose, pan_rad)
        return self._images()

    def observe(self, gaze: np.ndarray) -> list[Observation]:
        """What the cameras, panned to ``gaze`` (C,) rad, see now (robot frame).

        In the loop :meth:`apply` has already sent the pans to ``gaze``; one still on its way (80°
        take longer than a step at 60°/s) is imaged where it is, measured and flagged as moving.
        Cameras that were sent elsewhere — the first step of an episode with a mode other than
        all-forward, or a caller's new gaze — are panned to ``gaze`` first: physics runs, the wheels
        keep their command, until the pans settle (as the robot waits for its servos).
        """
        gaze = self._gaze(gaze)
        if not np.allclose(wrap_angle(gaze - self._pan_target), 0.0):
            self._pan_to(gaze)
        tic = time.perf_counter()
        pan, moving = self._pan_state()
        images = self._images()
        t_render = time.perf_counter() - tic
        tic = time.perf_counter()
        result = self.perception.process(images, pan)
        t_perception = time.perf_counter() - tic
        cone = self.rig.visible(to_robot_frame(self.scenario.landmarks, self._pose()), gaze)
        self.last_frame = BulletFrame(images, gaze, pan, moving, cone, result)
        self._info = self._stats(self.last_frame, 1e3 * t_render, 1e3 * t_perception)
        return result.observations

    def apply(self, control: Control, gaze: np.ndarray) -> Control:
        v, omega = executed_control(control, self.control_cov, self._motion_rng.standard_normal(2))
        half_track = 0.5 * _TRACK_M
        self._command_wheels(np.array([v - omega * half_track, v + omega * half_track]) / _WHEEL_RADIUS_M)
        self._pan_target = self._gaze(gaze)
        self._command_pans(self._pan_target)
        tic = time.perf_counter()
        for _ in range(self.substeps):
            self._p.stepSimulation()
        self._t_physics_ms = 1e3 * (time.perf_counter() - tic)
        self._visits.update(self._pose())
        if self.odometry == "commanded":
            return control  # the encoders go unread
        ticks = self._encoder_ticks()
        counted = ticks - self._ticks
        self._ticks = ticks
        # A held wheel still creeps by a tick now and then; reporting that as motion would make the
        # estimator add a whole step of motion noise to a robot standing still.
        counted[np.abs(counted) <= 1] = 0
        rolled = counted * (2.0 * np.pi / self.encoder_ticks) * _WHEEL_RADIUS_M  # m per wheel (left, right)
        return _arc_control(rolled.mean(), (rolled[1] - rolled[0]) / _TRACK_M, self.dt)

    def truth(self) -> Truth:
        return Truth(self._pose(), self.scenario.landmarks.copy(), self._visits.visited.copy())

    def step_info(self) -> dict[str, float | int | str]:
        """Per-step statistics of the latest observation (all counts over cameras and landmarks):

        ``det_markers`` decoded known markers (camera × landmark), ``det_landmarks`` landmarks decoded
        by at least one camera, ``det_decode_failures`` codes located but not decoded,
        ``det_unknown`` unknown payloads, ``det_rejected`` mirrored/turned or duplicate markers,
        ``det_errors`` detector exceptions, ``det_unrefined`` markers whose corners could not be
        refined, ``stereo_rejected`` camera pairs that did not triangulate; ``cone_pairs`` and
        ``cone_landmarks`` the same as the rig's cones predict, ``cone_missed`` predicted but not
        decoded, ``cone_extra`` decoded outside the cones; ``pan_moving`` cameras still panning,
        ``pan_lag_deg`` the largest |measured − requested| pan; ``t_render_ms``, ``t_perception_ms``,
        ``t_physics_ms`` wall times of the three renders, of perception, and of the last drive.
        """
        return dict(self._info)

    def close(self) -> None:
        if self._p is not None:
            self._p.disconnect()
            self._p = None
        self._files.cleanup()

    # --- internals -------------------------------------------------------------------------------
    def _pose(self) -> np.ndarray:
        """The robot-frame origin's world pose (x, y, θ): pybullet reports the base's centre of mass."""
        position, orientation = self._p.getBasePositionAndOrientation(self._robot)
        axes = np.array(pybullet.getMatrixFromQuaternion(orientation)).reshape(3, 3)
        origin = np.asarray(position) - axes @ self._com_offset
        return np.array([origin[0], origin[1], pybullet.getEulerFromQuaternion(orientation)[2]])

    def _encoder_ticks(self) -> np.ndarray:
        angles = np.array([s[0] for s in self._p.getJointStates(self._robot, self._wheels)])
        return np.floor(angles * self.encoder_ticks / (2.0 * np.pi))

    def _gaze(self, pan_rad: np.ndarray) -> np.ndarray:
        """``pan_rad`` as one angle per camera, (C,), rad, or a :class:`ConfigError`."""
        gaze = np.array(pan_rad, dtype=float).reshape(-1)
        if gaze.shape != (len(self._pans),) or not np.all(np.isfinite(gaze)):
            raise ConfigError(f"needs {len(self._pans)} finite pan angles (rad), got {np.asarray(pan_rad).tolist()}",
                              key="gaze")
        return gaze

    def _command_wheels(self, wheel_rad_s: np.ndarray) -> None:
        self._p.setJointMotorControlArray(self._robot, self._wheels, pybullet.VELOCITY_CONTROL,
                                          targetVelocities=list(wheel_rad_s), forces=[_WHEEL_TORQUE_NM] * 2)

    def _command_pans(self, pan_rad: np.ndarray) -> None:
        for joint, target in zip(self._pans, pan_rad):
            self._p.setJointMotorControl2(self._robot, joint, pybullet.POSITION_CONTROL, targetPosition=float(target),
                                          maxVelocity=self.pan_rate_rad_s, force=_PAN_TORQUE_NM)

    def _pan_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Measured pan angle of each camera, (C,), rad, and whether it is still moving, (C,): off its
        target or turning."""
        states = self._p.getJointStates(self._robot, self._pans)
        pan = np.array([s[0] for s in states])
        moving = (np.abs(wrap_angle(pan - self._pan_target)) > _PAN_SETTLED_RAD) | (
            np.abs([s[1] for s in states]) > _PAN_STILL_RAD_S)
        return pan, moving

    def _pan_to(self, gaze: np.ndarray) -> None:
        """Send the pans to ``gaze`` and run the physics until they settle, for at most twice the time
        the pan rate needs (plus 0.1 s); the visits follow the robot if it drives meanwhile."""
        pan, _ = self._pan_state()
        self._pan_target = gaze
        self._command_pans(gaze)
        budget_s = 2.0 * float(np.max(np.abs(wrap_angle(gaze - pan)))) / self.pan_rate_rad_s + 0.1
        for _ in range(int(np.ceil(budget_s * self.physics_hz))):
            self._p.stepSimulation()
            if not self._pan_state()[1].any():
                break
        self._visits.update(self._pose())

    def _images(self) -> tuple[np.ndarray, ...]:
        """Every camera's image now, as configured (blur, noise): (H, W, 3) uint8 RGB each, rig order."""
        return tuple(self._degrade(self._render(c)) for c in range(len(self._pans)))

    def _render(self, camera: int) -> np.ndarray:
        """Camera ``camera``'s image (rig order) as rendered, (H, W, 3) uint8 RGB."""
        view, up = self._view(camera)
        rgba, depth = self._camera_image(camera, view)
        width, height = self.resolution
        rgb = np.ascontiguousarray(np.reshape(rgba, (height, width, 4))[:, :, :3])
        if self.floor == "plain":
            self._paint_floor(rgb, np.reshape(depth, (height, width)), up, self.perception.cameras[camera].intrinsics)
        return rgb

    def _view(self, camera: int) -> tuple[list[float], np.ndarray]:
        """Camera ``camera``'s view matrix now (pybullet's, 16 floats) and the world's z axis in the
        camera's frame (x forward, y left, z up), (3,)."""
        state = self._p.getLinkState(self._robot, self._pans[camera], computeForwardKinematics=True)
        eye, orientation = np.array(state[4]), state[5]
        axes = np.array(pybullet.getMatrixFromQuaternion(orientation)).reshape(3, 3)
        return pybullet.computeViewMatrix(eye, eye + axes[:, 0], axes[:, 2]), axes[2]  # look along x, z up

    def _camera_image(self, camera: int, view: list[float]):
        """The renderer's RGBA pixels and depth buffer for camera ``camera`` seen through ``view``."""
        width, height = self.resolution
        # shadow is passed every time: pybullet keeps the last value, and shadows cost ×7 (notes).
        _, _, rgba, depth, _ = self._p.getCameraImage(width, height, view, self._projections[camera], shadow=0,
                                                       renderer=pybullet.ER_TINY_RENDERER,
                                                       flags=pybullet.ER_NO_SEGMENTATION_MASK, **_LIGHT)
        return rgba, depth

    def _paint_floor(self, rgb: np.ndarray, depth: np.ndarray, up: np.ndarray, k: Intrinsics) -> None:
        """Floor colour where nothing was drawn (depth at the far plane) and the view ray heads down.

        The ray through pixel (u, v) is (fx, cx − u, cy − v) in the camera's frame (x forward, y left,
        z up); with ``up`` the world's z axis in that frame, it heads down below the row
        v*(u) = cy + (up_x·fx + up_y·(cx − u)) / up_z — the horizon (the cameras stay upright, up_z > 0).
        """
        columns_left = k.cx - self._columns  # cx − u, px
        horizon = k.cy + (up[0] * k.fx + up[1] * columns_left) / up[2]  # (W,), px
        first = int(np.clip(np.floor(horizon.min()) + 1, 0, rgb.shape[0]))
        below = (self._rows[first:] > horizon) & (depth[first:] >= 1.0)
        np.copyto(rgb[first:], _FLOOR_RGB, where=below[..., None])

    def _degrade(self, image: np.ndarray) -> np.ndarray:
        if self.blur_sigma_px > 0:
            image = cv2.GaussianBlur(image, (0, 0), self.blur_sigma_px)
        if self.noise_sigma > 0:
            noisy = image + self._sensing_rng.normal(0.0, self.noise_sigma, image.shape)
            image = np.clip(np.rint(noisy), 0, 255).astype(np.uint8)
        return image

    def _stats(self, frame: BulletFrame | None, t_render_ms: float, t_perception_ms: float) -> dict[str, float | int]:
        if frame is None:
            n, c = self.scenario.n_landmarks, len(self._pans)
            seen = cone = np.zeros((n, c), dtype=bool)
            reports, rejected, moving, lag = (), 0, np.zeros(c, bool), 0.0
        else:
            seen, cone, reports = frame.result.seen, frame.cone, frame.result.reports
            rejected, moving = frame.result.stereo_rejected, frame.moving
            lag = float(np.degrees(np.max(np.abs(wrap_angle(frame.pan_rad - frame.gaze_rad)))))
        return {
            "det_markers": int(seen.sum()),
            "det_landmarks": int(seen.any(axis=1).sum()),
            "det_decode_failures": sum(r.decode_failures for r in reports),
            "det_unknown": sum(len(r.unknown) for r in reports),
            "det_rejected": sum(r.rejected for r in reports),
            "det_errors": sum(len(r.errors) for r in reports),
            "det_unrefined": sum(not d.refined for r in reports for d in r.detections),
            "stereo_rejected": int(rejected),
            "cone_pairs": int(cone.sum()),
            "cone_landmarks": int(cone.any(axis=1).sum()),
            "cone_missed": int((cone & ~seen).sum()),
            "cone_extra": int((seen & ~cone).sum()),
            "pan_moving": int(moving.sum()),
            "pan_lag_deg": round(lag, 3),
            "t_render_ms": round(t_render_ms, 2),
            "t_perception_ms": round(t_perception_ms, 2),
            "t_physics_ms": round(self._t_physics_ms, 2),
        }


def _arc_control(length_m: float, turn_rad: float, dt: float) -> Control:
    """The motion model's (v, ω) for a differential drive's step of ``dt``: rolling ``length_m`` (the
    wheels' mean) while turning by ``turn_rad`` at a constant rate drives an arc of radius
    ``length_m/turn_rad``, which ends at x = s·sin φ/φ, y = s·(1 − cos φ)/φ in its start frame.

    This is ``control_between(np.zeros(3), (x, y, φ), dt)`` (:func:`gazefg.models.control_between`,
    the model's inverse), written out: the model moves only along its start heading, so v·dt is the
    forward x and the sideways y, which it cannot reproduce, is left to Q; ω·dt is the wrapped turn.
    """
    forward = length_m * np.sinc(turn_rad / np.pi)  # np.sinc(x) = sin(πx)/(πx)
    return Control(forward / dt, float(wrap_angle(turn_rad)) / dt)
