"""The three-omni-wheel robot of Balakrishna & Ghosal, with slip (eq. (5)-(11)) and with
ideal rolling (eq. (13)).

Frames: ``(X, Y, psi)`` is the pose of the body frame ``{G'}`` in the world (m, m, rad);
``V = (V_1, V_2, psidot)`` are the body-frame velocities (m/s, m/s, rad/s) along
``{G'}``'s axes, so ``(Xdot, Ydot) = Rot(psi) (V_1, V_2)``. As in the paper, the centre of
mass coincides with ``G'`` (``e_1 = e_2 = 0``) and the three wheels sit at the same distance
``L`` at 120 degrees.
"""

from __future__ import annotations

import abc
from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from jaxslip._fields import ScalarLike, check_positive, concrete_value, param
from jaxslip._linalg import solve_3x3
from jaxslip._precision import float_array
from jaxslip.tires.slip import DEFAULT_SLIP_EPS, wheel_slip
from jaxslip.tires.traction import AbstractTractionCurve, PiecewiseLinear
from jaxslip.vehicles.base import VEHICLE_MODELS, AbstractVehicleModel
from jaxslip.vehicles.inputs import AbstractSignal, Constant
from jaxslip.vehicles.single_wheel import STANDARD_GRAVITY

__all__ = ["omni_jacobian", "rotation", "OmniRobot", "IdealOmniRobot", "AbstractOmniPlant"]

_SQRT3_2 = np.sqrt(3.0) / 2.0


def omni_jacobian(L: ScalarLike, r: ScalarLike):
    """``[R]`` of eq. (5): wheel rates (rad/s) from body velocities, ``thetadot = [R] V``.

    ``L``: wheel distance from ``G'``, m; ``r``: wheel radius, m. Shape ``(3, 3)``.
    """
    L = jnp.asarray(L)
    one = jnp.ones_like(L)
    zero = jnp.zeros_like(L)
    rows = jnp.stack(
        [
            jnp.stack([zero, one, L]),
            jnp.stack([-_SQRT3_2 * one, -0.5 * one, L]),
            jnp.stack([_SQRT3_2 * one, -0.5 * one, L]),
        ]
    )
    return rows / jnp.asarray(r)  # eq. (5)


def rotation(psi):
    """Planar rotation matrix ``Rot(psi)``, shape ``(2, 2)``."""
    c, s = jnp.cos(psi), jnp.sin(psi)
    return jnp.array([[c, -s], [s, c]])


class AbstractOmniPlant(AbstractVehicleModel):
    """What a controller needs of a three-omni-wheel robot (slipping or ideal)."""

    L: eqx.AbstractVar[ScalarLike]
    radius: eqx.AbstractVar[ScalarLike]
    mass: eqx.AbstractVar[ScalarLike]
    inertia: eqx.AbstractVar[ScalarLike]
    wheel_inertia: eqx.AbstractVar[ScalarLike]
    torques: eqx.AbstractVar[tuple[AbstractSignal, AbstractSignal, AbstractSignal]]

    def jacobian(self):
        """``[R]`` of eq. (5), shape ``(3, 3)`` (rad/m in columns 1-2, m/m in column 3)."""
        return omni_jacobian(self.L, self.radius)

    def body_mass_matrix(self):
        """``[M] = diag(M_p, M_p, I_p)``, kg and kg m^2."""
        return jnp.diag(jnp.stack([self.mass, self.mass, self.inertia]))

    def wheel_inertia_matrix(self):
        """``[I] = diag(I_1, I_2, I_3)``, kg m^2."""
        return jnp.diag(jnp.broadcast_to(self.wheel_inertia, (3,)))

    def ideal_mass_matrix(self):
        """``[M*] = [M] + [R]^T [I] [R]``, eq. (13)."""
        R = self.jacobian()
        return self.body_mass_matrix() + R.T @ self.wheel_inertia_matrix() @ R

    def coriolis(self, V):
        """``psidot [Q] V`` with ``[Q] = [[0, -M_p, 0], [M_p, 0, 0], [0, 0, 0]]``, N and N m."""
        return self.mass * V[2] * jnp.stack([-V[1], V[0], jnp.zeros_like(V[0])])

    def pose(self, y):
        """``(X, Y, psi)``."""
        return y[0:3]

    def body_velocity(self, y):
        """``V = (V_1, V_2, psidot)``."""
        return y[3:6]

    def pose_rate(self, y):
        """``(Xdot, Ydot, psidot)`` in the world frame."""
        V = self.body_velocity(y)
        xy = rotation(y[2]) @ V[:2]
        return jnp.concatenate([xy, V[2:3]])

    def vector_field(self, t, y, args):
        """Open loop: the state derivative under the ``torques`` signals."""
        tau = jnp.stack([s(t) for s in self.torques])
        return self.dynamics(t, y, tau)

    def breakpoints(self):
        return jnp.concatenate([s.breakpoints() for s in self.torques])

    @abc.abstractmethod
    def dynamics(self, t, y, tau):
        """State derivative under wheel torques ``tau`` (N m, shape ``(3,)``)."""

    @abc.abstractmethod
    def kinetic_energy(self, y):
        """Kinetic energy, J (eq. (7))."""

    @abc.abstractmethod
    def rolling_state(self, pose, V, theta=None):
        """A state at ``pose`` moving with body velocity ``V`` without slip."""


