"""Resistances and drivetrain effects: rolling resistance, bearing and Coulomb friction,
Stribeck friction, torque saturation and limit, actuator lag and rate limit."""

from __future__ import annotations

from typing import ClassVar

import jax.numpy as jnp

from jaxslip._fields import ScalarLike, param
from jaxslip._numerics import safe_div
from jaxslip.vehicles.effects._base import (
    EFFECTS,
    V_SMOOTH,
    W_SMOOTH,
    AbstractEffect,
    _check,
    _Ranges,
    _smooth_sign,
)


@EFFECTS.register("rolling_resistance")
class RollingResistance(AbstractEffect):
    """Rolling resistance ``F = c_rr N sign(v)`` opposing the motion."""

    c_rr: ScalarLike = param(0.02)

    excitation: ClassVar[str] = (
        "runs at several loads and both directions of motion (a force c_rr N that flips "
        "with the direction)"
    )
    description: ClassVar[str] = "rolling resistance: a force c_rr * N opposing the motion"
    neutral: ClassVar[dict[str, float]] = {"c_rr": 0.0}
    plausible: ClassVar[_Ranges] = {"c_rr": (0.0, 0.5)}
    parameters: ClassVar[dict[str, str]] = {"c_rr": "1: resistance per unit normal load"}

    def __check_init__(self):
        _check("RollingResistance", nonneg=("c_rr",), c_rr=self.c_rr)

    def resistance(self, v, N):
        return 0.0, self.c_rr * _smooth_sign(v, V_SMOOTH)


@EFFECTS.register("rolling_resistance_moment")
class RollingResistanceMoment(AbstractEffect):
    """Rolling resistance written as a moment on the wheel, ``My = -f N r sign(w)`` (the
    form of Pacejka's ``My``), where :class:`RollingResistance` writes it as a force on the
    body. At a constant normal load it is the same torque as
    :class:`CoulombDrivetrainFriction` with ``T_c = f N r``; it differs where the load
    changes (load transfer, slopes, payload)."""

    f: ScalarLike = param(0.02)

    excitation: ClassVar[str] = (
        "runs at several normal loads (payload, load transfer, slopes) at steady wheel "
        "rates: at a constant load it is indistinguishable from Coulomb drivetrain friction"
    )
    description: ClassVar[str] = (
        "rolling resistance as a wheel moment: -f * N * r * sign(wheel rate)"
    )
    neutral: ClassVar[dict[str, float]] = {"f": 0.0}
    plausible: ClassVar[_Ranges] = {"f": (0.0, 0.5)}
    parameters: ClassVar[dict[str, str]] = {"f": "1: moment per unit normal load and radius"}

    def __check_init__(self):
        _check("RollingResistanceMoment", nonneg=("f",), f=self.f)

    def wheel_moment(self, w, N, r):
        return self.f * N * r * _smooth_sign(w, W_SMOOTH)


@EFFECTS.register("viscous_bearing_friction")
class ViscousBearingFriction(AbstractEffect):
    """Viscous friction in the wheel bearing: a torque ``-b w`` on the wheel."""

    b: ScalarLike = param(0.01)

    excitation: ClassVar[str] = (
        "runs at several wheel rates, and spinning (wheel rate away from v / r)"
    )
    description: ClassVar[str] = "viscous bearing friction: a torque -b * wheel rate"
    neutral: ClassVar[dict[str, float]] = {"b": 0.0}
    plausible: ClassVar[_Ranges] = {"b": (0.0, None)}
    parameters: ClassVar[dict[str, str]] = {"b": "N m s/rad: viscous coefficient"}

    def __check_init__(self):
        _check("ViscousBearingFriction", nonneg=("b",), b=self.b)

    def drive(self, tau, w, z):
        return tau - self.b * w


