"""The pybullet world: rendered markers decoded and measured against ground truth, the drive, the pans.

Accuracy tests run at the default 640×480 on clean images; episodes run at 320×240 to keep the suite
fast. Poses are put with ``BulletWorld.teleport`` (robot at rest), so each check sees a known geometry.
"""

from dataclasses import replace

import cv2
import numpy as np
import pytest

from gazefg import Control
from gazefg.errors import ConfigError
from gazefg.estimators import make_estimator
from gazefg.loop import run_episode
from gazefg.models import bearing, control_between, to_robot_frame, wrap_angle
from gazefg.navigation import Navigator
from gazefg.perception import MarkerDetector
from gazefg.policy import make_policy
from gazefg.rig import Rig
from gazefg.scenario import scenario_from_dict
from gazefg.sim.bullet import BulletWorld, robot_rig

Q = np.diag([0.01, 0.01])

#: two landmarks whose markers carry ids other than their positions: the id → landmark map is tested
TWO = scenario_from_dict({
    "name": "two", "start": {"x": 0.0, "y": 0.0},
    "landmark": [
        {"true": [2.0, 0.0], "prior_mean": [2.0, 0.0], "prior_var": 0.25, "marker_id": 23},
        {"true": [2.0, 2.5], "prior_mean": [2.0, 2.5], "prior_var": 0.25, "marker_id": 5},
    ],
})


@pytest.fixture
def rig() -> Rig:
    """The paper's rig on the robot's cameras (0.15 m baseline): the world builds its cameras from it."""
    return robot_rig()


@pytest.fixture(scope="module")
def world640():
    world = BulletWorld(TWO, robot_rig(), control_cov=Q, distractors=0)
    yield world
    world.close()


def robot_frame(world, landmark: int) -> np.ndarray:
    truth = world.truth()
    return to_robot_frame(truth.landmarks[landmark], truth.pose)


def looking_at(target: np.ndarray, range_m: float, off_normal_deg: float, normal_deg: float, pan_deg: float,
               off_axis_deg: float) -> np.ndarray:
    """A robot pose ``range_m`` from ``target`` on a line ``off_normal_deg`` off the plate's normal
    (world direction ``normal_deg``), heading so the target sits ``off_axis_deg`` off cameras panned
    by ``pan_deg``."""
    at = np.radians(normal_deg + off_normal_deg)
    position = np.asarray(target) + range_m * np.array([np.cos(at), np.sin(at)])
    to_target = bearing(target, position)
    return np.array([*position, float(wrap_angle(to_target - np.radians(pan_deg + off_axis_deg)))])


# (landmark, range m, off the plate's normal °, pan °, off the optical axis °)
POSES = [
    (0, 2.0, 0.0, 0.0, 0.0),
    (0, 2.0, 25.0, 0.0, 8.0),
    (0, 2.0, -30.0, 40.0, -10.0),
    (0, 1.5, 10.0, -40.0, 5.0),
    (0, 2.5, -15.0, 0.0, -5.0),
    (1, 2.0, 20.0, 40.0, 3.0),
]


@pytest.mark.parametrize("landmark, range_m, off_normal, pan, off_axis", POSES)
def test_rendered_marker_is_decoded_and_measured_accurately(world640, landmark, range_m, off_normal, pan, off_axis):
    """The right landmark from its marker id; bearing error < 0.2°; stereo range error < 3 cm at 2 m."""
    # plate 0 faces the start (−x); plate 1 faces landmark 0 (−y)
    normal = (180.0, -90.0)[landmark]
    pose = looking_at(TWO.landmarks[landmark], range_m, off_normal, normal, pan, off_axis)
    pans = np.radians([pan] * 3)
    world640.teleport(pose, pans)
    observations = world640.observe(pans)
    result = world640.last_frame.result
    assert result.seen[landmark].all() and not result.seen[1 - landmark].any()
    assert {o.landmark for o in observations} == {landmark}
    truth = robot_frame(world640, landmark)
    offsets = world640.camera_offsets
    true_bearings = bearing(truth, offsets)
    error_deg = np.degrees(np.abs(wrap_angle(result.bearings[landmark] - true_bearings)))
    assert error_deg.max() < 0.2, error_deg
    stereo = [o for o in observations if o.kind == "stereo"]
    assert sorted(o.cameras for o in stereo) == [(0, 1), (0, 2), (1, 2)]
    for obs in stereo:
        mid = offsets[list(obs.cameras)].mean(axis=0)
        range_error = abs(np.linalg.norm(obs.value - mid) - np.linalg.norm(truth - mid))
        assert range_error < 0.03 * (range_m / 2.0) ** 2, (obs.cameras, range_error)  # 3 cm at 2 m, ∝ r²


