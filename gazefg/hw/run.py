"""One robot run, as ``gazefg robot`` does it: devices opened, the mission run, everything logged to MCAP.

Ctrl-C (or SIGTERM, which the command line maps to :class:`~gazefg.signals.Terminated`) stops the
robot safely: zero velocity to the base, pans released, the log finished with the reason. A device
fault or a crashing driver does the same and is re-raised for the caller. While the devices are
closed, SIGINT and SIGTERM are ignored: a second signal cannot cut the shutdown short.
"""

from __future__ import annotations

import signal
import sys
import threading
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path

from ..errors import GazefgError
from ..loop import StepRecord, run_episode
from ..schema import check_value
from ..signals import Terminated
from .config import RobotConfig, TopLevelConfig
from .devices import Cameras
from .mcaplog import RunLog
from .setup import (
    build_mission,
    check_camera_source,
    check_frame_sizes,
    make_detector,
    make_world,
    open_devices,
)

__all__ = ["run_robot"]


class _MissionComplete(Exception):
    """Raised from the step callback to end the loop once the last landmark is reached."""


@contextmanager
def _signals_ignored() -> Iterator[None]:
    """SIGINT and SIGTERM ignored inside (main thread only: elsewhere signals cannot be set, nor arrive)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.signal(s, signal.SIG_IGN) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)


def _progress(record: StepRecord) -> None:
    print(f"t={record.t} mode={record.observed_mode}->{record.decision.mode} seen={[j + 1 for j in record.seen]} "
          f"target={record.current + 1} latency={record.info.get('latency_ms', 0):.0f}ms", file=sys.stderr)


def run_robot(config: RobotConfig, log_path: str | Path, steps: int | None = None, cameras: Cameras | None = None,
              quiet: bool = False) -> tuple[str, int]:
    """Run the mission of ``config`` on its devices, logging to ``log_path`` (a new MCAP file).

    Args:
        steps: step limit, >= 1 (default: the config's); the run ends earlier once the last landmark is
            reached.
        cameras: open cameras for the ``emulated`` camera backend (required by it, refused otherwise);
            the run owns and closes them. Cameras that keep the true pose of each grab (``poses``, as
            :class:`~gazefg.hw.emulators.cameras.BulletCameras` do) have it logged with each step as
            ``true_pose`` (x, y, θ; m, rad): the pose the step's frames show, a dry run's truth.
        quiet: no per-step line on stderr (faults are always printed).
    Returns:
        the end status (also the log's last record) and the exit code: 0, 130 when interrupted (Ctrl-C),
        143 when terminated (:class:`Terminated`); 2 when the run ended but shutting the devices down
        failed (the base may not have had its zero command; the status says which device), 130 or
        143 still if it was interrupted.
    Raises:
        ConfigError: ``steps`` below 1, before anything is opened or logged.
        GazefgError: a bad config part or a device fault, after the robot was stopped and the log finished.
    """
    steps = config.steps if steps is None else check_value(TopLevelConfig, "steps", steps, "--steps")
    # Also checked by open_devices (for its other callers); here it is refused before the log exists.
    check_camera_source(config, cameras)
    mission = build_mission(config)
    detector = make_detector(config)
    status, code = "completed", 0
    failed = False  # the run ended in a fault or a crash, which is raised on after the shutdown
    with ExitStack() as stack:
        log = RunLog(log_path, [c.name for c in config.cameras], image_format=config.log.image_format,
                     jpeg_quality=config.log.jpeg_quality,
                     config={"file": config.file, "steps": steps, "scenario": config.scenario.to_dict()})
        world = None

        def report(device: str, message: str) -> None:  # also from the base's watchdog thread
            log.fault(device, message, t=world.t if world else None)
            print(f"gazefg: {device}: {message}", file=sys.stderr)

        try:
            devices = open_devices(config, stack, cameras, report=report)
            check_frame_sizes(config, devices[0])  # before anything moves
            world = make_world(config, devices, mission.rig, detector, report=report, on_frames=log.frames)
            stack.pop_all()  # the world owns the devices now

            true_poses = getattr(cameras, "poses", None)  # emulated cameras: the pose rendered at each grab

            def on_step(record: StepRecord) -> None:
                extra = {"detections": world.detected.markers, "perception": world.detected.counts}
                if true_poses:
                    extra["true_pose"] = [float(v) for v in true_poses[-1]]
                log.step(record, extra)
                if not quiet:
                    _progress(record)
                if record.done:
                    raise _MissionComplete

            run_episode(world, mission.belief, mission.policy, mission.navigator, mission.rig, steps,
                        config.seed, config.dt, config.initial_mode, on_step=on_step)
            status = f"step limit ({steps}) reached"
        except _MissionComplete:
            status = "completed: last landmark reached"
        except Terminated:
            status, code = "terminated (SIGTERM)", 143
        except KeyboardInterrupt:
            status, code = "interrupted (Ctrl-C)", 130
        except GazefgError as exc:
            status, failed = f"fault: {exc}", True
            log.fault("run", str(exc), fatal=True)
            raise
        except Exception as exc:  # a driver crashed: still stop the robot and finish the log
            status, failed = f"crash: {type(exc).__name__}: {exc}", True
            log.fault("run", status, fatal=True)
            raise
        finally:
            # A second Ctrl-C or a SIGTERM must not cut the shutdown short: the base has to get its zero
            # command, the pans their torque-off, the log its end.
            with _signals_ignored():
                try:
                    if world is not None:
                        world.close()
                    else:
                        stack.close()  # the devices that opened before one failed
                except GazefgError as exc:  # reported, but never in place of the error that ended the run
                    log.fault("close", str(exc))
                    print(f"gazefg: {exc}", file=sys.stderr)
                    if not failed:  # the run ended, but the robot may not have stopped: say so in the status
                        status += f"; shutdown fault: {exc}"
                        code = code or 2  # an interrupted run keeps its 130 / 143
                finally:
                    log.close(status)
                    print(f"gazefg: {status}; log: {log_path}", file=sys.stderr)
                    if log.failed and not failed:  # the run ended, but its log is incomplete
                        print(f"gazefg: {log.failed}", file=sys.stderr)
                        code = code or 2
    return status, code
