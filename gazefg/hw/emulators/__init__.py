"""Protocol-level stand-ins for the robot's devices, for tests, benchmarks and dry runs.

Each speaks the real wire protocol (Dynamixel Protocol 2.0 on a pseudo-terminal, the rosbridge JSON
protocol on a websocket), so the drivers in :mod:`gazefg.hw` run unmodified against them.
"""