def test_one_camera_gives_a_bearing_from_its_own_origin(world640):
    """Only the left camera, panned to 40°, sees the plate: one bearing, measured from (0, +b)."""
    pans = np.radians([40.0, 0.0, -40.0])
    pose = looking_at(TWO.landmarks[0], 2.0, 0.0, 180.0, 40.0, 0.0)
    world640.teleport(pose, pans)
    observations = world640.observe(pans)
    assert [(o.kind, o.cameras) for o in observations] == [("bearing", (0,))]
    obs = observations[0]
    np.testing.assert_allclose(obs.origin, [0.0, 0.15])
    truth = robot_frame(world640, 0)
    assert abs(np.degrees(wrap_angle(obs.value[0] - bearing(truth, (0.0, 0.15))))) < 0.2
    info = world640.step_info()
    assert info["det_markers"] == 1 and info["cone_pairs"] >= 1


def test_mirrored_texture_in_a_rendered_image_is_rejected(world640):
    """A mirror image of the scene (what a mirrored texture looks like) decodes in OpenCV and is rejected."""
    pans = np.zeros(3)
    world640.teleport(looking_at(TWO.landmarks[0], 2.0, 10.0, 180.0, 0.0, 0.0), pans)
    world640.observe(pans)
    image = world640.last_frame.images[1]
    assert [d.marker_id for d in MarkerDetector("qr").detect(image).detections] == [23]
    mirrored = cv2.flip(image, 1)
    assert [d.marker_id for d in MarkerDetector("qr", max_tilt_deg=None).detect(mirrored).detections] == [23]
    report = MarkerDetector("qr").detect(mirrored)
    assert report.detections == () and report.rejected == 1


def test_mirrored_aruco_texture_is_not_decoded():
    world = BulletWorld(TWO, robot_rig(), marker="aruco", resolution=[320, 240], distractors=0)
    try:
        world.observe(np.zeros(3))
        image = world.last_frame.images[1]
        assert [d.marker_id for d in MarkerDetector("aruco").detect(image).detections] == [23]
        report = MarkerDetector("aruco", max_tilt_deg=None).detect(cv2.flip(image, 1))
        assert all(d.marker_id != 23 for d in report.detections)
    finally:
        world.close()


def test_a_teleport_is_not_a_drive_past_the_landmarks(world640):
    """Putting the robot beyond landmark 1 (2, 0) must not count the jump as passing it."""
    world640.reset(0)
    world640.teleport(np.array([4.0, 0.0, 0.0]), np.zeros(3))
    world640.apply(Control(0.0, 0.0), np.zeros(3))
    assert not world640.truth().visited.any()
    world640.teleport(np.array([2.1, 0.0, 0.0]), np.zeros(3))  # within the 0.3 m radius: a visit
    world640.apply(Control(0.0, 0.0), np.zeros(3))
    assert world640.truth().visited.tolist() == [True, False]


