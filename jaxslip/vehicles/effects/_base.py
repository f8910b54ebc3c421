"""The effect base class, its registry and the smoothing constants."""

from __future__ import annotations

from typing import Any, ClassVar

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from jaxslip._fields import concrete_value
from jaxslip._registry import Registry
from jaxslip.tires.traction import AbstractTractionCurve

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


def effect_id(effect: AbstractEffect | type[AbstractEffect]) -> str:
    """The registry id of an effect or effect class."""
    cls = effect if isinstance(effect, type) else type(effect)
    return EFFECTS.name_of(cls)


def list_effects() -> list[dict[str, Any]]:
    """Every registered effect's ``{id, description, kind, parameters, states}``."""
    return [EFFECTS[name].info() for name in EFFECTS.names()]
