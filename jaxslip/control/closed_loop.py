"""Robot + controller + reference in one diffrax vector field."""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax.numpy as jnp

from jaxslip._numerics import safe_norm
from jaxslip.control.references import AbstractReference, Circle
from jaxslip.vehicles.base import VEHICLE_MODELS, AbstractVehicleModel
from jaxslip.vehicles.omni_robot import AbstractOmniPlant, rotation

if TYPE_CHECKING:  # control imports the plant models; only the annotation needs it here
    from jaxslip.control.laws import AbstractController

__all__ = ["ClosedLoop"]


@VEHICLE_MODELS.register("closed_loop")
class ClosedLoop(AbstractVehicleModel):
    """A plant under a controller tracking a reference.

    State: the plant's state followed by the controller's (e.g. PID integrators).

    Fields:
        plant: an :class:`~jaxslip.vehicles.OmniRobot` (with slip) or
            :class:`~jaxslip.vehicles.IdealOmniRobot`.
        controller: a :class:`~jaxslip.control.laws.AbstractController`.
        reference: a :class:`~jaxslip.control.references.AbstractReference`.
    """

    plant: AbstractOmniPlant
    controller: AbstractController
    reference: AbstractReference

    @property
    def state_names(self) -> tuple[str, ...]:  # type: ignore[override]
        return tuple(self.plant.state_names) + tuple(self.controller.state_names)

    @property
    def state_units(self) -> tuple[str, ...]:  # type: ignore[override]
        n = len(self.controller.state_names)
        return tuple(self.plant.state_units) + ("m s", "m s", "rad s")[:n]

    def split(self, y):
        """``(plant_state, controller_state)``."""
        n = len(self.plant.state_names)
        return y[:n], y[n:]

    def torques(self, t, y):
        """Wheel torques the controller applies at ``(t, y)``, N m, shape ``(3,)``."""
        yp, c = self.split(y)
        return self.controller.torque(t, self.plant, yp, self.reference(t), c)

    def vector_field(self, t, y, args):
        yp, c = self.split(y)
        ref = self.reference(t)
        tau = self.controller.torque(t, self.plant, yp, ref, c)
        return jnp.concatenate(
            [
                self.plant.dynamics(t, yp, tau),
                self.controller.state_derivative(t, self.plant, yp, ref, c),
            ]
        )

    def initial_state(
        self, start: str = "rest", offset=(0.0, 0.0, 0.0), t0: float = 0.0, speed_fraction=None
    ):
        """A start state on the reference at ``t0``.

        Arguments:
            start: ``"rest"`` (at the reference pose, not moving) or ``"on_reference"``
                (moving with the reference's velocity, wheels rolling without slip).
            offset: added to the pose, ``(dx, dy, dpsi)`` in (m, m, rad).
            t0: time of the reference to start from, s.
            speed_fraction: if given (dimensionless, may be traced), overrides ``start``:
                the robot starts rolling at this fraction of the reference velocity
                (``0`` is ``"rest"``, ``1`` is ``"on_reference"``).
        """
        if start not in ("rest", "on_reference"):
            raise ValueError(f"start must be 'rest' or 'on_reference', got {start!r}")
        xd, vd, _ = self.reference(t0)
        pose = xd + jnp.asarray(offset)
        if speed_fraction is None:
            speed_fraction = 0.0 if start == "rest" else 1.0
        V = speed_fraction * jnp.concatenate([rotation(pose[2]).T @ vd[:2], vd[2:3]])
        yp = self.plant.rolling_state(pose, V)
        return jnp.concatenate([yp, jnp.zeros(len(self.controller.state_names))])

    def default_initial_state(self):
        return self.initial_state("rest")

    def outputs(self, t, y):
        yp, c = self.split(y)
        ref = self.reference(t)
        tau = self.controller.torque(t, self.plant, yp, ref, c)
        pose = self.plant.pose(yp)
        err = ref[0] - pose
        out = dict(self.plant.outputs(t, yp))
        out.update({f"tau{i + 1}": tau[i] for i in range(3)})
        out.update({"x_ref": ref[0][0], "y_ref": ref[0][1], "psi_ref": ref[0][2]})
        out.update({"ex": err[0], "ey": err[1], "epsi": err[2]})
        # safe_norm: the error is exactly zero at a start on the reference, where a plain
        # sqrt would give a NaN gradient.
        out["tracking_error"] = safe_norm(err[:2])
        if isinstance(self.reference, Circle):
            d = pose[:2] - jnp.asarray(self.reference.center)
            out["radial_error"] = jnp.abs(self.reference.radius - safe_norm(d))
        return out

    def output_units(self) -> dict[str, str]:
        units = dict(self.plant.output_units())
        units |= {f"tau{i}": "N m" for i in (1, 2, 3)}
        units |= {"x_ref": "m", "y_ref": "m", "psi_ref": "rad", "ex": "m", "ey": "m",
                  "epsi": "rad", "tracking_error": "m"}  # fmt: skip
        if isinstance(self.reference, Circle):
            units["radial_error"] = "m"
        return units