def test_a_marker_id_not_in_the_scenario_gives_no_observation():
    """A plate carrying id 99 beside landmark 1 (id 23): the world's detector counts it unknown; a
    detector that accepts any id decodes it, and the world's id → landmark map drops it."""
    world = BulletWorld(TWO, robot_rig(), distractors=0)
    try:
        world._add_plate(np.array([2.0, 0.6]), np.pi, 99)  # facing the robot, 17° left of landmark 1
        pans = np.zeros(3)
        world.teleport(np.array([0.0, 0.0, 0.0]), pans)
        observations = world.observe(pans)
        assert world.step_info()["det_unknown"] == 3 and world.step_info()["det_markers"] == 3
        assert [r.unknown for r in world.last_frame.result.reports] == [("99",)] * 3
        assert {o.landmark for o in observations} == {0}
        world.perception.detector = MarkerDetector("qr")  # any id
        observations = world.observe(pans)
        result = world.last_frame.result
        assert all(sorted(d.marker_id for d in r.detections) == [23, 99] for r in result.reports)
        assert result.seen.tolist() == [[True] * 3, [False] * 3]
        assert {o.landmark for o in observations} == {0} and len(observations) == 3
    finally:
        world.close()


def test_pans_are_rate_limited_and_bearings_use_the_measured_angle():
    """Mode e → d at 60°/s: the middle camera needs 80° and is caught at +20° after 1 s, flagged as
    moving; a marker it sees there is measured with the angle it is really at."""
    scenario = scenario_from_dict({"name": "pan", "landmark": [
        {"true": [2.0 * np.cos(np.radians(20.0)), 2.0 * np.sin(np.radians(20.0))], "prior_mean": [1.9, 0.7],
         "prior_var": 0.25}]})
    rig = robot_rig()
    world = BulletWorld(scenario, rig, control_cov=Q, distractors=0, pan_rate_deg_s=60.0)
    try:
        world.teleport(world.truth().pose, rig.gaze("e"))
        world.apply(Control(0.0, 0.0), rig.gaze("d"))
        world.observe(rig.gaze("d"))
        frame, info = world.last_frame, world.step_info()
        np.testing.assert_allclose(np.degrees(frame.pan_rad), [40.0, 20.0, 0.0], atol=0.5)
        assert frame.moving.tolist() == [False, True, False]
        assert info["pan_moving"] == 1 and info["pan_lag_deg"] == pytest.approx(20.0, abs=0.5)
        assert frame.result.seen[0, 1]
        truth = to_robot_frame(scenario.landmarks[0], world.truth().pose)
        assert abs(np.degrees(wrap_angle(frame.result.bearings[0, 1] - bearing(truth)))) < 0.2
        world.apply(Control(0.0, 0.0), rig.gaze("d"))
        world.observe(rig.gaze("d"))
        assert world.step_info()["pan_moving"] == 0
        np.testing.assert_allclose(np.degrees(world.last_frame.pan_rad), [40.0, 40.0, 0.0], atol=0.2)
    finally:
        world.close()


def test_the_first_observation_pans_the_cameras_to_the_gaze_asked_for():
    """After a reset the cameras face forward; observing first with mode f pans them there (the robot
    waits, at rest), so the left camera, at +40°, sees the landmark in front of it — as its cone says."""
    rig = robot_rig()
    ahead_left = np.array([0.0, 0.15]) + 1.5 * np.array([np.cos(np.radians(40.0)), np.sin(np.radians(40.0))])
    scenario = scenario_from_dict({"name": "left", "landmark": [
        {"true": ahead_left.tolist(), "prior_mean": ahead_left.tolist(), "prior_var": 0.25}]})
    world = BulletWorld(scenario, rig, resolution=[320, 240], distractors=0)
    try:
        world.reset(0)
        start = world.truth().pose
        observations = world.observe(rig.gaze("f"))
        frame, info = world.last_frame, world.step_info()
        np.testing.assert_allclose(frame.pan_rad, rig.gaze("f"), atol=np.radians(0.2))
        assert not frame.moving.any() and info["pan_moving"] == 0
        assert frame.result.seen[0].tolist() == frame.cone[0].tolist() == [True, False, False]
        assert [(o.kind, o.cameras) for o in observations] == [("bearing", (0,))]
        np.testing.assert_allclose(world.truth().pose, start, atol=1e-3)
    finally:
        world.close()