@EFFECTS.register("coulomb_drivetrain_friction")
class CoulombDrivetrainFriction(AbstractEffect):
    """Dry (Coulomb) friction in the drivetrain: a torque ``-T_c sign(w)``."""

    T_c: ScalarLike = param(0.1)

    excitation: ClassVar[str] = (
        "slow runs and reversals of the wheel (a torque that flips with the wheel rate, "
        "independent of its size)"
    )
    description: ClassVar[str] = "Coulomb drivetrain friction: a torque -T_c * sign(wheel rate)"
    neutral: ClassVar[dict[str, float]] = {"T_c": 0.0}
    plausible: ClassVar[_Ranges] = {"T_c": (0.0, None)}
    parameters: ClassVar[dict[str, str]] = {"T_c": "N m: friction torque"}

    def __check_init__(self):
        _check("CoulombDrivetrainFriction", nonneg=("T_c",), T_c=self.T_c)

    def drive(self, tau, w, z):
        return tau - self.T_c * _smooth_sign(w, W_SMOOTH)


@EFFECTS.register("stribeck_friction")
class StribeckFriction(AbstractEffect):
    """Stribeck friction in the drivetrain: a torque on the wheel ::

        -(T_c + (T_s - T_c) exp(-(w / w_s)^2)) sign(w) - b w

    (N m, ``w`` the wheel rate in rad/s): the breakaway torque ``T_s`` at standstill falls
    to the Coulomb level ``T_c`` over the Stribeck rate ``w_s``, plus viscous friction
    ``b w``. ``sign`` is the smooth ``tanh(w / W_SMOOTH)`` of
    :class:`CoulombDrivetrainFriction`, so that at ``T_s = T_c`` it is Coulomb plus viscous
    friction (:class:`ViscousBearingFriction`), and it is absent at ``T_c = T_s = b = 0``
    (``w_s`` then has no effect)."""

    # The static Stribeck model with a Gaussian decay (exponent 2): B. Armstrong-Helouvry,
    # P. Dupont, C. Canudas de Wit, "A survey of models, analysis tools and compensation
    # methods for the control of machines with friction", Automatica 30(7), 1083-1138
    # (1994); also H. Olsson et al., "Friction models and friction compensation", Eur. J.
    # Control 4(3), 176-195 (1998).
    T_c: ScalarLike = param(0.1)
    T_s: ScalarLike = param(0.15)
    w_s: ScalarLike = param(0.1)
    b: ScalarLike = param(0.01)

    excitation: ClassVar[str] = (
        "slow runs through standstill and reversals of the wheel, from rest and at rates "
        "near w_s (the breakaway torque above the Coulomb level), and runs at several wheel "
        "rates (the viscous part)"
    )
    description: ClassVar[str] = (
        "Stribeck drivetrain friction: -(T_c + (T_s - T_c) exp(-(w/w_s)^2)) sign(w) - b w"
    )
    neutral: ClassVar[dict[str, float]] = {"T_c": 0.0, "T_s": 0.0, "w_s": 0.1, "b": 0.0}
    plausible: ClassVar[_Ranges] = {
        "T_c": (0.0, None),
        "T_s": (0.0, None),
        "w_s": (0.0, None),
        "b": (0.0, None),
    }
    restarts: ClassVar[tuple[dict[str, float], ...]] = ({"w_s": 1.0}, {"w_s": 10.0})
    special_cases: ClassVar[tuple[str, ...]] = (
        "coulomb_drivetrain_friction",
        "viscous_bearing_friction",
    )
    parameters: ClassVar[dict[str, str]] = {
        "T_c": "N m: Coulomb (sliding) friction torque",
        "T_s": "N m: static (breakaway) friction torque",
        "w_s": "rad/s: Stribeck rate, over which T_s falls to T_c",
        "b": "N m s/rad: viscous coefficient",
    }

    def __check_init__(self):
        _check("StribeckFriction", nonneg=("T_c", "T_s", "b"), positive=("w_s",), T_c=self.T_c,
               T_s=self.T_s, w_s=self.w_s, b=self.b)  # fmt: skip

    def friction(self, w):
        """The friction torque (N m, opposing ``w``) at wheel rate(s) ``w`` (rad/s)."""
        # w_s > 0 is checked; a traced w_s = 0 reads as the limit w_s -> 0 (Coulomb).
        decay = jnp.where(self.w_s > 0, jnp.exp(-(safe_div(w, self.w_s) ** 2)), 0.0)
        level = self.T_c + (self.T_s - self.T_c) * decay
        return level * _smooth_sign(w, W_SMOOTH) + self.b * w

    def drive(self, tau, w, z):
        return tau - self.friction(w)


