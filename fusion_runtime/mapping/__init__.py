"""What the robot learns of the space around it while it drives: the sonar occupancy grid
(grid.py), started from the map when there is one, and routes planned on it out of a trap
(replanner.py) (docs/mapping.md)."""

from fusion_runtime.mapping.grid import SonarGrid
from fusion_runtime.mapping.replanner import GridReplanner, replanner_for

__all__ = ["GridReplanner", "SonarGrid", "replanner_for"]
