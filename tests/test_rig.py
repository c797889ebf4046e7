"""The rig: the paper's modes, cones of observation, and the observation rule."""

import numpy as np
import pytest

from gazefg import Rig
from gazefg.errors import ConfigError
from gazefg.models import wrap_angle
from gazefg.rig import Camera


def cones_reference(rig: Rig, point: np.ndarray, gaze: np.ndarray) -> np.ndarray:
    """The cone test of docs/model.md, literally: |wrap(atan2(l − o) − gaze)| ≤ α/2 and ‖l − o‖ ≤ r_max."""
    out = []
    for cam, g in zip(rig.cameras, gaze):
        d = point - np.array(cam.offset_m)
        out.append(abs(wrap_angle(np.arctan2(d[1], d[0]) - g)) <= cam.fov_rad / 2 and np.hypot(*d) <= cam.range_m)
    return np.array(out)


def test_paper_rig_modes(rig):
    assert rig.mode_names == ("a", "b", "c", "d", "e", "f")
    np.testing.assert_allclose(np.rad2deg(rig.gaze("d")), [40, 40, 0])
    np.testing.assert_allclose(np.rad2deg(rig.gaze("e")), [0, -40, -40])
    assert all(c.fov_rad == pytest.approx(np.deg2rad(50)) and c.range_m == 2.5 for c in rig.cameras)


def test_unknown_mode_suggests_a_name(rig):
    with pytest.raises(ConfigError, match="unknown mode 'A'.*did you mean 'a'"):
        rig.gaze("A")


@pytest.mark.parametrize("offsets", [[(0, 0)] * 3, [(0.05, 0.15), (0.05, 0.0), (0.05, -0.15)]])
def test_vectorised_cones_equal_the_literal_rule(offsets):
    cams = tuple(Camera(n, np.deg2rad(50), 2.5, o) for n, o in zip(("l", "m", "r"), offsets))
    rig = Rig(cams, Rig.paper().modes)
    pts = np.random.default_rng(3).uniform(-3, 3, size=(400, 2))
    per_mode = rig.visible_per_mode(pts[:, None, :])  # (400, M, C)
    for m, gaze in enumerate(rig.gazes):
        single = rig.visible(pts, gaze)
        np.testing.assert_array_equal(single, per_mode[:, m])
        for p, got in zip(pts, single):
            np.testing.assert_array_equal(got, cones_reference(rig, p, gaze))


def test_cone_boundaries(rig):
    a = rig.gaze("a")
    inside = 2.0 * np.array([np.cos(np.deg2rad(24.9)), np.sin(np.deg2rad(24.9))])
    outside = 2.0 * np.array([np.cos(np.deg2rad(25.1)), np.sin(np.deg2rad(25.1))])
    assert rig.visible(inside, a).all() and not rig.visible(outside, a).any()
    assert not rig.visible(np.array([2.51, 0.0]), a).any()
    left_only = 2.0 * np.array([np.cos(np.deg2rad(50)), np.sin(np.deg2rad(50))])
    np.testing.assert_array_equal(rig.visible(left_only, rig.gaze("f")), [True, False, False])


def test_observation_rule():
    assert Rig.observation_plan(np.array([True, True, True])) == [("stereo", (0, 1)), ("stereo", (0, 2)), ("stereo", (1, 2))]
    assert Rig.observation_plan(np.array([False, True, True])) == [("stereo", (1, 2))]
    assert Rig.observation_plan(np.array([False, False, True])) == [("bearing", (2,))]
    assert Rig.observation_plan(np.array([False, False, False])) == []


