"""Controllers of Balakrishna & Ghosal, Sec. V: Cartesian PID (eq. (14)-(15)) and the
model-based (computed-torque) law on the ideal-rolling model (eq. (16)).

Gains are array leaves, per-axis diagonals over ``(x, y, psi)``: a scalar applies to all
three axes, a shape-``(3,)`` array sets each axis. Units: ``K_p`` in 1/s^2, ``K_v`` in 1/s
for the model-based law (it shapes an acceleration); for PID the gains turn errors into
forces (N/m, N s/m, N/(m s); N m/rad ... for ``psi``).

**Frames.** Eq. (14)-(16) write the control in the world frame and map it with
``[R]^{-T}``, whose ``[R]`` acts on *body*-frame velocities; the paper's runs keep
``psi ~ 0`` where the two frames coincide. With ``frame="body"`` (default) the world-frame
command is rotated into the body frame (and, for the model-based law, the rotation's
``psidot`` term is included), which is exact at any heading; ``frame="paper"`` applies
eq. (15)-(16) literally.
"""

from __future__ import annotations

import abc
from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from jaxslip._fields import ScalarLike, concrete_value, param
from jaxslip._linalg import solve_3x3
from jaxslip._registry import Registry
from jaxslip.vehicles.omni_robot import AbstractOmniPlant, rotation

__all__ = ["AbstractController", "CartesianPID", "ModelBased", "CONTROLLERS"]

CONTROLLERS: Registry[type[AbstractController]] = Registry("controller")

_FRAMES = ("body", "paper")


def _check_frame(owner, frame):
    if frame not in _FRAMES:
        raise ValueError(f"{owner}.frame must be one of {_FRAMES}, got {frame!r}")


def _check_gains(owner, nonnegative=(), **gains):
    """Gains must be scalars or per-axis ``(3,)`` arrays, positive (or >= 0 if listed)."""
    for name, g in gains.items():
        a = concrete_value(g)
        if a is None or a.dtype == object:
            continue
        if a.shape not in ((), (3,)):
            raise ValueError(f"{owner}.{name} must be a scalar or shape (3,), got {a.shape}")
        ok = (a >= 0) if name in nonnegative else (a > 0)
        if not (np.all(np.isfinite(a)) and np.all(ok)):
            rel = ">= 0" if name in nonnegative else "> 0"
            raise ValueError(f"{owner}.{name} must be finite and {rel}, got {a.tolist()}")


def _to_body(world_xy_psi, psi):
    """Rotate a world-frame ``(x, y, psi)`` vector into the body frame."""
    xy = rotation(psi).T @ world_xy_psi[:2]
    return jnp.concatenate([xy, world_xy_psi[2:3]])


class AbstractController(eqx.Module):
    """A control law: wheel torques from the plant state, the reference and its own state.

    ``state_names`` lists the controller's own states (e.g. PID integrators), which the
    closed loop appends to the plant's.
    """

    state_names: ClassVar[tuple[str, ...]] = ()

    @abc.abstractmethod
    def torque(
        self,
        t,
        plant: AbstractOmniPlant,
        y: Float[Array, " s"],
        reference: tuple[Float[Array, 3], Float[Array, 3], Float[Array, 3]],
        c: Float[Array, " k"],
    ) -> Float[Array, 3]:
        """Wheel torques, N m, shape ``(3,)``."""

    def state_derivative(self, t, plant, y, reference, c) -> Float[Array, " k"]:
        """Time derivative of the controller's own state. Default: no state."""
        return jnp.zeros((0,))


