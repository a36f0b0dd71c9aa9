"""What the robot learns of the space around it while it drives: the sonar occupancy grid
(grid.py), started from the map when there is one (docs/mapping.md)."""

from fusion_runtime.mapping.grid import SonarGrid

__all__ = ["SonarGrid"]
