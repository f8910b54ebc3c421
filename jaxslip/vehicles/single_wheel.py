"""The single wheel of Balakrishna & Ghosal, eq. (2)-(4), and its ideal-rolling counterpart."""

from __future__ import annotations

from typing import ClassVar

import jax.numpy as jnp

from jaxslip._fields import ScalarLike, check_positive, param
from jaxslip._precision import float_array
from jaxslip.tires.slip import DEFAULT_SLIP_EPS, wheel_slip
from jaxslip.tires.traction import AbstractTractionCurve, PiecewiseLinear
from jaxslip.vehicles.base import VEHICLE_MODELS, AbstractVehicleModel
from jaxslip.vehicles.inputs import AbstractSignal, Constant

__all__ = ["SingleWheel", "IdealRollingWheel", "STANDARD_GRAVITY"]

STANDARD_GRAVITY = 9.80665
"""m/s^2."""

_STATE = ("x", "v", "theta", "thetadot")
_UNITS = ("m", "m/s", "rad", "rad/s")


def _defaults(mass, radius, inertia, normal_load, gravity):
    m, r = float_array(mass), float_array(radius)
    if inertia is None:
        inertia = 0.5 * m * r**2  # solid disc: the paper gives no J_w
    if normal_load is None:
        normal_load = m * gravity  # the wheel carries only its own weight
    return inertia, normal_load


@VEHICLE_MODELS.register("single_wheel")
class SingleWheel(AbstractVehicleModel):
    """A wheel on flat ground with slip, eq. (2)-(4) of Balakrishna & Ghosal.

    State ``(x, v, theta, thetadot)`` in (m, m/s, rad, rad/s):

    ``M_w xddot = F_t``, ``J_w thetaddot = tau - F_t r`` (eq. (2)-(3)),
    ``F_t = mu(lambda) N`` (eq. (4)), ``lambda`` the slip of eq. (1), with the normal load
    ``N(t) = normal_load + load_change(t)``.

    Fields:
        curve: the traction curve ``mu(lambda)``.
        torque: axle torque ``tau(t)``, N m.
        mass: ``M_w``, kg (paper: 2.0).
        radius: ``r``, m (paper: 0.30).
        inertia: ``J_w``, kg m^2. Not given in the paper; default ``M_w r^2 / 2`` (a solid
            disc, 0.09 kg m^2 for the paper's wheel).
        normal_load: ``N``, N. Not given; default ``M_w g`` (the wheel's own weight).
        slip_eps: slip regularisation, rad/s (see :mod:`jaxslip.tires.slip`).
        load_change: a change of the normal load in time, N (default none): a rig that
            presses the wheel down harder or lighter during a run, a payload. Effects that
            scale with the load (rolling resistance, a rolling moment) follow it; a
            friction torque does not, which is how a run can tell them apart.

    The translational dynamics carry only the wheel's mass (eq. (2)): the load ``N`` is
    independent of it, as on a test rig that presses the wheel down.
    """

    curve: AbstractTractionCurve
    torque: AbstractSignal
    load_change: AbstractSignal
    mass: ScalarLike = param()
    radius: ScalarLike = param()
    inertia: ScalarLike = param()
    normal_load: ScalarLike = param()
    slip_eps: ScalarLike = param()

    state_names: ClassVar[tuple[str, ...]] = _STATE
    state_units: ClassVar[tuple[str, ...]] = _UNITS

    def __init__(
        self,
        curve: AbstractTractionCurve | None = None,
        torque: AbstractSignal | None = None,
        mass: ScalarLike = 2.0,
        radius: ScalarLike = 0.3,
        inertia: ScalarLike | None = None,
        normal_load: ScalarLike | None = None,
        slip_eps: ScalarLike = DEFAULT_SLIP_EPS,
        gravity: float = STANDARD_GRAVITY,
        load_change: AbstractSignal | None = None,
    ):
        self.curve = PiecewiseLinear(mu_peak=0.8) if curve is None else curve
        self.torque = Constant(0.0) if torque is None else torque
        self.load_change = Constant(0.0) if load_change is None else load_change
        self.mass = mass
        self.radius = radius
        self.inertia, self.normal_load = _defaults(mass, radius, inertia, normal_load, gravity)
        self.slip_eps = slip_eps

    def __check_init__(self):
        check_positive(
            "SingleWheel",
            mass=self.mass,
            radius=self.radius,
            inertia=self.inertia,
            slip_eps=self.slip_eps,
        )

    def slip(self, y):
        """Slip ``lambda`` of eq. (1) at state ``y``, dimensionless."""
        return wheel_slip(y[1] / self.radius, y[3], self.slip_eps)

    def load(self, t):
        """The normal load ``N(t) = normal_load + load_change(t)``, N."""
        return self.normal_load + self.load_change(t)

    def traction_force(self, t, y):
        """``F_t = mu(lambda) N(t)``, eq. (4), N."""
        return self.curve(self.slip(y)) * self.load(t)

    def vector_field(self, t, y, args):
        F = self.traction_force(t, y)
        tau = self.torque(t)
        return jnp.stack(
            [
                y[1],
                F / self.mass,  # eq. (2)
                y[3],
                (tau - F * self.radius) / self.inertia,  # eq. (2)-(3)
            ]
        )

    def augmented_terms(self, t, y, effects):
        """Eq. (2)-(4) with the hooks of ``effects`` (:mod:`jaxslip.vehicles.effects`) applied.

        ``y`` is the wheel's state followed by the effects' own states (in the order of
        ``effects``). Returns ``(dy/dt, signals)`` with the applied torque, the normal load,
        the slip, ``mu``, the traction force and the resistive force on the body.

        The normal load with load transfer is ``N = N0 + c a`` with the body's acceleration
        ``a = (mu N - F0 - F1 N) / M`` (``F0 + F1 N`` the resistances); both are linear in
        ``N``, so ``N = (N0 - c F0 / M) / (1 - c (mu - F1) / M)`` in closed form.
        """
        yw, z = y[:4], y[4:]
        v, w = yw[1], yw[3]
        r, curve = self.radius, self.curve
        for e in effects:
            r, curve = e.radius(r), e.curve(curve)
        lam = wheel_slip(v / r, w, self.slip_eps)  # eq. (1)
        mu = curve(lam)
        for e in effects:
            mu = mu * e.adhesion(t)
        N0 = self.load(t)
        parts = [e.resistance(v, N0) for e in effects]
        F0 = sum(p[0] for p in parts) + 0.0
        F1 = sum(p[1] for p in parts) + 0.0
        c = sum(e.load_transfer() for e in effects) + 0.0
        M = self.mass
        N = (N0 - c * F0 / M) / (1.0 - c * (mu - F1) / M)
        F = mu * N  # eq. (4)
        resist = F0 + F1 * N
        tau = self.torque(t)
        rates, i = [], 0
        for e in effects:
            ze = z[i : i + e.num_states]
            rates.append(e.drive_rate(tau, ze))
            tau = e.drive(tau, w, ze)  # in the order listed: command -> ... -> wheel
            i += e.num_states
        moment = sum(e.wheel_moment(w, N, r) for e in effects) + 0.0
        dy = jnp.concatenate(
            [jnp.stack([v, (F - resist) / M, w, (tau - F * r - moment) / self.inertia]), *rates]
        )  # eq. (2)-(3) plus resistances
        signals = {"torque": tau, "normal_load": N, "slip": lam, "mu": mu,
                   "traction_force": F, "resistance": resist, "radius": r}  # fmt: skip
        return dy, signals

    def default_initial_state(self):
        return jnp.zeros(4)

    def outputs(self, t, y):
        lam = self.slip(y)
        mu = self.curve(lam)
        return {
            "slip": lam,
            "mu": mu,
            "traction_force": mu * self.load(t),
            "torque": self.torque(t),
            "v_over_r": y[1] / self.radius,
        }

    def effective_parameters(self) -> dict[str, float]:
        """The parameters the dynamics use, defaults filled in: ``mass_kg``, ``radius_m``,
        ``inertia_kg_m2``, ``normal_load_N``, ``slip_eps_rad_s`` (scalar models only)."""
        return {
            "mass_kg": float(self.mass),
            "radius_m": float(self.radius),
            "inertia_kg_m2": float(self.inertia),
            "normal_load_N": float(self.normal_load),
            "slip_eps_rad_s": float(self.slip_eps),
        }

    def output_units(self):
        return {
            "slip": "1",
            "mu": "1",
            "traction_force": "N",
            "torque": "N m",
            "v_over_r": "rad/s",
        }

    def breakpoints(self):
        return jnp.concatenate(
            [
                jnp.atleast_1d(self.torque.breakpoints()),
                jnp.atleast_1d(self.load_change.breakpoints()),
            ]
        )


