"""The rosbridge base (watchdog, link loss) and the camera backends (viky GenICam, OpenCV, replay)."""

from __future__ import annotations

import re
import time

import numpy as np
import pytest

from gazefg.errors import DeviceError
from gazefg.hw.devices import Frame
from gazefg.types import Control

pytestmark = pytest.mark.timeout(60)

NAMES = ["left", "middle", "right"]


def _wait(predicate, timeout_s=5.0):
    deadline = time.monotonic() + timeout_s
    while not predicate() and time.monotonic() < deadline:
        time.sleep(0.02)
    return predicate()


def test_watchdog_repeats_the_command_through_its_lease_then_sends_zero(rosbridge):
    from gazefg.hw.rosbridge import RosbridgeBase

    # The lease (0.8 s) outlasts the fake base's own command timeout (0.5 s): only the repeats keep it driving.
    base = RosbridgeBase("127.0.0.1", rosbridge.port, stamped=False, repeat_s=0.2)
    try:
        start = rosbridge.true_pose()
        base.drive(Control(0.25, 0.0), until_s=time.monotonic() + 0.8)
        assert _wait(lambda: any(c.v == 0.0 for c in rosbridge.commands), 2.0)
        first = rosbridge.commands[0]
        stop = next(c for c in rosbridge.commands if c.v == 0.0)
        driving = [c for c in rosbridge.commands if c.received_s < stop.received_s]
        assert (first.v, first.omega, first.stamped) == (0.25, 0.0, False)
        assert len(driving) >= 3 and all(c.v == 0.25 for c in driving)  # sent, then repeated every 0.2 s
        # the zero comes when the lease ends, not before (a busy machine may make it late: no upper bound)
        driven_s = stop.received_s - first.received_s
        assert driven_s > 0.75 and base.watchdog_stops == 1, f"zero after {driven_s:.2f} s of a 0.8 s lease"
        gaps = np.diff([c.received_s for c in driving + [stop]])
        assert rosbridge.timeouts == 0, f"the base timed out (0.5 s) between repeats {np.round(gaps, 2).tolist()} s"
        time.sleep(0.1)
        # it drove for as long as the commands say (to two of the base's 20 ms ticks)
        assert rosbridge.true_pose()[0] - start[0] == pytest.approx(0.25 * driven_s, abs=0.25 * 0.04 + 1e-9)
        assert _wait(lambda: base.odometry() is not None)
    finally:
        base.close()


def test_no_command_is_queued_while_the_link_is_down(rosbridge):
    from gazefg.hw.rosbridge import RosbridgeBase

    base = RosbridgeBase("127.0.0.1", rosbridge.port, reconnect_initial_s=0.2)
    try:
        # the client is connected once the bridge has its connection too (a busy machine can leave a gap)
        assert _wait(lambda: rosbridge.clients == 1), "the fake rosbridge never saw the client connect"
        rosbridge.available = False
        rosbridge.drop_clients()
        assert _wait(lambda: not base.connected), "the client did not notice the bridge going away"
        base.drive(Control(0.3, 0.0), until_s=time.monotonic() + 10.0)
        # dropped, not queued (≥ 1: on a loaded machine the watchdog's 0.2 s repeat may be dropped too)
        assert base.dropped_commands >= 1
        assert base.stop() is False  # the zero command cannot go out either, and says so
        rosbridge.available = True
        assert _wait(lambda: base.connected)
        time.sleep(0.3)
        assert all(c.v != 0.3 for c in rosbridge.commands)  # roslibpy would have delivered it late
    finally:
        base.close()
    assert rosbridge.commands[-1].v == 0.0  # close stops the base


