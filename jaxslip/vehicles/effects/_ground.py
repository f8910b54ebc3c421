"""Wheel, ground and body effects: radius error, load transfer, a shifted slip peak,
local adhesion, linear and quadratic drag, a ground slope."""

from __future__ import annotations

from typing import ClassVar

import jax.numpy as jnp
import numpy as np

from jaxslip._fields import ScalarLike, concrete_value, param
from jaxslip.tires.traction import AbstractTractionCurve
from jaxslip.vehicles.effects._base import (
    EFFECTS,
    STANDARD_GRAVITY,
    V_SMOOTH,
    AbstractEffect,
    _check,
    _Ranges,
)


@EFFECTS.register("radius_error")
class RadiusError(AbstractEffect):
    """The effective rolling radius differs from the nominal: ``r (1 + delta)``."""

    delta: ScalarLike = param(0.02)

    excitation: ClassVar[str] = (
        "free rolling at several speeds with both v and the wheel rate measured"
    )
    description: ClassVar[str] = "effective wheel-radius error: rolling radius r * (1 + delta)"
    neutral: ClassVar[dict[str, float]] = {"delta": 0.0}
    plausible: ClassVar[_Ranges] = {"delta": (-0.5, 0.5)}
    parameters: ClassVar[dict[str, str]] = {"delta": "1: relative radius error"}

    def __check_init__(self):
        d = concrete_value(self.delta)
        if d is not None and d.dtype != object and not np.all(np.abs(d) < 0.5):
            raise ValueError(f"RadiusError.delta must be in (-0.5, 0.5), got {d.tolist()}")

    def radius(self, r):
        return r * (1.0 + self.delta)


@EFFECTS.register("load_transfer")
class LoadTransfer(AbstractEffect):
    """Normal load changes with the body's acceleration: ``N = N_0 + k M a`` (``k`` = height
    of the centre of mass over the wheelbase, signed: > 0 for a wheel loaded when
    accelerating forward, e.g. a rear wheel)."""

    k: ScalarLike = param(0.2)
    mass: ScalarLike = param(2.0)

    excitation: ClassVar[str] = "hard acceleration and braking"
    description: ClassVar[str] = "normal-load transfer with acceleration: N = N0 + k * M * a"
    fixed: ClassVar[tuple[str, ...]] = ("mass",)
    neutral: ClassVar[dict[str, float]] = {"k": 0.0}
    plausible: ClassVar[_Ranges] = {"k": (-2.0, 2.0)}
    parameters: ClassVar[dict[str, str]] = {
        "k": "1: centre-of-mass height / wheelbase (signed)",
        "mass": "kg: the mass whose acceleration moves the load (fixed, not fitted)",
    }

    def __check_init__(self):
        _check("LoadTransfer", positive=("mass",), k=self.k, mass=self.mass)

    def load_transfer(self):
        return self.k * self.mass


class SlipScaledCurve(AbstractTractionCurve):
    """``mu(s) = base(s / scale)``: the base curve stretched in slip (peak at ``scale``
    times the base's peak slip, same peak friction)."""

    base: AbstractTractionCurve
    scale: ScalarLike = param(1.0)

    def __call__(self, slip):
        return self.base(slip / self.scale)

    def peak(self):
        mu, s = self.base.peak()
        return mu, s * self.scale


@EFFECTS.register("peak_slip_shift")
class PeakSlipShift(AbstractEffect):
    """The traction curve's shape is wrong: its peak sits at ``scale`` times the modelled
    peak slip (the curve stretched in slip, same peak friction)."""

    scale: ScalarLike = param(1.5)

    excitation: ClassVar[str] = "slip swept past the traction peak (spinning or locking the wheel)"
    description: ClassVar[str] = "wrong traction-curve shape: peak slip scaled by `scale`"
    neutral: ClassVar[dict[str, float]] = {"scale": 1.0}
    plausible: ClassVar[_Ranges] = {"scale": (0.1, 10.0)}
    parameters: ClassVar[dict[str, str]] = {"scale": "1: true / modelled slip at the peak"}

    def __check_init__(self):
        _check("PeakSlipShift", positive=("scale",), scale=self.scale)

    def curve(self, curve):
        return SlipScaledCurve(base=curve, scale=self.scale)


@EFFECTS.register("local_adhesion")
class LocalAdhesion(AbstractEffect):
    """Ground whose adhesion differs for a while (a wet or loose patch): the traction
    coefficient is multiplied by ``factor`` between ``t_on`` and ``t_off``::

        mu(t) = mu_curve(slip) (1 + (factor - 1) h(t)),
        h(t) = (tanh((t - t_on) / edge) - tanh((t - t_off) / edge)) / 2

    with smooth edges of ``edge`` seconds, so that the window's times can be fitted through
    the ODE. A local effect: the diagnosis fits it where its residuals are concentrated in
    a time window that no global effect explains
    (:func:`jaxslip.identification.diagnosis.fit_local_change`), not as a screened candidate."""

    factor: ScalarLike = param(1.0)
    t_on: ScalarLike = param(0.0)
    t_off: ScalarLike = param(1.0)
    edge: ScalarLike = param(0.02)

    screened: ClassVar[bool] = False
    fixed: ClassVar[tuple[str, ...]] = ("edge",)
    excitation: ClassVar[str] = "the run crossing the patch (a time window of the run)"
    description: ClassVar[str] = (
        "adhesion multiplied by `factor` between `t_on` and `t_off` (a patch of other ground)"
    )
    neutral: ClassVar[dict[str, float]] = {"factor": 1.0}
    plausible: ClassVar[_Ranges] = {"factor": (0.0, None)}
    parameters: ClassVar[dict[str, str]] = {
        "factor": "1: traction coefficient inside the window / outside",
        "t_on": "s: the window's start",
        "t_off": "s: the window's end",
        "edge": "s: the width of its smooth edges (held fixed)",
    }

    def __check_init__(self):
        _check(
            "LocalAdhesion", positive=("factor", "edge"), factor=self.factor, edge=self.edge,
            t_on=self.t_on, t_off=self.t_off,
        )  # fmt: skip

    def window(self, t):
        """``h(t)``: 1 inside the window, 0 outside, smooth edges."""
        return 0.5 * (
            jnp.tanh((t - self.t_on) / self.edge) - jnp.tanh((t - self.t_off) / self.edge)
        )

    def adhesion(self, t):
        return 1.0 + (self.factor - 1.0) * self.window(t)