@VEHICLE_MODELS.register("single_wheel_ideal")
class IdealRollingWheel(AbstractVehicleModel):
    """The same wheel rolling without slip, ``v = r thetadot``: the slip-free reference.

    ``(J_w + M_w r^2) thetaddot = tau``; the traction force this needs is
    ``F_t = M_w r thetaddot``. Same state and fields as :class:`SingleWheel` (without the
    traction curve and load).
    """

    torque: AbstractSignal
    mass: ScalarLike = param()
    radius: ScalarLike = param()
    inertia: ScalarLike = param()

    state_names: ClassVar[tuple[str, ...]] = _STATE
    state_units: ClassVar[tuple[str, ...]] = _UNITS

    def __init__(
        self,
        torque: AbstractSignal | None = None,
        mass: ScalarLike = 2.0,
        radius: ScalarLike = 0.3,
        inertia: ScalarLike | None = None,
    ):
        self.torque = Constant(0.0) if torque is None else torque
        self.mass = mass
        self.radius = radius
        self.inertia, _ = _defaults(mass, radius, inertia, 0.0, 0.0)

    def vector_field(self, t, y, args):
        acc = self.torque(t) / (self.inertia + self.mass * self.radius**2)
        return jnp.stack([y[1], self.radius * acc, y[3], acc])

    def default_initial_state(self):
        return jnp.zeros(4)

    def outputs(self, t, y):
        acc = self.torque(t) / (self.inertia + self.mass * self.radius**2)
        return {
            "traction_force": self.mass * self.radius * acc,
            "torque": self.torque(t),
            "v_over_r": y[1] / self.radius,
        }

    def breakpoints(self):
        return self.torque.breakpoints()