@pytest.mark.parametrize("cmd_timeout_s", [0.25, None])
def test_only_the_base_own_command_timeout_stops_it_when_the_link_is_lost(cmd_timeout_s):
    from gazefg.hw.devices import UNDELIVERED
    from gazefg.hw.emulators.rosbridge import FakeRosbridge
    from gazefg.hw.rosbridge import RosbridgeBase

    reports: list[str] = []
    with FakeRosbridge(cmd_timeout_s=cmd_timeout_s) as fake:
        base = RosbridgeBase("127.0.0.1", fake.port, reconnect_initial_s=5.0, repeat_s=0.1, report=reports.append)
        try:
            base.drive(Control(0.2, 0.0), until_s=time.monotonic() + 0.3)
            assert _wait(lambda: fake.commands, 2.0)
            fake.available = False
            fake.drop_clients()
            assert _wait(lambda: not base.connected)
            lost = fake.true_pose()[0]
            assert _wait(lambda: reports, 2.0)  # the lease ran out: its zero command had no way to the base
            assert reports == [f"command lease ran out: {UNDELIVERED}"]
            time.sleep(0.3)
            moved, before, tic = fake.true_pose()[0] - lost, fake.true_pose()[0], time.monotonic()
            time.sleep(0.2)
            still_moving, watched_s = fake.true_pose()[0] - before, time.monotonic() - tic
        finally:
            with pytest.raises(DeviceError, match=re.escape(f"base at ws://127.0.0.1:{fake.port}: {UNDELIVERED}")):
                base.close()
    if cmd_timeout_s is None:  # an unsafe base keeps its last command: nothing on this side can stop it
        # (over the time it was watched, to a few of its 20 ms ticks: a busy machine sleeps longer than asked)
        assert still_moving == pytest.approx(0.2 * watched_s, abs=0.2 * 0.06) and fake.timeouts == 0
    else:  # a safe base stops within its timeout of the last command that reached it: at the first of its
        # ticks (fake.tick_hz) after the timeout, so up to one tick more of driving — on a busy machine the
        # margin of the link loss being noticed after that command can be gone (seen: 0.052 m against 0.05)
        bound = 0.2 * (cmd_timeout_s + 1.0 / fake.tick_hz)
        assert still_moving == 0.0 and fake.timeouts == 1, (still_moving, fake.timeouts)
        assert moved <= bound, f"drove {moved:.3f} m after the link was lost, more than {bound:.3f} m"


def test_no_rosbridge_is_one_clear_error():
    from gazefg.hw.rosbridge import RosbridgeBase

    import socket
    with socket.socket() as s:  # a port with nobody listening
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(DeviceError, match=rf"no rosbridge answering at ws://127.0.0.1:{port} within 0.5 s"):
        RosbridgeBase("127.0.0.1", port, connect_timeout_s=0.5)


def test_three_simulated_genicam_cameras_grab_together_never_an_old_queued_frame():
    pytest.importorskip("harvesters")
    from gazefg.hw.cameras import GenicamCameras, viky_cti

    cameras = GenicamCameras(viky_cti(), ["VikyTL_DEV_red", "VikyTL_DEV_green", "VikyTL_DEV_blue"],
                             ["left", "middle", "right"], width=640, height=480, pixel_format="Mono8",
                             frame_rate_hz=20.0)
    try:
        grabs = []
        for _ in range(3):
            grabs.append(cameras.grab(2.0))
            time.sleep(0.3)  # the cameras keep streaming: ~6 frames go by before the next grab
    finally:
        cameras.close()
    for frames in grabs:
        assert [f.camera for f in frames] == [0, 1, 2]
        assert all(f.image.shape == (480, 640) and f.image.dtype == np.uint8 for f in frames)
        assert max(f.stamp_s for f in frames) - min(f.stamp_s for f in frames) < 0.2
    # Frame ids count the frames a camera sent: a grab that took the oldest of the frames queued since
    # the last one (exposed while the pans swung) would be exactly one on; a new frame is ~6 on.
    ids = np.array([[f.frame_id for f in frames] for frames in grabs])
    assert np.all(np.diff(ids, axis=0) >= 3), ids


def test_genicam_drops_the_frame_waiting_at_a_grab_and_reports_a_timeout():
    pytest.importorskip("harvesters")
    from gazefg.hw.cameras import GenicamCameras, viky_cti

    # One frame a second: the margins below (0.3 s after a frame, 0.7 s before the next) hold on a busy machine.
    cameras = GenicamCameras(viky_cti(), ["VikyTL_DEV_red"], ["left"], frame_rate_hz=1.0)
    try:
        first = cameras.grab(3.0)[0]  # returns as a frame arrives: the next one comes 1 s later
        tic = time.monotonic()
        assert cameras.grab(0.05) == [None]  # none within the timeout: reported, not waited for
        waited = time.monotonic() - tic
        assert waited < 0.9, f"a grab with a 0.05 s timeout took {waited:.2f} s (it waited for the next frame?)"
        time.sleep(max(0.0, first.stamp_s + 1.3 - time.time()))  # the next frame has come and waits
        tic = time.monotonic()
        frame = cameras.grab(3.0)[0]
        # not the waiting frame (exposed before the grab was asked for) but the one after it, ~0.7 s later
        waited = time.monotonic() - tic
        assert frame.frame_id == first.frame_id + 2 and waited > 0.3, (frame.frame_id - first.frame_id, waited)
    finally:
        cameras.close()