def _check_plant(plant, **extra):
    """Checks shared by the plants: positive geometry and inertias, three torque signals."""
    name = type(plant).__name__
    check_positive(
        name,
        L=plant.L,
        radius=plant.radius,
        mass=plant.mass,
        inertia=plant.inertia,
        wheel_inertia=plant.wheel_inertia,
        **extra,
    )
    if len(plant.torques) != 3:
        raise ValueError(f"{name}.torques must hold 3 signals, got {len(plant.torques)}")


def _plant_init(self, L, radius, mass, inertia, wheel_inertia):
    self.L = L
    self.radius = radius
    self.mass = mass
    self.inertia = inertia
    self.wheel_inertia = wheel_inertia


@VEHICLE_MODELS.register("omni_robot")
class OmniRobot(AbstractOmniPlant):
    """Three-omni-wheel robot with wheel slip, eq. (5)-(11).

    State (12): ``X, Y, psi`` (m, m, rad), ``V_1, V_2, psidot`` (m/s, m/s, rad/s),
    ``theta_1..3`` (rad), ``thetadot_1..3`` (rad/s); 9 without the wheel angles.

    ``[M] Vdot + psidot [Q] V = r [R]^T F_t`` (eq. (10)), ``[I] thetaddot + r F_t = tau``
    (eq. (11)), with ``F_t,i = mu(lambda_i) N_i`` (eq. (4)) and ``lambda_i`` the slip of
    eq. (1) between ``thetadot_i`` and the ground speed ``([R] V)_i``.

    Fields:
        curve: traction curve ``mu(lambda)`` (any :class:`~jaxslip.AbstractTractionCurve`).
        torques: open-loop wheel torques, three signals (N m); ignored in closed loop.
        L: wheel distance from the centre, m (paper: 0.5).
        radius: wheel radius ``r``, m (paper: 0.1).
        mass: ``M_p``, kg (paper: 50).
        inertia: ``I_p`` about the vertical axis, kg m^2 (paper: 5).
        wheel_inertia: ``I_i`` per wheel, kg m^2, scalar or shape ``(3,)`` (paper: 2).
        wheel_loads: normal loads ``N_i``, N, shape ``(3,)``. Not given in the paper;
            default an equal split of ``M_p g``.
        slip_eps: slip regularisation, rad/s (see :mod:`jaxslip.tires.slip`).
        wheel_angles: keep ``theta_1..3`` in the state (static, default ``True``). They feed
            back into nothing, so ``False`` drops them (9 states instead of 12), which makes
            each implicit step cheaper (smaller Jacobian and LU) for sweeps.
    """

    curve: AbstractTractionCurve
    torques: tuple[AbstractSignal, AbstractSignal, AbstractSignal]
    L: ScalarLike = param()
    radius: ScalarLike = param()
    mass: ScalarLike = param()
    inertia: ScalarLike = param()
    wheel_inertia: ScalarLike = param()
    wheel_loads: ScalarLike = param()
    slip_eps: ScalarLike = param()

    wheel_angles: bool = eqx.field(static=True)

    @property
    def state_names(self) -> tuple[str, ...]:  # type: ignore[override]
        angles = ("theta1", "theta2", "theta3") if self.wheel_angles else ()
        return ("X", "Y", "psi", "V1", "V2", "psidot", *angles,
                "thetadot1", "thetadot2", "thetadot3")  # fmt: skip

    @property
    def state_units(self) -> tuple[str, ...]:  # type: ignore[override]
        angles = ("rad",) * 3 if self.wheel_angles else ()
        return ("m", "m", "rad", "m/s", "m/s", "rad/s", *angles, "rad/s", "rad/s", "rad/s")

    def __init__(
        self,
        curve: AbstractTractionCurve | None = None,
        torques: tuple[AbstractSignal, AbstractSignal, AbstractSignal] | None = None,
        L: ScalarLike = 0.5,
        radius: ScalarLike = 0.1,
        mass: ScalarLike = 50.0,
        inertia: ScalarLike = 5.0,
        wheel_inertia: ScalarLike = 2.0,
        wheel_loads: ScalarLike | None = None,
        slip_eps: ScalarLike = DEFAULT_SLIP_EPS,
        gravity: float = STANDARD_GRAVITY,
        wheel_angles: bool = True,
    ):
        self.curve = PiecewiseLinear(mu_peak=0.8) if curve is None else curve
        self.wheel_angles = bool(wheel_angles)
        self.torques = (Constant(0.0),) * 3 if torques is None else tuple(torques)
        _plant_init(self, L, radius, mass, inertia, wheel_inertia)
        if wheel_loads is None:
            m = float_array(mass)
            xp = np if isinstance(m, np.ndarray) else jnp
            wheel_loads = xp.ones(xp.shape(m) + (3,)) * (m[..., None] * gravity / 3.0)
        self.wheel_loads = wheel_loads
        self.slip_eps = slip_eps

    def __check_init__(self):
        _check_plant(self, slip_eps=self.slip_eps, wheel_loads=self.wheel_loads)
        loads = concrete_value(self.wheel_loads)
        if loads is not None and loads.dtype != object and loads.shape[-1:] != (3,):
            raise ValueError(
                f"OmniRobot.wheel_loads must have shape (3,), one load per wheel, got {loads.shape}"
            )

    def wheel_rates(self, y):
        """``thetadot_1..3`` of a state ``y`` (rad/s), or ``thetaddot`` of its derivative."""
        return y[9:12] if self.wheel_angles else y[6:9]

    def slips(self, y):
        """Per-wheel slip ``lambda_i`` (eq. (1)), dimensionless, shape ``(3,)``."""
        ground = self.jacobian() @ self.body_velocity(y)  # ([R] V)_i, rad/s
        return wheel_slip(ground, self.wheel_rates(y), self.slip_eps)

    def traction_forces(self, y):
        """``F_t,i = mu(lambda_i) N_i`` (eq. (4)), N, shape ``(3,)``."""
        return self.curve(self.slips(y)) * self.wheel_loads

    def dynamics(self, t, y, tau):
        V = self.body_velocity(y)
        F = self.traction_forces(y)
        R = self.jacobian()
        M = jnp.stack([self.mass, self.mass, self.inertia])
        Vdot = (self.radius * R.T @ F - self.coriolis(V)) / M  # eq. (10)
        thetaddot = (tau - self.radius * F) / jnp.broadcast_to(self.wheel_inertia, (3,))  # (11)
        angle_rates = [self.wheel_rates(y)] if self.wheel_angles else []
        return jnp.concatenate([self.pose_rate(y), Vdot, *angle_rates, thetaddot])

    def augmented_dynamics(self, t, y, tau, effects):
        """Eq. (10)-(11) with the hooks of ``effects`` (:mod:`jaxslip.vehicles.effects`) applied.

        ``y`` is the robot's state followed by the effects' own states (``num_states`` per
        wheel each, in the order of ``effects``); ``tau`` the commanded wheel torques, N m,
        shape ``(3,)``. Wheel-level resistances (rolling resistance) act at each contact
        against that wheel's ground speed ``r ([R] V)_i``, like the traction force;
        body-level ones (drag, slope) as a generalised force on ``V``. Returns
        ``(dy/dt, signals)`` (applied torques, slips, traction forces, resistances).
        """
        n = len(self.state_names)
        yr, z = y[:n], y[n:]
        V, w = self.body_velocity(yr), self.wheel_rates(yr)
        r, curve = self.radius, self.curve
        for e in effects:
            r, curve = e.radius(r), e.curve(curve)
        R = omni_jacobian(self.L, r)
        lam = wheel_slip(R @ V, w, self.slip_eps)  # eq. (1)
        N = self.wheel_loads
        F = curve(lam) * N  # eq. (4)
        v_contact = r * (R @ V)
        wheel_fx = [e for e in effects if not e.body_level]
        parts = [e.resistance(v_contact, N) for e in wheel_fx]
        F0 = sum(p[0] for p in parts) + jnp.zeros(3)
        F1 = sum(p[1] for p in parts) + jnp.zeros(3)
        resist = F0 + F1 * N
        Q = sum(e.body_force(V, yr[2]) for e in effects if e.body_level) + jnp.zeros(3)
        M = jnp.stack([self.mass, self.mass, self.inertia])
        Vdot = (r * R.T @ (F - resist) + Q - self.coriolis(V)) / M  # eq. (10) + effects
        rates, i = [], 0
        for e in effects:
            ze = z[i : i + 3 * e.num_states]
            rates.append(e.drive_rate(tau, ze))
            tau = e.drive(tau, w, ze)  # in the order listed: command -> ... -> wheel
            i += 3 * e.num_states
        moment = sum(e.wheel_moment(w, N, r) for e in effects) + jnp.zeros(3)
        thetaddot = (tau - r * F - moment) / jnp.broadcast_to(self.wheel_inertia, (3,))  # (11)
        angle_rates = [w] if self.wheel_angles else []
        dy = jnp.concatenate([self.pose_rate(yr), Vdot, *angle_rates, thetaddot, *rates])
        signals = {"torques": tau, "slips": lam, "traction": F, "resistance": resist}
        return dy, signals

    def default_initial_state(self):
        return jnp.zeros(len(self.state_names))

    def rolling_state(self, pose, V, theta=None):
        """A state at ``pose``, body velocity ``V``, rolling without slip (thetadot = [R] V)."""
        theta = [jnp.zeros(3) if theta is None else theta] if self.wheel_angles else []
        return jnp.concatenate([pose, V, *theta, self.jacobian() @ V])

    def kinetic_energy(self, y):
        V = self.body_velocity(y)
        w = self.wheel_rates(y)
        return 0.5 * (
            self.mass * (V[0] ** 2 + V[1] ** 2)
            + self.inertia * V[2] ** 2
            + jnp.sum(jnp.broadcast_to(self.wheel_inertia, (3,)) * w**2)
        )  # eq. (7)

    def outputs(self, t, y):
        lam = self.slips(y)
        mu = self.curve(lam)
        out = {f"slip{i + 1}": lam[i] for i in range(3)}
        out.update({f"traction{i + 1}": mu[i] * self.wheel_loads[..., i] for i in range(3)})
        out["kinetic_energy"] = self.kinetic_energy(y)
        return out

    def output_units(self) -> dict[str, str]:
        units = {f"slip{i}": "1" for i in (1, 2, 3)}
        units.update({f"traction{i}": "N" for i in (1, 2, 3)})
        units["kinetic_energy"] = "J"
        return units


