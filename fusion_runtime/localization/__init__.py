"""Where the robot is on its map: sonar Monte Carlo localization (docs/localization.md).

field.py the map as distances to its lines; motion.py the odometry motion model; sensor.py
the likelihood-field and beam models of the sonar; particles.py the particle set;
localizer.py the localizer a mission or the service feeds after each cycle's command.
"""

from fusion_runtime.localization.localizer import (
    SonarLocalizer,
    compose,
    localizer_factory,
    origin_for,
)

__all__ = ["SonarLocalizer", "compose", "origin_for", "localizer_factory"]
