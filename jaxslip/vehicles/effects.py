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

from __future__ import annotations

from typing import Any, ClassVar

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from jaxslip._fields import ScalarLike, concrete_value, param
from jaxslip._numerics import safe_div
from jaxslip._registry import Registry
from jaxslip.tires.traction import AbstractTractionCurve

__all__ = [
    "EFFECTS",
    "AbstractEffect",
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

EFFECTS: Registry[type[AbstractEffect]] = Registry("effect")
"""Effects by id (``jaxslip effects`` lists them)."""

V_SMOOTH = 0.01
"""Speed scale of the smooth sign ``tanh(v / V_SMOOTH)`` of resistive forces, m/s."""

W_SMOOTH = 0.01
"""Rate scale of the smooth sign of Coulomb friction, rad/s."""

STANDARD_GRAVITY = 9.80665

_Ranges = dict[str, tuple[float | None, float | None]]

PLAUSIBLE_Z = 3.0
"""Standard errors by which a fitted parameter must lie outside its physical range to be
implausible (:meth:`AbstractEffect.implausible`)."""


def _smooth_sign(x, scale):
    return jnp.tanh(x / scale)


class AbstractEffect(eqx.Module):
    """A physical effect that augments a model (see the module docstring for the hooks).

    Class attributes (the registry name is its id, see :func:`effect_id`):
        description: one line of physics.
        parameters: parameter name -> ``"unit: meaning"``.
        num_states: states the effect adds to the model (appended after the model's).
        state_names_: names of those states.
        kind: ``"dynamics"`` (changes the motion) or ``"sensor"`` (changes only what is
            measured).
        fixed: parameters that describe the vehicle, not the effect (a mass): held fixed
            when the effect is fitted.
        neutral: parameter values at which the effect is absent (where one exists), the
            start of a screening fit: a nested model then starts at the baseline.
        body_level: a force on the whole body (drag, slope) rather than at each wheel
            (rolling resistance): on a multi-wheel body it acts through :meth:`body_force`.
        excitation: what a run must do to excite the effect (for identifiability reports).
        command_scaled: parameters with no neutral value that scale with the largest
            commanded torque: ``{name: (start, absent)}``, the multiples of it at which a
            screening fit starts and at which the effect is (numerically) absent.
        plausible: the physical range ``{name: (lo, hi)}`` of fitted parameters (``None``:
            unbounded on that side), in the parameter's units: a fit outside it is not this
            effect (a friction torque that drives the wheel, a drag that pushes), whatever
            it does to the residuals (:meth:`implausible`).

    Drivetrain hooks and states act per actuator: on the robot ``tau`` and ``w`` have shape
    ``(3,)`` and an effect's states are ``num_states`` per wheel.
    """

    description: ClassVar[str]
    parameters: ClassVar[dict[str, str]]
    num_states: ClassVar[int] = 0
    state_names_: ClassVar[tuple[str, ...]] = ()
    kind: ClassVar[str] = "dynamics"
    body_level: ClassVar[bool] = False
    fixed: ClassVar[tuple[str, ...]] = ()
    neutral: ClassVar[dict[str, float]] = {}
    excitation: ClassVar[str] = ""
    command_scaled: ClassVar[dict[str, tuple[float, float]]] = {}
    plausible: ClassVar[_Ranges] = {}
    restarts: ClassVar[tuple[dict[str, float], ...]] = ()
    """Other starts of a diagnosis refit that ends outside the :attr:`plausible` ranges:
    values of nonlinear parameters whose scale the data do not tell the first fit
    (Stribeck's ``w_s``); the others start from that fit's, moved into their ranges."""
    special_cases: ClassVar[tuple[str, ...]] = ()
    """Ids of the effects this one holds as a special case (Stribeck friction: Coulomb and
    viscous friction): fitting the runs alike, it is the same finding, not an alternative
    to them (the simpler is named)."""
    screened: ClassVar[bool] = True
    """Whether the diagnosis screens it as a candidate (a local effect, which needs a time
    window from the data, is fitted separately)."""

    @classmethod
    def fitted_parameters(cls) -> tuple[str, ...]:
        """The parameters a fit of this effect estimates (all but :attr:`fixed` ones and
        static fields such as a sensor's ``channel``)."""
        return tuple(p for p in cls.parameters if p not in cls.fixed and p != "channel")

    @classmethod
    def implausible(
        cls,
        values: dict[str, Any],
        standard_errors: dict[str, Any] | None = None,
        z: float = PLAUSIBLE_Z,
    ) -> list[str]:
        """Why fitted ``values`` (parameter name -> value, scalar or per actuator) are not
        this effect physically: each parameter outside its :attr:`plausible` range by more
        than ``z`` of its ``standard_errors`` (so that an effect the runs pin at a bound,
        a Stribeck friction with no viscous part, stays plausible). Empty if plausible."""
        out = []
        ses = standard_errors or {}
        for p, (lo, hi) in cls.plausible.items():
            if p not in values:
                continue
            v = np.asarray(values[p], dtype=float).ravel()
            se = np.broadcast_to(np.asarray(ses.get(p, 0.0), dtype=float).ravel(), v.shape)
            se = np.where(np.isfinite(se), se, 0.0)  # no error estimate: the value alone
            below = lo is not None and bool(np.any(v + z * se < lo))
            above = hi is not None and bool(np.any(v - z * se > hi))
            if below or above or not np.all(np.isfinite(v)):
                shown = ", ".join(f"{a:.4g} +- {b:.2g}" for a, b in zip(v, se, strict=True))
                rng = (
                    f"[{'-inf' if lo is None else f'{lo:g}'}, {'inf' if hi is None else f'{hi:g}'}]"
                )
                out.append(f"{cls.__name__}.{p} = {shown} outside its physical range {rng}")
        return out

    def drive(self, tau, w, z):
        """Applied axle torque(s), N m (same shape as ``tau``)."""
        return tau

    def drive_rate(self, tau, z):
        """Time derivative of the effect's own states (flat, like :meth:`initial_states`)."""
        return jnp.zeros((0,))

    def initial_states(self, tau0) -> Float[Array, " k"]:
        """The effect's states at the start, given the commanded torque ``tau0``."""
        return jnp.zeros((0,))

    def radius(self, r):
        return r

    def curve(self, curve: AbstractTractionCurve) -> AbstractTractionCurve:
        return curve

    def resistance(self, v, N) -> tuple[Any, Any]:
        return 0.0, 0.0

    def wheel_moment(self, w, N, r):
        """A moment resisting the wheel's rotation, N m (shape of ``w``), from the wheel
        rate ``w`` (rad/s), its normal load ``N`` (N) and rolling radius ``r`` (m); it
        enters the wheel's equation as ``J thetaddot = tau - r F - moment``."""
        return 0.0

    def load_transfer(self):
        return 0.0

    def adhesion(self, t):
        """Factor (1) on the traction coefficient at time ``t`` (s)."""
        return 1.0

    def body_force(self, V, psi):
        """On a vehicle body in the plane (the robot): the generalised force ``(F_1, F_2,
        M_z)`` in body coordinates (N, N, N m) from the body velocity ``V = (V_1, V_2,
        psidot)`` and heading ``psi`` (rad). Used instead of :meth:`resistance` by effects
        with ``body_level = True``."""
        return jnp.zeros(3)

    def measure(self, name: str, x):
        return x

    @classmethod
    def info(cls) -> dict[str, Any]:
        """``{id, description, kind, parameters}`` of this effect."""
        return {
            "id": effect_id(cls),
            "description": cls.description,
            "kind": cls.kind,
            "parameters": dict(cls.parameters),
            "states": list(cls.state_names_),
            "excitation": cls.excitation,
        }


def _check(owner, nonneg=(), positive=(), **values):
    for name, v in values.items():
        a = concrete_value(v)
        if a is None or a.dtype == object:
            continue
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{owner}.{name} must be finite, got {a.tolist()}")
        if name in positive and not np.all(a > 0):
            raise ValueError(f"{owner}.{name} must be > 0, got {a.tolist()}")
        if name in nonneg and not np.all(a >= 0):
            raise ValueError(f"{owner}.{name} must be >= 0, got {a.tolist()}")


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


class _SensorEffect(AbstractEffect):
    kind: ClassVar[str] = "sensor"


@EFFECTS.register("sensor_bias")
class SensorBias(_SensorEffect):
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
class SensorScale(_SensorEffect):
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


_WHEEL_TERMS = (
    "F: 1",
    "F: v",
    "F: v|v|",
    "F: sign(v)",
    "T: 1",
    "T: w",
    "T: w|w|",
    "T: sign(w)",
    "T: tau",
)
_ROBOT_TERMS = (
    "F1: V1",
    "F1: V1|V|",
    "F1: sign(V1)",
    "F2: V2",
    "F2: V2|V|",
    "F2: sign(V2)",
    "Mz: psidot",
    "Mz: sign(psidot)",
    "T: w",
    "T: w|w|",
    "T: sign(w)",
    "T: tau",
)


class DiscoveredTerms(AbstractEffect):
    """An *unnamed* effect: a sparse sum of library terms added to the body force and the
    wheel torque, found by sparse regression when no named effect explains a residual
    (:func:`jaxslip.identification.diagnosis.diagnose`). Not in :data:`EFFECTS`.

    Each term is ``"<target>: <function>"``: ``F`` (N, along the wheel's motion; the
    robot's ``F1``, ``F2`` body-frame forces and ``Mz`` moment, N m) or ``T`` (N m on each
    wheel's axle, added to the applied torque), of the speed ``v`` / body velocity ``V``
    (m/s, rad/s), the wheel rate ``w`` (rad/s) or the command ``tau`` (N m); ``|x|`` and
    ``sign`` are smooth (``sqrt(x^2 + eps^2)``, ``tanh``) as for the named effects.

    Fields:
        terms: the term names (static; see :meth:`library`).
        coefficients: one per term, shape ``(len(terms),)``, in the target's unit per
            unit of the function.
    """

    terms: tuple[str, ...] = eqx.field(static=True, default=_WHEEL_TERMS)
    coefficients: Float[Array, " k"] = eqx.field(converter=jnp.asarray, default=())

    description: ClassVar[str] = "unnamed: sparse library terms on the body force and wheel torque"
    parameters: ClassVar[dict[str, str]] = {"coefficients": "per term: see terms"}
    body_level: ClassVar[bool] = True

    def __check_init__(self):
        known = set(_WHEEL_TERMS) | set(_ROBOT_TERMS)
        bad = [t for t in self.terms if t not in known]
        if bad:
            raise ValueError(f"DiscoveredTerms.terms: unknown terms {bad}; allowed: "
                             f"{', '.join(sorted(known))}")  # fmt: skip
        c = concrete_value(self.coefficients)
        if c is not None and c.dtype != object and c.shape != (len(self.terms),):
            raise ValueError(
                f"DiscoveredTerms.coefficients must have shape ({len(self.terms)},) (one per "
                f"term), got {c.shape}"
            )

    @staticmethod
    def library(robot: bool) -> tuple[str, ...]:
        return _ROBOT_TERMS if robot else _WHEEL_TERMS

    @staticmethod
    def term_scales(model, data, terms) -> np.ndarray:
        """Coefficient magnitudes at which each term is about 1 % of the vehicle's force
        (``M g``) or torque scale (conditions the regression)."""
        m = float(np.asarray(model.mass))
        force = 0.01 * m * STANDARD_GRAVITY
        torque = force * float(np.asarray(model.radius))
        v = max((float(np.max(np.abs(np.asarray(x)))) for c, x in data.items()
                 if c in ("v", "V1", "V2")), default=1.0)  # fmt: skip
        w = max((float(np.max(np.abs(np.asarray(x)))) for c, x in data.items()
                 if c.startswith("thetadot")), default=1.0)  # fmt: skip
        out = []
        for t in terms:
            target, fn = t.split(": ")
            x = w if "w" in fn else v
            mag = {"1": 1.0, "tau": torque * 100}.get(fn, None)
            if mag is None:
                mag = 1.0 if "sign" in fn else (x**2 if "|" in fn else x)
            out.append((torque if target == "T" else force) / max(mag, 1e-6))
        return np.asarray(out)

    @staticmethod
    def formula(terms: list[dict[str, Any]]) -> str:
        by: dict[str, list[str]] = {}
        for t in terms:
            target, fn = t["term"].split(": ")
            c = t["coefficient"]
            by.setdefault(target, []).append(f"{c:+.4g}" + ("" if fn == "1" else f" {fn}"))
        return "; ".join(f"{k} += {' '.join(v)}" for k, v in by.items())

    def _sum(self, target, values):
        out = 0.0
        for k, t in enumerate(self.terms):
            tgt, fn = t.split(": ")
            if tgt == target:
                out = out + self.coefficients[k] * values[fn]
        return out

    @staticmethod
    def _fns(x, name, eps):
        return {name: x, f"{name}|{name}|": x * jnp.sqrt(x**2 + eps**2),
                f"sign({name})": jnp.tanh(x / eps)}  # fmt: skip

    def resistance(self, v, N):
        f = self._sum("F", {"1": 1.0, **self._fns(v, "v", V_SMOOTH)})
        return -f + 0.0 * v, 0.0

    def body_force(self, V, psi):
        speed = jnp.sqrt(V[0] ** 2 + V[1] ** 2 + V_SMOOTH**2)
        vals = {"V1": V[0], "V2": V[1], "psidot": V[2], "V1|V|": V[0] * speed,
                "V2|V|": V[1] * speed, "sign(V1)": jnp.tanh(V[0] / V_SMOOTH),
                "sign(V2)": jnp.tanh(V[1] / V_SMOOTH),
                "sign(psidot)": jnp.tanh(V[2] / W_SMOOTH)}  # fmt: skip
        return jnp.stack([self._sum(k, vals) + 0.0 * V[0] for k in ("F1", "F2", "Mz")])

    def drive(self, tau, w, z):
        vals = {"1": 1.0, "tau": tau, **self._fns(w, "w", W_SMOOTH)}
        return tau + self._sum("T", vals)


def effect_id(effect: AbstractEffect | type[AbstractEffect]) -> str:
    """The registry id of an effect or effect class."""
    cls = effect if isinstance(effect, type) else type(effect)
    return EFFECTS.name_of(cls)


def list_effects() -> list[dict[str, Any]]:
    """Every registered effect's ``{id, description, kind, parameters, states}``."""
    return [EFFECTS[name].info() for name in EFFECTS.names()]