@EFFECTS.register("torque_saturation")
class TorqueSaturation(AbstractEffect):
    """The actuator cannot exceed ``tau_max``: ``tau_max tanh(tau / tau_max)`` (smooth)."""

    tau_max: ScalarLike = param(1.0)

    excitation: ClassVar[str] = "commands near and above the actuator's limit"
    description: ClassVar[str] = "actuator torque saturation at +-tau_max (smooth tanh)"
    plausible: ClassVar[_Ranges] = {"tau_max": (0.0, None)}
    parameters: ClassVar[dict[str, str]] = {"tau_max": "N m: saturation torque"}
    # Absent at 1000x the largest command: tanh(1e-3) = 1e-3 (1 - 3e-7).
    command_scaled: ClassVar[dict[str, tuple[float, float]]] = {"tau_max": (0.8, 1e3)}

    def __check_init__(self):
        _check("TorqueSaturation", positive=("tau_max",), tau_max=self.tau_max)

    def drive(self, tau, w, z):
        return self.tau_max * jnp.tanh(tau / self.tau_max)


@EFFECTS.register("torque_limit")
class TorqueLimit(AbstractEffect):
    """A hard limit on the actuator's torque: the command clipped at ``+-tau_max`` (a
    drive's current limit), where :class:`TorqueSaturation` bends smoothly (``tanh``)
    before its limit."""

    tau_max: ScalarLike = param(1.0)

    excitation: ClassVar[str] = (
        "commands above the limit: a clip holds the torque flat at tau_max and passes "
        "smaller commands unchanged, where a smooth saturation already bends below it"
    )
    description: ClassVar[str] = "hard actuator torque limit: the command clipped at +-tau_max"
    plausible: ClassVar[_Ranges] = {"tau_max": (0.0, None)}
    parameters: ClassVar[dict[str, str]] = {"tau_max": "N m: torque limit"}
    command_scaled: ClassVar[dict[str, tuple[float, float]]] = {"tau_max": (0.8, 1e3)}

    def __check_init__(self):
        _check("TorqueLimit", positive=("tau_max",), tau_max=self.tau_max)

    def drive(self, tau, w, z):
        return jnp.clip(tau, -self.tau_max, self.tau_max)


@EFFECTS.register("actuator_lag")
class ActuatorLag(AbstractEffect):
    """First-order motor dynamics: the applied torque follows the command with time
    constant ``T``, ``dtau_m/dt = (tau - tau_m) / T``. Adds the state ``tau_m``; ``T = 0``
    is no lag (the command is applied, the state is unused)."""

    T: ScalarLike = param(0.05)

    excitation: ClassVar[str] = "fast torque steps (the response is delayed by T)"
    description: ClassVar[str] = "actuator lag: applied torque follows the command, time constant T"
    plausible: ClassVar[_Ranges] = {"T": (0.0, None)}
    parameters: ClassVar[dict[str, str]] = {"T": "s: motor time constant"}
    num_states: ClassVar[int] = 1
    state_names_: ClassVar[tuple[str, ...]] = ("tau_m",)

    def __check_init__(self):
        _check("ActuatorLag", nonneg=("T",), T=self.T)

    # T = 0 is no lag at all (the command passes, the state is frozen): exactly absent, and
    # no stiff 1/T mode. Double `where` so that the gradient stays finite there too.
    def drive(self, tau, w, z):
        return jnp.where(self.T > 0, z.reshape(jnp.shape(tau)), tau)

    def drive_rate(self, tau, z):
        on = self.T > 0
        T = jnp.where(on, self.T, 1.0)
        return jnp.where(on, (tau - z.reshape(jnp.shape(tau))) / T, 0.0).reshape(-1)

    def initial_states(self, tau0):
        return jnp.asarray(tau0).reshape(-1)