def test_render_is_what_observe_sees_without_the_detection():
    world = BulletWorld(TWO, robot_rig(), resolution=[320, 240], distractors=0)
    try:
        pans = np.radians([10.0, 0.0, -5.0])
        pose = looking_at(TWO.landmarks[0], 1.2, 10.0, 180.0, 0.0, 0.0)
        images = world.render(pose, pans)
        assert len(images) == 3 and all(i.shape == (240, 320, 3) and i.dtype == np.uint8 for i in images)
        assert world.last_frame is None  # nothing was detected
        np.testing.assert_allclose(world.truth().pose, pose, atol=1e-9)
        world.observe(pans)  # the cameras are there already: the same images, now through perception
        for rendered, observed in zip(images, world.last_frame.images):
            np.testing.assert_array_equal(rendered, observed)
        assert world.last_frame.result.seen[0].all()
        assert not np.array_equal(world.render(pose, np.zeros(3))[0], images[0])
    finally:
        world.close()


def test_wheel_odometry_matches_the_true_motion_and_the_noise_is_Q():
    world = BulletWorld(TWO, robot_rig(), control_cov=Q, resolution=[64, 48], distractors=0)
    try:
        rng = np.random.default_rng(3)
        rows = []
        for seed in range(3):
            world.reset(seed)
            for _ in range(12):
                u = Control(float(rng.uniform(0.2, 0.3)), float(rng.uniform(-0.4, 0.4)))
                before = world.truth().pose
                odometry = world.apply(u, np.zeros(3))
                # the motion model's view of the true step: along the start heading, and the turn
                rows.append((*u, *odometry, *control_between(before, world.truth().pose, world.dt)))
        v, w, v_odo, w_odo, ds, dth = np.array(rows).T
        # odometry measures what was driven, as the motion model's (v, ω) (models.control_between):
        # within 1 mm and 0.1° per step (measured: 0.2 mm, 0.01°; the arc's length instead of its
        # forward component would be 3 mm off), far inside Q (0.1 m/s, 5.7°/s)
        assert np.sqrt(np.mean((v_odo - ds) ** 2)) < 0.001
        assert np.sqrt(np.mean((w_odo - dth) ** 2)) < np.radians(0.1)
        # what was driven differs from the command by noise of Q's size (36 draws: ±40 % on σ)
        sigma_v, sigma_w = np.sqrt(np.diag(Q))
        assert 0.6 * sigma_v < np.std(ds - v) < 1.4 * sigma_v
        assert 0.6 * sigma_w < np.std(dth - w) < 1.4 * sigma_w
        # stopping takes a moment; then a robot standing still reports no motion at all (whole
        # encoder ticks), so the estimator adds no motion noise
        braking = world.apply(Control(0.0, 0.0), np.zeros(3))
        assert abs(braking.v) < 0.01 and abs(braking.omega) < 0.05
        for _ in range(2):
            assert world.apply(Control(0.0, 0.0), np.zeros(3)) == Control(0.0, 0.0)
    finally:
        world.close()


def test_without_noise_the_robot_drives_the_commanded_control():
    world = BulletWorld(TWO, robot_rig(), control_cov=np.zeros((2, 2)), resolution=[64, 48], distractors=0)
    try:
        for u in (Control(0.1, 0.0), Control(0.1, 0.5), Control(0.2, -0.3)):
            before = world.truth().pose
            odometry = world.apply(u, np.zeros(3))
            ds, dth = control_between(before, world.truth().pose, world.dt)
            assert ds == pytest.approx(u.v, abs=0.01) and dth == pytest.approx(u.omega, abs=np.radians(1.5))
            assert odometry.v == pytest.approx(u.v, abs=0.01) and odometry.omega == pytest.approx(u.omega, abs=0.02)
    finally:
        world.close()


def test_commanded_odometry_hands_back_the_command():
    world = BulletWorld(TWO, robot_rig(), control_cov=Q, resolution=[64, 48], distractors=0, odometry="commanded")
    try:
        u = Control(0.2, 0.3)
        before = world.truth().pose
        assert world.apply(u, np.zeros(3)) == u
        driven = control_between(before, world.truth().pose, world.dt)
        assert driven != pytest.approx((0.2, 0.3), abs=1e-3)  # noise was driven
    finally:
        world.close()


