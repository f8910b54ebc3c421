"""Sensing: EERUF ultrasonic firing (Borenstein & Koren) and obstacle avoidance on the robot.
Imports the simulation, vehicle and tire layers, never identification or the CLI."""

from . import avoidance, sonar

__all__ = ["avoidance", "sonar"]
