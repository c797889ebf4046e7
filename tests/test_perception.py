"""Perception without a simulator: marker patterns, the detector's decisions, pixel geometry, triangulation."""

import cv2
import numpy as np
import pytest

from gazefg.errors import ConfigError
from gazefg.estimators import make_estimator
from gazefg.models import bearing
from gazefg.perception import Intrinsics, MarkerDetector, PanCamera, Perception, marker_pattern, triangulate
from gazefg.perception.detect import quad_centre


def printed(kind: str, marker_id: int, px: int = 6, margin: int = 40) -> tuple[np.ndarray, np.ndarray]:
    """A marker printed on a white page: the grey image and the code's true corners in it (px)."""
    pattern = marker_pattern(kind, marker_id)
    image = np.pad(pattern.image(px), margin, constant_values=255)
    return image, pattern.code_corners(px) + margin


@pytest.mark.parametrize("kind", ["qr", "aruco"])
@pytest.mark.parametrize("marker_id", [0, 7, 42])
def test_a_printed_marker_decodes_to_its_id_with_exact_corners(kind, marker_id):
    image, corners = printed(kind, marker_id)
    report = MarkerDetector(kind).detect(image)
    assert [d.marker_id for d in report.detections] == [marker_id]
    det = report.detections[0]
    assert det.refined
    # a sharp, axis-aligned print: the aligned corners land on the true ones (top-left first)
    np.testing.assert_allclose(det.corners, corners, atol=0.1)


def test_pattern_geometry():
    qr = marker_pattern("qr", 3)
    assert qr.code_modules == 21 and qr.quiet == 4 and qr.modules.shape == (29, 29)
    aruco = marker_pattern("aruco", 3)
    assert aruco.code_modules == 6 and aruco.modules.shape == (8, 8)
    assert set(np.unique(qr.modules)) == {0, 255}
    np.testing.assert_allclose(qr.code_corners(2), [[7.5, 7.5], [49.5, 7.5], [49.5, 49.5], [7.5, 49.5]])


def test_aruco_ids_beyond_the_dictionary_are_a_config_error():
    with pytest.raises(ConfigError, match="DICT_4X4_50"):
        marker_pattern("aruco", 50)
    with pytest.raises(ConfigError, match="unknown marker kind 'april'"):
        MarkerDetector("april")


@pytest.mark.parametrize("kind", ["qr", "aruco"])
def test_an_unknown_id_is_reported_and_not_detected(kind):
    image, _ = printed(kind, 9)
    report = MarkerDetector(kind, known_ids=[1, 2]).detect(image)
    assert report.detections == () and report.unknown == ("9",)


def test_a_mirrored_aruco_marker_is_not_decoded():
    for marker_id in (1, 2, 3, 7):
        image, _ = printed("aruco", marker_id)
        report = MarkerDetector("aruco", max_tilt_deg=None).detect(cv2.flip(image, 1))
        assert all(d.marker_id != marker_id for d in report.detections)


@pytest.mark.parametrize("flip", [0, 1], ids=["upside-down", "left-right"])
def test_a_mirrored_qr_code_decodes_in_opencv_but_is_rejected(flip):
    """OpenCV decodes mirror images of QR codes (as if turned by 90°): the upright rule rejects them."""
    image, _ = printed("qr", 5)
    mirrored = cv2.flip(image, flip)
    lenient = MarkerDetector("qr", max_tilt_deg=None).detect(mirrored)
    assert [d.marker_id for d in lenient.detections] == [5]
    strict = MarkerDetector("qr").detect(mirrored)
    assert strict.detections == () and strict.rejected == 1
    # the same code merely printed upright is accepted by the same rule
    assert [d.marker_id for d in MarkerDetector("qr").detect(image).detections] == [5]


def test_the_same_id_twice_is_rejected():
    image, _ = printed("aruco", 4, margin=20)
    report = MarkerDetector("aruco").detect(np.hstack([image, image]))
    assert report.detections == () and report.rejected == 2


@pytest.mark.parametrize("image", [np.zeros((0, 0), np.uint8), np.zeros((40, 40, 2), np.uint8)],
                         ids=["empty", "two-channel"])
def test_a_detector_error_is_reported_not_raised(image):
    report = MarkerDetector("qr").detect(image)
    assert report.detections == () and len(report.errors) == 1 and report.errors[0]


def test_quad_centre_is_the_projection_of_the_centre():
    """Project a square seen at an angle with a homography: the diagonals meet at the centre's image."""
    square = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=float)
    H = np.array([[300.0, 20.0, 320.0], [10.0, 280.0, 240.0], [0.4, 0.1, 1.0]])
    def project(p):
        q = H @ np.append(p, 1.0)
        return q[:2] / q[2]
    corners = np.array([project(p) for p in square])
    np.testing.assert_allclose(quad_centre(corners), project(np.zeros(2)), atol=1e-9)
    assert np.linalg.norm(corners.mean(axis=0) - project(np.zeros(2))) > 1.0  # the mean is not it


