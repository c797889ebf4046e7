"""pybullet, imported and connected without its banners.

pybullet's C code prints "pybullet build time: …" to stderr on import and ``BulletClient`` makes it
print "argv[0]=" to stdout on connect; both would interleave with what gazefg prints, so these two
calls run with the process's stdout and stderr (file descriptors 1 and 2) silenced.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys

__all__ = ["pybullet", "connect_direct"]

_libc = ctypes.CDLL("libc.so.6")


@contextlib.contextmanager
def _silenced():
    """Point file descriptors 1 and 2 at /dev/null for the block."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), 1)
            os.dup2(devnull.fileno(), 2)
        yield
    finally:
        _libc.fflush(None)  # what C's stdio still buffers goes to /dev/null too
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in saved:
            os.close(fd)


with _silenced():
    import pybullet
    from pybullet_utils import bullet_client


def connect_direct() -> bullet_client.BulletClient:
    """A new pybullet physics server in this process (DIRECT mode: no display, CPU rendering)."""
    with _silenced():
        return bullet_client.BulletClient(connection_mode=pybullet.DIRECT)