def test_observe_noise_statistics(rig):
    """Stereo noise has covariance W; bearing noise variance σβ² (Monte Carlo, 5 standard errors)."""
    rng = np.random.default_rng(0)
    point = np.array([[1.5, 0.0]])
    stereo = np.array([o.value for _ in range(4000) for o in rig.observe(point, rig.gaze("a"), rng)])
    assert len(stereo) == 12000  # three pairs each time
    err = stereo - point
    n = len(err)
    assert np.all(np.abs(err.mean(axis=0)) < 5 * np.sqrt(np.diag(rig.stereo_cov) / n))
    np.testing.assert_allclose(np.var(err, axis=0), np.diag(rig.stereo_cov), rtol=5 * np.sqrt(2 / n))
    left = np.array([[1.0, 1.2]])  # 50°: the left camera alone in mode f
    obs = [rig.observe(left, rig.gaze("f"), rng) for _ in range(4000)]
    assert all(len(o) == 1 and o[0].kind == "bearing" and o[0].cameras == (0,) for o in obs)
    b = np.array([o[0].value[0] for o in obs]) - np.arctan2(1.2, 1.0)
    assert abs(b.mean()) < 5 * np.sqrt(rig.bearing_var / len(b))
    assert np.var(b) == pytest.approx(rig.bearing_var, rel=5 * np.sqrt(2 / len(b)))


def test_a_rig_pickles_and_copies():
    """Process pools and Dask send rigs (and the policies holding them) to their workers."""
    import copy
    import pickle

    from gazefg.policy import make_policy
    from gazefg.rig import Camera

    rig = Rig(tuple(Camera(c.name, c.fov_rad, c.range_m, (0.1, 0.0)) for c in Rig.paper().cameras),
              Rig.paper().modes, np.array([[0.02, 0.005], [0.005, 0.01]]), 0.03)
    for twin in (pickle.loads(pickle.dumps(rig)), copy.deepcopy(rig)):
        assert twin.cameras == rig.cameras and dict(twin.modes) == dict(rig.modes)
        np.testing.assert_array_equal(twin.stereo_cov, rig.stereo_cov)
        assert twin.bearing_var == rig.bearing_var
        points = np.random.default_rng(0).uniform(-3, 3, (50, 1, 2))
        np.testing.assert_array_equal(twin.visible_per_mode(points), rig.visible_per_mode(points))
    policy = pickle.loads(pickle.dumps(make_policy("active", rig)))
    assert policy.rig.mode_names == rig.mode_names


# --- the detection model and the look ----------------------------------------------------------
def test_detection_model_is_flat_by_default_and_falls_off_linearly():
    from gazefg.rig import DetectionModel

    r = np.array([0.0, 1.0, 2.0, 2.5, 3.0])
    np.testing.assert_array_equal(DetectionModel().probability(r, 2.5), np.ones(5))
    assert DetectionModel().perfect and not DetectionModel(0.9).perfect
    falling = DetectionModel(p=0.9, p_at_range=0.3, falloff_from_m=1.0)
    # 0.9 up to 1 m, then linear to 0.3 at r_max = 2.5 m (and held beyond: the cone stops there)
    np.testing.assert_allclose(falling.probability(r, 2.5), [0.9, 0.9, 0.9 - 0.6 * (1.0 / 1.5), 0.3, 0.3])
    near = DetectionModel(p=0.8, near_m=0.5)  # nothing closer than 0.5 m: a marker that overfills the image
    np.testing.assert_allclose(near.probability(np.array([0.0, 0.49, 0.5, 2.0]), 2.5), [0.0, 0.0, 0.8, 0.8])
    assert not DetectionModel(near_m=0.3).perfect


@pytest.mark.parametrize("kwargs, message", [({"p": 1.5}, "p: must be in [0, 1], got 1.5"),
                                             ({"p_at_range": -0.1}, "p_at_range: must be in [0, 1], got -0.1"),
                                             ({"falloff_from_m": -1.0}, "falloff_from_m: must be in [0, 1000] m, got -1.0"),
                                             ({"near_m": float("inf")}, "near_m: must be finite, got inf"),
                                             ({"p": float("nan")}, "p: must be finite, got nan")])
