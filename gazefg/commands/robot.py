"""``gazefg robot CONFIG``: run the mission on the robot, logging everything to an MCAP file.

Ctrl-C (or SIGTERM) stops the robot safely: zero velocity to the base, pans released, the log
finished with the reason. A device fault does the same and prints one line naming the device.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import signal
import sys
from contextlib import ExitStack
from pathlib import Path

HELP = "run the mission on the robot (devices from a robot config); Ctrl-C stops it safely"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("config", nargs="?", help="robot config (TOML)")
    parser.add_argument("--log", metavar="PATH", help="MCAP file to write (default: <log.dir>/<time>.mcap)")
    parser.add_argument("--steps", type=int, help="override the config's step limit")
    parser.add_argument("--check", action="store_true", help="validate the config and exit (nothing is opened)")
    parser.add_argument("--example", action="store_true", help="print an example robot config and exit")
    parser.add_argument("--quiet", action="store_true", help="no per-step line on stderr")


class _MissionComplete(Exception):
    """Raised from the step callback to end the loop once the last landmark is reached."""


def _terminate(signum, frame):  # SIGTERM stops like Ctrl-C
    raise KeyboardInterrupt


def run(args: argparse.Namespace) -> int:
    from ..errors import ConfigError, GazefgError
    from ..hw.config import EXAMPLE, load_robot_config
    from ..hw.mcaplog import RunLog, read_log, summarize
    from ..hw.robot import RobotWorld
    from ..hw.setup import build_mission, make_detector, open_devices
    from ..loop import run_episode

    if args.example:
        print(EXAMPLE, end="")
        return 0
    if not args.config:
        raise ConfigError("give a robot config file (gazefg robot --example prints one)")
    config = load_robot_config(args.config)
    mission = build_mission(config)
    detector = make_detector(config, mission.rig)
    steps = args.steps or config.steps
    if args.check:
        print(f"{args.config}: ok ({len(config.cameras)} cameras, {config.scenario.n_landmarks} landmarks, "
              f"{config.camera_backend} cameras, servos on {config.servos['port']}, "
              f"base at ws://{config.base['host']}:{config.base['port']})")
        return 0
    stamp = _dt.datetime.now().strftime("%Y-%m-%dT%H-%M-%S")
    log_path = Path(args.log) if args.log else Path(config.log["dir"]) / f"{stamp}.mcap"
    signal.signal(signal.SIGTERM, _terminate)
    status, code = "completed", 0
    with ExitStack() as stack:
        log = RunLog(log_path, [c.name for c in config.cameras], image_format=config.log["image_format"],
                     jpeg_quality=config.log["jpeg_quality"],
                     config={"file": str(args.config), "steps": steps, "scenario": config.scenario.to_dict()})
        world = None
        try:
            cameras, pans, base = open_devices(config, stack)

            def report(device: str, message: str, fatal: bool) -> None:
                log.fault(device, message, t=world._t if world else None, fatal=fatal)
                print(f"gazefg: {device}: {message}", file=sys.stderr)

            world = RobotWorld(cameras, pans, base, mission.rig, detector, dt=config.dt,
                               deadline_s=config.deadline_s, camera_timeout_s=config.camera_timeout_s,
                               max_camera_failures=config.max_camera_failures, odom_timeout_s=config.odom_timeout_s,
                               reconnect_timeout_s=config.reconnect_timeout_s, report=report, on_frames=log.frames)
            stack.pop_all()  # the world owns the devices now

            def on_step(record) -> None:
                log.step(record)
                if not args.quiet:
                    info = record.info
                    print(f"t={record.t} mode={record.observed_mode}->{record.decision.mode} "
                          f"seen={[j + 1 for j in record.seen]} target={record.current + 1} "
                          f"latency={info.get('latency_ms', 0):.0f}ms", file=sys.stderr)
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
    if code == 0:
        print(summarize(read_log(log_path), str(log_path)))
    return code