def test_pixel_directions():
    k = Intrinsics.from_hfov(640, 480, np.radians(50.0), cx=320.0)
    assert k.fx == pytest.approx(320.0 / np.tan(np.radians(25.0)))
    assert k.direction(320.0) == 0.0
    for angle in np.radians([-20.0, 5.0, 24.0]):
        assert k.direction(320.0 - k.fx * np.tan(angle)) == pytest.approx(angle, abs=1e-12)
    camera = PanCamera(k, (0.0, 0.15))
    assert camera.bearing(320.0, np.radians(40.0)) == pytest.approx(np.radians(40.0))
    assert camera.bearing(320.0 - k.fx, np.radians(170.0)) == pytest.approx(np.radians(170.0 + 45.0 - 360.0))
    with pytest.raises(ConfigError, match="horizontal angle of view"):
        Intrinsics.from_hfov(640, 480, np.radians(180.0))


def test_triangulation_meets_the_rays_and_propagates_the_noise():
    origins = np.array([[0.0, 0.15], [0.0, -0.15]])
    point = np.array([2.0, 0.4])
    bearings = bearing(point, origins)
    sigma = np.radians(0.05)
    found, cov = triangulate(origins, bearings, sigma)
    np.testing.assert_allclose(found, point, atol=1e-12)
    # covariance = J σ² Jᵀ, J by central differences of the triangulation itself
    eps = 1e-7
    J = np.column_stack([
        (triangulate(origins, bearings + eps * e, sigma)[0] - triangulate(origins, bearings - eps * e, sigma)[0]) / (2 * eps)
        for e in np.eye(2)
    ])
    np.testing.assert_allclose(cov, sigma**2 * J @ J.T, rtol=1e-5)
    # range is far less certain than the lateral position: r²/b against r
    along = point / np.linalg.norm(point)
    assert along @ cov @ along > 100 * np.array([-along[1], along[0]]) @ cov @ np.array([-along[1], along[0]])


def test_rays_that_do_not_meet_in_front_give_no_point():
    origins = np.array([[0.0, 0.15], [0.0, -0.15]])
    assert triangulate(origins, np.array([0.0, 0.0]), 1e-3) is None  # parallel
    assert triangulate(origins, np.array([0.1, -0.1]), 1e-3) is None  # they diverge: cross behind the cameras


@pytest.mark.parametrize("k", [2, 3])
def test_the_stereo_pairs_of_a_sighting_fuse_to_what_its_bearings_say(k):
    """2000 synthetic sightings of a landmark by k cameras, each bearing with noise σ: the paper's EKF
    given all the sighting's pairs (on a flat prior) ends with NEES ≈ 2, a consistent 2-D estimate.
    The k(k − 1)/2 pairs share the k bearings; at the triangulation's own covariance, fused as
    independent, the NEES is 2·(k − 1) — 4 for three cameras."""
    sigma = np.radians(0.05)
    offsets = np.array([[0.0, 0.15], [0.0, 0.0], [0.0, -0.15]])
    intrinsics = Intrinsics.from_hfov(640, 480, np.radians(50.0))
    perception = Perception([PanCamera(intrinsics, tuple(o)) for o in offsets], MarkerDetector("qr"), [0], sigma)
    rng = np.random.default_rng(7)
    nees = []
    for _ in range(2000):
        truth = rng.uniform([1.0, -0.8], [3.0, 0.8])
        bearings = np.full((1, 3), np.nan)
        bearings[0, :k] = bearing(truth, offsets[:k]) + sigma * rng.standard_normal(k)
        observations, rejected = perception.observations(bearings)
        assert rejected == 0 and [o.kind for o in observations] == ["stereo"] * (k * (k - 1) // 2)
        belief = make_estimator("ekf", (truth + 1.0)[None], 1e4 * np.eye(2)[None], control_cov=np.zeros((2, 2)))
        belief.update(observations)
        means, covs = belief.landmarks()
        error = means[0] - truth
        nees.append(error @ np.linalg.solve(covs[0], error))
    assert np.mean(nees) == pytest.approx(2.0, abs=0.2)  # standard error 2/√2000 = 0.045


def test_perception_needs_one_bearing_column_per_camera():
    camera = PanCamera(Intrinsics.from_hfov(640, 480, np.radians(50.0)), (0.0, 0.0))
    with pytest.raises(ConfigError, match=r"bearings must be \(landmarks, 1 cameras\), got shape \(2, 3\)"):
        Perception([camera], MarkerDetector("qr"), [0, 1], 1e-3).observations(np.zeros((2, 3)))