def test_genicam_unknown_device_and_setting_are_named():
    pytest.importorskip("harvesters")
    from gazefg.hw.cameras import GenicamCameras, viky_cti

    with pytest.raises(DeviceError, match=r"camera left: no GenICam device '12345'.*found: .*VikyTL_DEV_red"):
        GenicamCameras(viky_cti(), ["12345"], ["left"])
    with pytest.raises(DeviceError, match=r"camera left: the device has no ExposureTime node"):
        GenicamCameras(viky_cti(), ["VikyTL_DEV_red"], ["left"], exposure_us=5000)


def _record(tmp_path, counts, missed=None) -> list:
    """Grab three steps from image-sequence cameras into a PNG MCAP log (``tmp_path / "r.mcap"``), as
    the robot loop logs them; ``missed = (t, k)`` drops camera k's frame at step t (a timeout).
    The frames grabbed, per step."""
    from gazefg.hw.cameras import OpenCVCameras
    from gazefg.hw.mcaplog import RunLog
    from gazefg.loop import StepRecord
    from gazefg.policy import Decision

    from .conftest import image_sequences

    cameras = OpenCVCameras(image_sequences(tmp_path, counts=counts), NAMES)
    log = RunLog(tmp_path / "r.mcap", NAMES, image_format="png")
    grabbed = []
    try:
        for t in range(3):
            frames = cameras.grab(1.0)
            if missed is not None and missed[0] == t:
                frames[missed[1]] = None
            grabbed.append(frames)
            log.frames(frames)
            info = {}
            for name, f in zip(NAMES, frames):
                info[f"frame_{name}_id"] = -1 if f is None else f.frame_id
                info[f"frame_{name}_stamp_s"] = float("nan") if f is None else f.stamp_s
            log.step(StepRecord(t, "a", (), 0, np.zeros((1, 2)), np.eye(2)[None], 0.0, 0, False, (0.0, 0.0),
                                Decision("a"), np.zeros(3), None, None, None, 0.0, 0.0, info))
    finally:
        cameras.close()
        log.close()
    return grabbed


def test_opencv_sequences_and_replay_of_a_log(tmp_path):
    from gazefg.hw.cameras import ReplayCameras

    grabbed = _record(tmp_path, counts=(3, 3, 2))
    assert grabbed[2][2] is None and grabbed[2][0] is not None  # the right sequence ran out
    assert int(grabbed[1][1].image.ravel()[0]) == 40 + 1
    replay = ReplayCameras(tmp_path / "r.mcap", NAMES)
    played = [replay.grab(0.1) for _ in range(4)]
    for t in range(3):
        for k in range(3):
            if grabbed[t][k] is None:
                continue
            frame: Frame = played[t][k]
            np.testing.assert_array_equal(frame.image, grabbed[t][k].image)  # PNG: lossless
    assert played[3] == [None, None, None]


def test_replay_keeps_each_frame_at_its_own_step_after_a_camera_missed_one(tmp_path):
    """The right camera gave nothing at step 1: replay must give None there and step 2's frame at step 2
    (not shift it forward, which would pair images of different steps for stereo)."""
    from gazefg.hw.cameras import ReplayCameras

    grabbed = _record(tmp_path, counts=(3, 3, 3), missed=(1, 2))
    replay = ReplayCameras(tmp_path / "r.mcap", NAMES)
    played = [replay.grab(0.1) for _ in range(3)]
    assert played[1][2] is None
    for t in range(3):
        for k in range(3):
            if grabbed[t][k] is not None:
                assert played[t][k].frame_id == grabbed[t][k].frame_id
                np.testing.assert_array_equal(played[t][k].image, grabbed[t][k].image)
