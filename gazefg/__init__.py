"""gazefg: active gaze control of a mobile robot's three pan cameras by mutual information.

The public entry points: :class:`Rig` (cameras and modes), :func:`make_estimator` (a belief by
name), the :class:`Belief` and :class:`World` protocols, and the value types they exchange.
"""

from .belief import Belief
from .errors import ConfigError, DeviceError, EstimatorError, GazefgError, StudyError
from .estimators import make_estimator
from .rig import Camera, Rig
from .types import Control, Observation
from .world import Truth, World

__all__ = [
    "__version__", "Belief", "Camera", "ConfigError", "Control", "DeviceError", "EstimatorError",
    "GazefgError", "Observation", "Rig", "StudyError", "Truth", "World", "make_estimator",
]


def __getattr__(name: str):
    """``gazefg.__version__``, read from the installed package's metadata when first asked for
    (``importlib.metadata`` is not imported by every command)."""
    if name == "__version__":
        from ._version import __version__

        return __version__
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