@VEHICLE_MODELS.register("omni_robot_ideal")
class IdealOmniRobot(AbstractOmniPlant):
    """The same robot rolling without slip, eq. (13): ``[M*] Vdot + psidot [Q] V = [R]^T tau``.

    State (6): ``X, Y, psi, V_1, V_2, psidot``. Fields as :class:`OmniRobot`, without the
    traction curve, loads and slip regularisation.
    """

    torques: tuple[AbstractSignal, AbstractSignal, AbstractSignal]
    L: ScalarLike = param()
    radius: ScalarLike = param()
    mass: ScalarLike = param()
    inertia: ScalarLike = param()
    wheel_inertia: ScalarLike = param()

    state_names: ClassVar[tuple[str, ...]] = ("X", "Y", "psi", "V1", "V2", "psidot")
    state_units: ClassVar[tuple[str, ...]] = ("m", "m", "rad", "m/s", "m/s", "rad/s")

    def __init__(
        self,
        torques: tuple[AbstractSignal, AbstractSignal, AbstractSignal] | None = None,
        L: ScalarLike = 0.5,
        radius: ScalarLike = 0.1,
        mass: ScalarLike = 50.0,
        inertia: ScalarLike = 5.0,
        wheel_inertia: ScalarLike = 2.0,
    ):
        self.torques = (Constant(0.0),) * 3 if torques is None else tuple(torques)
        _plant_init(self, L, radius, mass, inertia, wheel_inertia)

    def __check_init__(self):
        _check_plant(self)

    def dynamics(self, t, y, tau):
        V = self.body_velocity(y)
        rhs = self.jacobian().T @ tau - self.coriolis(V)
        Vdot = solve_3x3(self.ideal_mass_matrix(), rhs)  # eq. (13)
        return jnp.concatenate([self.pose_rate(y), Vdot])

    def default_initial_state(self):
        return jnp.zeros(6)

    def rolling_state(self, pose, V, theta=None):
        """The state at ``pose`` and body velocity ``V`` (wheel angles are not states here)."""
        return jnp.concatenate([pose, V])

    def kinetic_energy(self, y):
        V = self.body_velocity(y)
        return 0.5 * V @ self.ideal_mass_matrix() @ V