@CONTROLLERS.register("pid")
class CartesianPID(AbstractController):
    """Cartesian PID, eq. (14)-(15): ``F = K_v (Xdot_d - Xdot) + K_p (X_d - X) + K_i int(X_d - X)``,
    ``tau = [R]^{-T} F``.

    Fields:
        kp, kv, ki: gains (scalar or ``(3,)``); the paper's case 1 uses ``K_p = 15``,
            ``K_v = 2 sqrt(K_p)``, ``K_i = 0.10``.
        frame: ``"body"`` or ``"paper"`` (static; see the module docstring).

    State: the three integrals ``int (X_d - X) dt`` (m s, m s, rad s).
    """

    kp: ScalarLike = param(15.0)
    kv: ScalarLike = param(2.0 * 15.0**0.5)
    ki: ScalarLike = param(0.1)
    frame: str = eqx.field(default="body", static=True)

    state_names: ClassVar[tuple[str, ...]] = ("int_ex", "int_ey", "int_epsi")

    def __check_init__(self):
        _check_frame("CartesianPID", self.frame)
        _check_gains("CartesianPID", ("ki",), kp=self.kp, kv=self.kv, ki=self.ki)

    def force(self, plant, y, reference, c):
        """The Cartesian command ``F`` of eq. (14), world frame."""
        xd, vd, _ = reference
        e = xd - plant.pose(y)
        edot = vd - plant.pose_rate(y)
        return self.kv * edot + self.kp * e + self.ki * c  # eq. (14)

    def torque(self, t, plant, y, reference, c):
        F = self.force(plant, y, reference, c)
        if self.frame == "body":
            F = _to_body(F, plant.pose(y)[2])
        return solve_3x3(plant.jacobian().T, F)  # eq. (15)

    def state_derivative(self, t, plant, y, reference, c):
        return reference[0] - plant.pose(y)


@CONTROLLERS.register("model_based")
class ModelBased(AbstractController):
    """Computed torque on the ideal-rolling model, eq. (16): ``tau = alpha tau' + beta``,
    ``alpha = [R]^{-T} [M*]``, ``beta = [R]^{-T} psidot [Q] V``,
    ``tau' = Xddot_d + K_v (Xdot_d - Xdot) + K_p (X_d - X)``.

    The model's parameters (``[R]``, ``[M*]``, ``[Q]``) are taken from ``nominal`` if given
    (a model mismatch study), else from the plant being controlled.

    Fields:
        kp, kv: gains, 1/s^2 and 1/s (scalar or ``(3,)``). Table I: ``K_p`` 2 / 1 / 2,
            ``K_v = 2 sqrt(K_p)`` (critical damping of the error dynamics, eq. (17)).
        nominal: the ideal-rolling model used by the law, or ``None`` for the plant's.
        frame: ``"body"`` or ``"paper"`` (static).
    """

    kp: ScalarLike = param(2.0)
    kv: ScalarLike = param(2.0 * 2.0**0.5)
    nominal: AbstractOmniPlant | None = None
    frame: str = eqx.field(default="body", static=True)

    def __check_init__(self):
        _check_frame("ModelBased", self.frame)
        _check_gains("ModelBased", kp=self.kp, kv=self.kv)

    def desired_acceleration(self, plant, y, reference):
        """``tau'`` of eq. (16): the commanded world-frame acceleration."""
        xd, vd, ad = reference
        e = xd - plant.pose(y)
        edot = vd - plant.pose_rate(y)
        return ad + self.kv * edot + self.kp * e  # eq. (16)

    def torque(self, t, plant, y, reference, c):
        model = plant if self.nominal is None else self.nominal
        V = plant.body_velocity(y)
        a = self.desired_acceleration(plant, y, reference)
        if self.frame == "body":
            # Xddot = Rot(psi) (Vdot + psidot J V): invert it for the body-frame Vdot.
            psi = plant.pose(y)[2]
            a = _to_body(a, psi) - V[2] * jnp.stack([-V[1], V[0], jnp.zeros_like(V[0])])
        rhs = model.ideal_mass_matrix() @ a + model.coriolis(V)
        # A closed-form 3 x 3 solve: LAPACK's per-member call cost 3x the vector field.
        return solve_3x3(model.jacobian().T, rhs)  # eq. (16): alpha tau' + beta