@EFFECTS.register("linear_drag")
class LinearDrag(AbstractEffect):
    """Viscous damping of the body's motion, ``F = c_v v`` opposing it (soft ground, grass,
    a towed load in a fluid at low speed). While the wheel rolls (``v = r w``) it is the
    same resistance as :class:`ViscousBearingFriction` with ``b = c_v r^2`` (and on the
    robot, per wheel, a share of it): the two differ only while the wheels slip, where one
    acts on the body and the other on the wheel."""

    c_v: ScalarLike = param(0.1)

    excitation: ClassVar[str] = (
        "runs at several speeds with the wheel slipping (spin-up or braking past the "
        "traction peak): while it rolls, a force c_v v is the torque c_v r^2 w of a bearing"
    )
    description: ClassVar[str] = "linear drag: a force c_v * v opposing the motion"
    neutral: ClassVar[dict[str, float]] = {"c_v": 0.0}
    plausible: ClassVar[_Ranges] = {"c_v": (0.0, None)}
    parameters: ClassVar[dict[str, str]] = {"c_v": "N s/m: damping coefficient"}

    def __check_init__(self):
        _check("LinearDrag", nonneg=("c_v",), c_v=self.c_v)

    body_level: ClassVar[bool] = True

    def resistance(self, v, N):
        return self.c_v * v, 0.0

    def body_force(self, V, psi):
        return jnp.stack([-self.c_v * V[0], -self.c_v * V[1], 0.0 * V[2]])


@EFFECTS.register("quadratic_drag")
class QuadraticDrag(AbstractEffect):
    """Aerodynamic or fluid drag ``F = c_d v |v|`` opposing the motion."""

    c_d: ScalarLike = param(0.5)

    excitation: ClassVar[str] = "runs at several speeds (a force growing with v^2)"
    description: ClassVar[str] = "quadratic drag: a force c_d * v * |v| opposing the motion"
    neutral: ClassVar[dict[str, float]] = {"c_d": 0.0}
    plausible: ClassVar[_Ranges] = {"c_d": (0.0, None)}
    parameters: ClassVar[dict[str, str]] = {"c_d": "N s^2/m^2: drag coefficient"}

    def __check_init__(self):
        _check("QuadraticDrag", nonneg=("c_d",), c_d=self.c_d)

    body_level: ClassVar[bool] = True

    def resistance(self, v, N):
        # v |v| written as v sqrt(v^2 + eps^2): smooth at standstill.
        return self.c_d * v * jnp.sqrt(v**2 + V_SMOOTH**2), 0.0

    def body_force(self, V, psi):
        speed = jnp.sqrt(V[0] ** 2 + V[1] ** 2 + V_SMOOTH**2)
        return jnp.stack([-self.c_d * speed * V[0], -self.c_d * speed * V[1], 0.0 * V[2]])


@EFFECTS.register("ground_slope")
class GroundSlope(AbstractEffect):
    """The ground rises by ``angle`` along +x (world X for the robot): gravity pulls back
    with ``M g sin(angle)``
    (the load's ``cos`` factor is second order for small slopes and left out)."""

    angle: ScalarLike = param(0.05)
    mass: ScalarLike = param(2.0)
    gravity: ScalarLike = param(STANDARD_GRAVITY)

    excitation: ClassVar[str] = (
        "runs in both directions (a force that does not flip with the direction) and at rest"
    )
    description: ClassVar[str] = "ground slope: gravity component M g sin(angle) along the path"
    fixed: ClassVar[tuple[str, ...]] = ("mass", "gravity")
    neutral: ClassVar[dict[str, float]] = {"angle": 0.0}
    plausible: ClassVar[_Ranges] = {"angle": (-0.6, 0.6)}
    parameters: ClassVar[dict[str, str]] = {
        "angle": "rad: slope, positive uphill along +x",
        "mass": "kg: the mass on the slope (fixed, not fitted)",
        "gravity": "m/s^2 (fixed)",
    }

    def __check_init__(self):
        _check("GroundSlope", positive=("mass", "gravity"), angle=self.angle, mass=self.mass,
               gravity=self.gravity)  # fmt: skip

    body_level: ClassVar[bool] = True

    def resistance(self, v, N):
        return self.mass * self.gravity * jnp.sin(self.angle), 0.0

    def body_force(self, V, psi):
        # The ground rises along world +X: gravity pulls along world -X, seen in the body frame.
        f = -self.mass * self.gravity * jnp.sin(self.angle)
        return jnp.stack([f * jnp.cos(psi), -f * jnp.sin(psi), 0.0 * V[2]])
