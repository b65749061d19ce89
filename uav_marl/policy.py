"""One interface for everything that flies the UAVs: trained agents and hand-made controllers."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from uav_marl.core import World, WorldStep


@runtime_checkable
class Policy(Protocol):
    """Maps the current step of B worlds to actions (B, D, 2) in [-1, 1].

    Learned policies read only ``step.observation``; oracle controllers may read the physics
    in the step and, through `reset`, the world's public planning API (`World.upcoming` and
    ``world.kinematics``), never its internals.
    """

    name: str

    def reset(self, world: World) -> None:
        """Called after ``world.reset()``, before the first `act` of an episode."""

    def act(self, step: WorldStep) -> np.ndarray:
        """Actions (B, D, 2) for the worlds in `step`."""
