"""The four controllers of the paper (R1 corridor, R2 goal, R3 avoid, R4 wall) and their base."""

from fusion_runtime.controllers.avoid import AvoidController
from fusion_runtime.controllers.base import Controller, ControllerCommand, Pose
from fusion_runtime.controllers.corridor import CorridorController
from fusion_runtime.controllers.goal import GoalController
from fusion_runtime.controllers.wall import WallController

__all__ = [
    "Controller",
    "ControllerCommand",
    "Pose",
    "CorridorController",
    "GoalController",
    "AvoidController",
    "WallController",
]