@EFFECTS.register("actuator_rate_limit")
class ActuatorRateLimit(AbstractEffect):
    """Slew-rate-limited actuator: the applied torque ``tau_r`` follows the command ``tau``
    as a first-order response with time constant ``T_f`` whose rate saturates at ``R`` ::

        dtau_r/dt = R tanh((tau - tau_r) / (R T_f))          (N m/s)

    (the smooth clip of :class:`TorqueSaturation`). A step smaller than ``R T_f`` follows
    ``(tau - tau_r) / T_f`` (an :class:`ActuatorLag` with ``T = T_f``); a larger one ramps
    at ``R`` and takes ``|step| / R`` s, a time growing with its size. Adds the state
    ``tau_r``. ``T_f = 0`` switches the effect off (the command is applied, the state is
    unused), the limit of ``R -> inf`` and ``T_f -> 0``: at a finite ``R``, ``T_f -> 0``
    is a hard rate limit, so ``T_f = 0`` stands for "absent" only with a high ``R``, as in
    :attr:`neutral`.

    ``T_min`` (s, held fixed) floors the small-signal time constant at
    ``sqrt(T_f^2 + T_min^2)`` while the effect is on: a fit on sampled data cannot resolve a
    bandwidth far above the logging rate, and without the floor a fit of data with no rate
    limit drives ``T_f`` to 1e-10 s at a finite ``R`` (a bang-bang rate limiter, stiff: 40 s
    of solves and an SVD that did not converge on 3 runs of 2000 samples, measured). The
    diagnosis sets it to a tenth of the command's sample interval; 0 (the default) is no
    floor."""

    # The rate limiter as a saturated first-order loop (bandwidth 1 / T_f, rate clipped at
    # R), the equivalent rate-limiter model of the pilot-induced-oscillation literature:
    # H. Duda, "Prediction of pilot-in-the-loop oscillations due to rate saturation",
    # J. Guidance, Control, and Dynamics (1997); the same law as
    # Modelica.Blocks.Nonlinear.SlewRateLimiter (dy/dt = clip((u - y) / Td, -R, R)), with
    # tanh for the clip.
    R: ScalarLike = param(10.0)
    T_f: ScalarLike = param(0.01)
    T_min: ScalarLike = param(0.0)

    excitation: ClassVar[str] = (
        "torque steps of several sizes: a large step ramps at R (a time growing with the "
        "step) where a small one passes almost unchanged; an actuator lag delays every step "
        "by the same time constant"
    )
    description: ClassVar[str] = (
        "actuator slew-rate limit: a big torque step ramps at R N m/s, a small one passes "
        "within T_f"
    )
    neutral: ClassVar[dict[str, float]] = {"R": 1e6, "T_f": 0.0}
    fixed: ClassVar[tuple[str, ...]] = ("T_min",)
    plausible: ClassVar[_Ranges] = {
        "R": (0.0, None),
        "T_f": (0.0, None),
    }
    special_cases: ClassVar[tuple[str, ...]] = ("actuator_lag",)  # R -> inf, T = T_f
    parameters: ClassVar[dict[str, str]] = {
        "R": "N m/s: largest rate of change of the applied torque",
        "T_f": "s: time constant of the response to small steps",
        "T_min": "s: floor of the small-signal time constant (fixed, not fitted)",
    }
    num_states: ClassVar[int] = 1
    state_names_: ClassVar[tuple[str, ...]] = ("tau_r",)

    def __check_init__(self):
        _check(
            "ActuatorRateLimit",
            positive=("R",),
            nonneg=("T_f", "T_min"),
            R=self.R,
            T_f=self.T_f,
            T_min=self.T_min,
        )

    # T_f = 0: the command passes and the state is frozen (exactly absent, no stiff 1/T_f
    # mode), as for ActuatorLag; double `where` and safe_div keep the gradient finite there
    # (and at a traced R = 0: a torque that cannot change).
    def drive(self, tau, w, z):
        return jnp.where(self.T_f > 0, z.reshape(jnp.shape(tau)), tau)

    def drive_rate(self, tau, z):
        on = self.T_f > 0
        T = jnp.hypot(jnp.where(on, self.T_f, 1.0), self.T_min)
        err = tau - z.reshape(jnp.shape(tau))
        rate = self.R * jnp.tanh(safe_div(err, self.R * T))
        return jnp.where(on, rate, 0.0).reshape(-1)

    def initial_states(self, tau0):
        return jnp.asarray(tau0).reshape(-1)
