"""A library of named, parameterised physical effects that augment a vehicle model.

A model that misses a physical effect disagrees with measurement in a structured way; the
discrepancy workflow tests candidate effects from this library by adding them to the model
and refitting. Each effect is an :class:`AbstractEffect` with a registry ``id``, a one-line
physical ``description`` and array-leaf parameters (so a fit or a sweep over them never
recompiles), and acts through one or more *hooks* that the augmented models call:

======================  ==============================================================
hook                    meaning (identity by default)
======================  ==============================================================
``drive(tau, w, z)``    axle torque actually applied, from the commanded ``tau`` (N m),
                        the wheel rate ``w`` (rad/s) and the effect's own states ``z``
``drive_rate(tau, z)``  ``dz/dt`` of the effect's own states (e.g. motor lag)
``radius(r)``           the effective rolling radius, m
``curve(curve)``        the traction curve actually acting on the ground
``resistance(v, N)``    ``(F0, F1)``: a force opposing the motion ``F0 + F1 N`` (N, with
                        ``N`` the normal load) on the body, from its speed ``v`` (m/s)
``wheel_moment(w,N,r)``  a moment (N m) resisting the wheel's rotation, from its rate
                        ``w`` (rad/s), normal load ``N`` (N) and radius ``r`` (m)
``load_transfer()``     ``c`` (kg): the normal load grows by ``c a`` with the body's
                        acceleration ``a`` (m/s^2)
``adhesion(t)``         a factor on the traction coefficient at time ``t`` (s): ground
                        that changes along the run (single wheel only)
``measure(name, x)``    what a sensor reports for channel ``name`` of true value ``x``
======================  ==============================================================

Sign conventions: forward is +x; every resistance opposes the motion through a smooth
``tanh(v / v_smooth)`` (``v_smooth = 0.01 m/s``), so that values and gradients stay finite at
standstill (the same reason the slip is regularised). Saturation is smooth too
(``tau_max tanh(tau / tau_max)``).

:func:`list_effects` describes them all (``jaxslip effects`` prints it).
"""

# Submodules in this order: the registry (and ``list_effects``) lists effects in the
# order they register.
from jaxslip.vehicles.effects._base import (
    EFFECTS,
    PLAUSIBLE_Z,
    STANDARD_GRAVITY,
    V_SMOOTH,
    W_SMOOTH,
    AbstractEffect,
    effect_id,
    list_effects,
)
from jaxslip.vehicles.effects._discovered import DiscoveredTerms
from jaxslip.vehicles.effects._drive import (
    ActuatorLag,
    ActuatorRateLimit,
    CoulombDrivetrainFriction,
    RollingResistance,
    RollingResistanceMoment,
    StribeckFriction,
    TorqueLimit,
    TorqueSaturation,
    ViscousBearingFriction,
)
from jaxslip.vehicles.effects._ground import (
    GroundSlope,
    LinearDrag,
    LoadTransfer,
    LocalAdhesion,
    PeakSlipShift,
    QuadraticDrag,
    RadiusError,
    SlipScaledCurve,
)
from jaxslip.vehicles.effects._sensors import AbstractSensorEffect, SensorBias, SensorScale

__all__ = [
    "EFFECTS",
    "PLAUSIBLE_Z",
    "STANDARD_GRAVITY",
    "V_SMOOTH",
    "W_SMOOTH",
    "AbstractEffect",
    "AbstractSensorEffect",
    "LocalAdhesion",
    "RollingResistance",
    "ViscousBearingFriction",
    "CoulombDrivetrainFriction",
    "StribeckFriction",
    "TorqueSaturation",
    "ActuatorLag",
    "ActuatorRateLimit",
    "RadiusError",
    "LoadTransfer",
    "PeakSlipShift",
    "LinearDrag",
    "QuadraticDrag",
    "GroundSlope",
    "SensorBias",
    "SensorScale",
    "SlipScaledCurve",
    "RollingResistanceMoment",
    "TorqueLimit",
    "DiscoveredTerms",
    "effect_id",
    "list_effects",
]
