"""Sensor effects: a bias or a scale error on a measured channel."""

from __future__ import annotations

from typing import ClassVar

import equinox as eqx

from jaxslip._fields import ScalarLike, param
from jaxslip.vehicles.effects._base import (
    EFFECTS,
    AbstractEffect,
    _check,
    _Ranges,
)


class AbstractSensorEffect(AbstractEffect):
    """An effect on what a sensor reports for one measured ``channel``, not on the
    physics."""

    kind: ClassVar[str] = "sensor"


@EFFECTS.register("sensor_bias")
class SensorBias(AbstractSensorEffect):
    """A sensor reads its channel plus a constant ``bias`` (in the channel's units)."""

    bias: ScalarLike = param(0.0)
    channel: str = eqx.field(default="v", static=True)

    excitation: ClassVar[str] = "standstill (the channel reads the bias at zero)"
    description: ClassVar[str] = "sensor bias: channel reads x + bias"
    neutral: ClassVar[dict[str, float]] = {"bias": 0.0}
    parameters: ClassVar[dict[str, str]] = {
        "bias": "channel units: offset",
        "channel": "name of the measured channel (static)",
    }

    def __check_init__(self):
        _check("SensorBias", bias=self.bias)

    def measure(self, name, x):
        return x + self.bias if name == self.channel else x


@EFFECTS.register("sensor_scale")
class SensorScale(AbstractSensorEffect):
    """A sensor reads its channel times ``1 + scale_error``."""

    scale_error: ScalarLike = param(0.0)
    channel: str = eqx.field(default="v", static=True)

    excitation: ClassVar[str] = (
        "runs at several magnitudes of the channel (an error proportional to it)"
    )
    description: ClassVar[str] = "sensor scale error: channel reads x * (1 + scale_error)"
    neutral: ClassVar[dict[str, float]] = {"scale_error": 0.0}
    plausible: ClassVar[_Ranges] = {"scale_error": (-0.5, 0.5)}
    parameters: ClassVar[dict[str, str]] = {
        "scale_error": "1: relative gain error",
        "channel": "name of the measured channel (static)",
    }

    def __check_init__(self):
        _check("SensorScale", scale_error=self.scale_error)

    def measure(self, name, x):
        return x * (1.0 + self.scale_error) if name == self.channel else x
