"""One robot run, as ``gazefg robot`` does it: devices opened, the mission run, everything logged to MCAP.

Ctrl-C (or SIGTERM, which the command maps to it) stops the robot safely: zero velocity to the base,
pans released, the log finished with the reason. A device fault does the same and is re-raised for
the caller to print as one line naming the device.
"""

from __future__ import annotations

import signal
import sys
from contextlib import ExitStack
from pathlib import Path

from ..errors import GazefgError
from ..loop import StepRecord, run_episode
from .config import RobotConfig
from .devices import Cameras
from .mcaplog import RunLog
from .setup import build_mission, check_camera_source, make_detector, make_world, open_devices

__all__ = ["run_robot"]


class _MissionComplete(Exception):
    """Raised from the step callback to end the loop once the last landmark is reached."""


def _progress(record: StepRecord) -> None:
    print(f"t={record.t} mode={record.observed_mode}->{record.decision.mode} seen={[j + 1 for j in record.seen]} "
          f"target={record.current + 1} latency={record.info.get('latency_ms', 0):.0f}ms", file=sys.stderr)


def run_robot(config: RobotConfig, log_path: str | Path, steps: int | None = None, cameras: Cameras | None = None,
              quiet: bool = False) -> tuple[str, int]:
    """Run the mission of ``config`` on its devices, logging to ``log_path`` (a new MCAP file).

    Args:
        steps: step limit (default: the config's); the run ends earlier once the last landmark is reached.
        cameras: open cameras for the ``emulated`` camera backend (required by it, refused otherwise);
            the run owns and closes them.
        quiet: no per-step line on stderr (faults are always printed).
    Returns:
        the end status (also the log's last record) and the exit code: 0, or 130 when interrupted.
    Raises:
        GazefgError: a bad config part or a device fault, after the robot was stopped and the log finished.
    """
    check_camera_source(config, cameras)
    mission = build_mission(config)
    detector = make_detector(config)
    steps = steps or config.steps
    status, code = "completed", 0
    with ExitStack() as stack:
        log = RunLog(log_path, [c.name for c in config.cameras], image_format=config.log["image_format"],
                     jpeg_quality=config.log["jpeg_quality"],
                     config={"file": config.file, "steps": steps, "scenario": config.scenario.to_dict()})
        world = None
        try:
            devices = open_devices(config, stack, cameras)

            def report(device: str, message: str, fatal: bool) -> None:
                log.fault(device, message, t=world._t if world else None, fatal=fatal)
                print(f"gazefg: {device}: {message}", file=sys.stderr)

            world = make_world(config, devices, mission.rig, detector, report=report, on_frames=log.frames)
            stack.pop_all()  # the world owns the devices now

            def on_step(record: StepRecord) -> None:
                log.step(record)
                if not quiet:
                    _progress(record)
                if record.done:
                    raise _MissionComplete

            run_episode(world, mission.belief, mission.policy, mission.navigator, mission.rig, steps,
                        config.seed, config.dt, config.initial_mode, on_step=on_step)
            status = f"step limit ({steps}) reached"
        except _MissionComplete:
            status = "completed: last landmark reached"
        except KeyboardInterrupt:
            status, code = "interrupted (Ctrl-C)", 130
        except GazefgError as exc:
            status = f"fault: {exc}"
            log.fault("run", str(exc), fatal=True)
            raise
        except Exception as exc:  # a driver crashed: still stop the robot and finish the log
            status = f"crash: {type(exc).__name__}: {exc}"
            log.fault("run", status, fatal=True)
            raise
        finally:
            # A second Ctrl-C must not cut the shutdown short: the base has to get its zero command.
            previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
            try:
                if world is not None:
                    world.close()
            except GazefgError as exc:  # reported, but never in place of the error that ended the run
                log.fault("close", str(exc))
                print(f"gazefg: {exc}", file=sys.stderr)
            finally:
                log.close(status)
                signal.signal(signal.SIGINT, previous)
                print(f"gazefg: {status}; log: {log_path}", file=sys.stderr)
    return status, code