def episode(world, scenario, policy: str, steps: int, seed: int, rig: Rig):
    means, covs = scenario.robot_frame_prior()
    belief = make_estimator("ekf", means, covs, control_cov=Q)
    return run_episode(world, belief, make_policy(policy, rig), Navigator(scenario.n_landmarks), rig, steps, seed)


def test_a_short_active_episode_visits_the_first_landmark(paper_config, rig):
    scenario = paper_config.scenario("prior-off")
    world = BulletWorld(scenario, rig, control_cov=Q, resolution=[320, 240])
    try:
        records = episode(world, scenario, "active", 40, seed=1, rig=rig)
    finally:
        world.close()
    assert records[-1].visited[0]
    seen = [r for r in records if 0 in r.seen]
    assert seen, "landmark 1 was never decoded"
    last = seen[-1]
    # the belief right after its last sighting sits on the truth (the detector's points are good)
    assert np.linalg.norm(last.means[0] - last.true_landmarks_robot[0]) < 0.05
    assert all(r.info["det_errors"] == 0 for r in records)
    assert sum(r.info["det_markers"] for r in records) > 0
    assert len({tuple(r.info) for r in records}) == 1  # the same columns every step (one CSV table)


def test_a_detector_exception_does_not_end_the_run(monkeypatch, rig):
    """OpenCV throws inside the detector on two steps: those steps see nothing, the run goes on."""
    near = scenario_from_dict({"name": "near", "landmark": [
        {"true": [1.2, 0.0], "prior_mean": [1.2, 0.1], "prior_var": 0.25}]})  # decodable at 320 px
    world = BulletWorld(near, rig, control_cov=Q, resolution=[320, 240], distractors=0)
    detector = world.perception.detector
    real_find = detector._find
    calls = {"n": 0}

    def sometimes_failing(gray):
        calls["n"] += 1
        if 4 <= calls["n"] <= 9:  # the three images of steps 1 and 2
            gray = gray[:0]  # OpenCV's QR detector then throws a genuine cv2.error (an assertion)
        return real_find(gray)

    monkeypatch.setattr(detector, "_find", sometimes_failing)
    try:
        records = episode(world, near, "fixed", 4, seed=0, rig=rig)
    finally:
        world.close()
    assert len(records) == 4
    errors = [r.info["det_errors"] for r in records]
    assert errors == [0, 3, 3, 0]
    assert records[1].n_obs == records[2].n_obs == 0
    assert records[0].n_obs > 0 and records[3].n_obs > 0