def test_detection_model_rejects_bad_values_naming_the_parameter(kwargs, message):
    from gazefg.errors import ConfigError
    from gazefg.rig import DetectionModel

    with pytest.raises(ConfigError) as caught:
        DetectionModel(**kwargs)
    assert str(caught.value) == message


@pytest.mark.parametrize("make, message", [
    (lambda: Camera("c", 7.0, 2.5), "fov_rad: must be in (0, 6.28319] rad, got 7.0"),
    (lambda: Camera("c", 1.0, 0.0), "range_m: must be in (0, 1000] m, got 0.0"),
    (lambda: Rig(Rig.paper().cameras, dict(Rig.paper().modes), bearing_var=0.0),
     "bearing_var: must be in [1e-10, 10] rad², got 0.0"),
])
def test_the_rigs_parts_check_their_bounds_naming_the_parameter(make, message):
    """The bounds [rig] declares (the same types) hold for a rig built in Python too."""
    from gazefg.errors import ConfigError

    with pytest.raises(ConfigError) as caught:
        make()
    assert str(caught.value) == message


def test_detection_probability_is_p_d_inside_the_cone_and_zero_outside():
    from gazefg.rig import DetectionModel, Look

    rig = Rig.paper()
    falling = Rig(rig.cameras, dict(rig.modes), rig.stereo_cov, rig.bearing_var,
                  DetectionModel(p=1.0, p_at_range=0.5, falloff_from_m=0.5))
    points = np.array([[1.5, 0.0], [0.0, 2.0], [3.0, 0.0]])  # ahead in range, to the left, ahead too far
    look = Look(falling, falling.gaze("a"))
    p = look.detection_probability(points)
    want_ahead = 1.0 - 0.5 * (1.5 - 0.5) / 2.0  # linear from 1 at 0.5 m to 0.5 at 2.5 m
    np.testing.assert_allclose(p, [[want_ahead] * 3, [0.0] * 3, [0.0] * 3])
    np.testing.assert_allclose(look.miss_probability(points), [(1 - want_ahead) ** 3, 1.0, 1.0])
    # the paper's rig: whatever is in a cone is seen, nothing else
    np.testing.assert_array_equal(Look(rig, rig.gaze("a")).detection_probability(points),
                                  rig.visible(points, rig.gaze("a")).astype(float))


def test_a_look_needs_one_finite_angle_per_camera():
    from gazefg.errors import ConfigError
    from gazefg.rig import Look

    rig = Rig.paper()
    with pytest.raises(ConfigError, match="one finite gaze angle per camera"):
        Look(rig, [0.0, 0.0])
    with pytest.raises(ConfigError, match="one finite gaze angle per camera"):
        Look(rig, [0.0, np.nan, 0.0])


def test_observe_with_misses_detects_each_camera_with_p_d():
    """Each camera containing the landmark detects it with p_d, independently: with p_d = 0.7 and a
    landmark in all three cones, P(stereo from k cameras) is binomial (Monte-Carlo, 5 standard errors)."""
    from gazefg.rig import DetectionModel

    rig = Rig.paper()
    model = DetectionModel(0.7)
    points = np.array([[1.5, 0.0]])
    gen, noise = np.random.default_rng(3), np.random.default_rng(4)
    n = 4000
    counts = np.zeros(4)
    for _ in range(n):
        obs = rig.observe(points, rig.gaze("a"), noise, (gen, model))
        cams = {c for o in obs for c in o.cameras}
        counts[len(cams)] += 1
        kinds = {o.kind for o in obs}
        assert kinds <= ({"bearing"} if len(cams) == 1 else {"stereo"})
    p = 0.7
    want = np.array([(1 - p) ** 3, 3 * p * (1 - p) ** 2, 3 * p**2 * (1 - p), p**3])
    np.testing.assert_allclose(counts / n, want, atol=5 * np.sqrt(want * (1 - want) / n).max())
