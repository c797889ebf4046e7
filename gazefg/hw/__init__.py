"""The hardware layer: the robot's cameras, pan servos and base behind small protocols, the robot
config, :class:`~gazefg.hw.robot.RobotWorld` (the :class:`~gazefg.world.World` on devices) and
MCAP logs. Needs the ``gazefg[hw]`` extra; the core package does not import it.
"""
