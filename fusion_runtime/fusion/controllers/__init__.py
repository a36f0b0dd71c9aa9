"""The four controllers of the paper (R1 corridor, R2 goal, R3 avoid, R4 wall) and their base."""

from fusion_runtime.fusion.controllers.avoid import AvoidController
from fusion_runtime.fusion.controllers.base import Controller, ControllerCommand, FuzzyR, Pose
from fusion_runtime.fusion.controllers.corridor import CorridorController
from fusion_runtime.fusion.controllers.goal import GoalController
from fusion_runtime.fusion.controllers.wall import WallController

__all__ = [
    "Controller",
    "ControllerCommand",
    "FuzzyR",
    "Pose",
    "CorridorController",
    "GoalController",
    "AvoidController",
    "WallController",
]