def test_plain_floor_paints_what_the_rendered_floor_shows():
    """The painted floor matches the rendered mesh floor pixel for pixel, where the mesh reaches."""
    images = {}
    for floor in ("plain", "mesh"):
        world = BulletWorld(TWO, robot_rig(), resolution=[320, 240], floor=floor, distractors=0)
        try:
            world.teleport(np.array([0.3, -0.4, 0.3]), np.zeros(3))
            world.observe(np.zeros(3))
            images[floor] = world.last_frame.images[1].astype(int)
        finally:
            world.close()
    near = slice(240 // 2 + 30, None)  # below the horizon, nearer than where the finite mesh ends
    same = np.abs(images["plain"][near] - images["mesh"][near]).max(axis=2) <= 3
    assert same.mean() > 0.99
    assert (images["plain"][-1] != 255).all()  # the floor is there (the sky is white)


def test_bad_parameters_are_config_errors(rig):
    cases = [
        (dict(resolution=[640]), "resolution"),
        (dict(resolution=[640, 4]), "resolution"),
        (dict(marker="april"), "marker"),
        (dict(floor="grass"), "floor"),
        (dict(marker_size_m=-0.1), "marker_size_m"),
        (dict(marker_height_m=0.1), "marker_height_m"),
        (dict(pan_rate_deg_s=0.0), "pan_rate_deg_s"),
        (dict(physics_hz=5), "physics_hz"),
        (dict(distractors=1.5), "distractors"),
        (dict(odometry="gps"), "odometry"),
        (dict(texture_px=4), "texture_px"),
        (dict(texture_px=10**6), r"texture_px: must be <= 4096 px"),  # not a MemoryError from OpenCV
    ]
    for params, key in cases:
        with pytest.raises(ConfigError, match=key):
            BulletWorld(TWO, rig, **params)
    with pytest.raises(ConfigError, match="DICT_4X4_50"):
        BulletWorld(scenario_from_dict({"name": "big", "landmark": [
            {"true": [1.0, 0.0], "prior_mean": [1.0, 0.0], "prior_var": 0.1, "marker_id": 60}]}), rig, marker="aruco")
    two_cameras = Rig(rig.cameras[:2], {"a": (0.0, 0.0)})
    with pytest.raises(ConfigError, match="carries 3 cameras"):
        BulletWorld(TWO, two_cameras)
    # the paper's rig has its cameras at the origin: no baseline for stereo
    with pytest.raises(ConfigError, match=r"\[rig\]\.offsets_m puts 'left' and 'middle' both at \[0.0, 0.0\] m"):
        BulletWorld(TWO, Rig.paper())
    with pytest.raises(ConfigError, match=r"\[rig\]\.fov_deg gives 200°"):
        BulletWorld(TWO, robot_rig(fov_deg=200.0))
    # a mode beyond the pan joints' ±100° would leave the cameras short of the gaze the reward assumes
    wide = Rig(rig.cameras, {**rig.modes, "w": (np.radians(150.0), 0.0, np.radians(-150.0))})
    with pytest.raises(ConfigError, match=r"rig.gaze_deg.w: camera 'left' would pan to 150°, beyond its joint's "
                                          r"travel \[-100.3°, 100.3°\]"):
        BulletWorld(TWO, wide)


def test_the_cameras_are_where_the_rig_puts_them_with_its_angle_of_view():
    """A rig with another baseline, a forward offset and 60° cameras: every bearing and stereo point
    matches the geometry of *that* rig (from the default cameras the bearings would be 1–3° off)."""
    paper = Rig.paper(fov_deg=60.0)
    offsets = [(0.05, 0.10), (0.0, 0.0), (0.05, -0.10)]
    rig = Rig(tuple(replace(c, offset_m=o) for c, o in zip(paper.cameras, offsets)), paper.modes)
    world = BulletWorld(TWO, rig, distractors=0)
    try:
        np.testing.assert_array_equal(world.camera_offsets, offsets)
        assert world.perception.cameras[0].intrinsics.fx == pytest.approx(320.0 / np.tan(np.radians(30.0)))
        pans = np.radians([-25.0, -12.0, 0.0])
        pose = np.array([0.8, 0.3, 0.0])  # the plate 1.2 m ahead, 0.3 m to the right: ~14° off axis
        world.teleport(pose, pans)
        observations = world.observe(pans)
        result = world.last_frame.result
        assert result.seen[0].all()
        truth = robot_frame(world, 0)
        true_bearings = bearing(truth, world.camera_offsets)
        assert np.degrees(np.abs(wrap_angle(result.bearings[0] - true_bearings))).max() < 0.1
        stereo = [o for o in observations if o.kind == "stereo"]
        assert len(stereo) == 3 and all(np.linalg.norm(o.value - truth) < 0.02 for o in stereo)
    finally:
        world.close()


def test_blur_and_noise_are_seeded_and_leave_near_markers_readable():
    def frame(seed: int, **params):
        world = BulletWorld(TWO, robot_rig(), distractors=0, **params)
        try:
            world.reset(seed)
            world.teleport(looking_at(TWO.landmarks[0], 1.5, 0.0, 180.0, 0.0, 0.0), np.zeros(3))
            world.observe(np.zeros(3))
            return world.last_frame
        finally:
            world.close()

    clean = frame(0)
    noisy, again, other = (frame(s, blur_sigma_px=0.8, noise_sigma=3.0) for s in (0, 0, 1))
    assert np.array_equal(noisy.images[1], again.images[1]) and not np.array_equal(noisy.images[1], other.images[1])
    difference = noisy.images[1].astype(float) - clean.images[1]
    assert 2.0 < difference.std() < 10.0
    assert noisy.result.seen[0].all()  # 1.5 m: still decoded by every camera (bench/perception.py)
