"""Simulated worlds, registered by name (``world = "kinematic"`` in a study config)."""

from __future__ import annotations

from ..registry import Registry

__all__ = ["WORLDS"]

#: name → "module:Class". Constructors take ``(scenario, rig, *, control_cov, dt, ...)``.
WORLDS = Registry(
    "world",
    {
        "kinematic": "gazefg.sim.kinematic:KinematicWorld",
        "bullet": "gazefg.sim.bullet:BulletWorld",
    },
    context=("scenario", "rig", "control_cov", "dt"),
)
