"""Models augmented with physical effects from :mod:`jaxslip.vehicles.effects`."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from jaxslip.vehicles.base import VEHICLE_MODELS, AbstractVehicleModel
from jaxslip.vehicles.effects import AbstractEffect, LoadTransfer, LocalAdhesion
from jaxslip.vehicles.omni_robot import OmniRobot
from jaxslip.vehicles.single_wheel import SingleWheel

__all__ = ["AugmentedWheel", "AugmentedOmniRobot"]


def _check_effects(owner, effects):
    for i, e in enumerate(effects):
        if not isinstance(e, AbstractEffect):
            raise TypeError(
                f"{owner}.effects[{i}] must be a jaxslip.vehicles.effects effect, "
                f"got {type(e).__name__}"
            )


@VEHICLE_MODELS.register("augmented_wheel")
class AugmentedWheel(AbstractVehicleModel):
    """A :class:`SingleWheel` with effects added (rolling resistance, actuator lag, ...).

    State: the wheel's ``(x, v, theta, thetadot)`` followed by the effects' own states (in
    the order of ``effects``, e.g. ``tau_m`` of an actuator lag). Drivetrain effects act in
    the order listed, from the command to the wheel. With no effects it is the wheel itself.
    Fitted parameters are reached by dotted paths: ``base.curve.mu_peak``,
    ``effects.0.c_rr``.

    Fields:
        base: the wheel.
        effects: a tuple of :class:`~jaxslip.vehicles.effects.AbstractEffect`.
    """

    base: SingleWheel
    effects: tuple[AbstractEffect, ...] = ()

    def __check_init__(self):
        if not isinstance(self.base, SingleWheel):
            raise TypeError(f"AugmentedWheel.base must be a SingleWheel, got {type(self.base)}")
        _check_effects("AugmentedWheel", self.effects)

    @property
    def state_names(self) -> tuple[str, ...]:  # type: ignore[override]
        extra = []
        for i, e in enumerate(self.effects):
            extra += [f"{n}" if i == 0 else f"{n}_{i}" for n in e.state_names_]
        return (*self.base.state_names, *extra)

    @property
    def state_units(self) -> tuple[str, ...]:  # type: ignore[override]
        return (*self.base.state_units, *("N m",) * (self.num_states - 4))

    def vector_field(self, t, y, args):
        return self.base.augmented_terms(t, y, self.effects)[0]

    def default_initial_state(self) -> Float[Array, " s"]:
        tau0 = self.base.torque(jnp.asarray(0.0))
        extra = [e.initial_states(tau0) for e in self.effects]
        return jnp.concatenate([self.base.default_initial_state(), *extra])

    def outputs(self, t, y):
        _, sig = self.base.augmented_terms(t, y, self.effects)
        out = {
            "slip": sig["slip"],
            "mu": sig["mu"],
            "traction_force": sig["traction_force"],
            "torque": sig["torque"],
            "normal_load": sig["normal_load"],
            "resistance": sig["resistance"],
            "v_over_r": y[1] / sig["radius"],
        }
        measured = self.measure(dict(zip(self.state_names, y, strict=True)) | out)
        out.update({f"{k}_measured": v for k, v in measured.items()})
        return out

    def measure(self, channels: dict[str, Array]) -> dict[str, Array]:
        """What the sensors report for the given true channels (sensor effects applied)."""
        return _measure(self.effects, channels)

    def measured(self, ts: Float[Array, " n"], ys: Float[Array, "n s"]) -> dict[str, Array]:
        """Every state and output along a trajectory as the sensors report it."""
        outs = self.evaluate_outputs(ts, ys)
        true = {n: ys[:, i] for i, n in enumerate(self.state_names)}
        true.update({k: v for k, v in outs.items() if not k.endswith("_measured")})
        return jax.tree.map(jnp.asarray, self.measure(true))

    def output_units(self):
        return {**self.base.output_units(), "normal_load": "N", "resistance": "N"}

    def breakpoints(self):
        return self.base.breakpoints()


def _measure(effects, channels):
    out = {}
    for name, x in channels.items():
        for e in effects:
            x = e.measure(name, x)
        out[name] = x
    return out


@VEHICLE_MODELS.register("augmented_omni_robot")
class AugmentedOmniRobot(AbstractVehicleModel):
    """An :class:`OmniRobot` with effects added; usable open loop or as the plant of a
    :class:`~jaxslip.ClosedLoop` (a controller sees the *nominal* geometry and masses of
    ``base``: the effects are what the model-based law does not know about).

    State: the robot's, then the effects' own states (``num_states`` per wheel each, named
    ``<state><wheel>``, e.g. ``tau_m1..3``). Load transfer is not modelled for the robot
    yet (refused).

    Fields:
        base: the robot.
        effects: a tuple of :class:`~jaxslip.vehicles.effects.AbstractEffect`.
    """

    base: OmniRobot
    effects: tuple[AbstractEffect, ...] = ()

    def __check_init__(self):
        if not isinstance(self.base, OmniRobot):
            raise TypeError(f"AugmentedOmniRobot.base must be an OmniRobot, got {type(self.base)}")
        _check_effects("AugmentedOmniRobot", self.effects)
        for i, e in enumerate(self.effects):
            if isinstance(e, LocalAdhesion):
                raise ValueError(
                    f"AugmentedOmniRobot.effects[{i}]: local_adhesion is not modelled for the "
                    "robot yet (only for the single wheel)"
                )
            if isinstance(e, LoadTransfer):
                raise ValueError(
                    f"AugmentedOmniRobot.effects[{i}]: load_transfer is not modelled for the "
                    "robot yet (only for the single wheel)"
                )

    # What a controller asks of its plant (jaxslip.vehicles.AbstractOmniPlant's interface),
    # answered with the *nominal* robot: the effects are what the control law does not know.
    # (Delegated rather than inherited: equinox cannot override the AbstractOmniPlant
    # abstract fields with properties.)
    @property
    def torques(self):
        return self.base.torques

    def jacobian(self):
        return self.base.jacobian()

    def body_mass_matrix(self):
        return self.base.body_mass_matrix()

    def wheel_inertia_matrix(self):
        return self.base.wheel_inertia_matrix()

    def ideal_mass_matrix(self):
        return self.base.ideal_mass_matrix()

    def coriolis(self, V):
        return self.base.coriolis(V)

    def pose(self, y):
        return self.base.pose(y)

    def body_velocity(self, y):
        return self.base.body_velocity(y)

    def pose_rate(self, y):
        return self.base.pose_rate(y)

    def vector_field(self, t, y, args):
        tau = jnp.stack([s(t) for s in self.base.torques])
        return self.dynamics(t, y, tau)

    def breakpoints(self):
        return self.base.breakpoints()

    @property
    def state_names(self) -> tuple[str, ...]:  # type: ignore[override]
        extra = []
        for i, e in enumerate(self.effects):
            suffix = "" if i == 0 else f"_{i}"
            extra += [f"{n}{k}{suffix}" for n in e.state_names_ for k in (1, 2, 3)]
        return (*self.base.state_names, *extra)

    @property
    def state_units(self) -> tuple[str, ...]:  # type: ignore[override]
        n = len(self.state_names) - len(self.base.state_names)
        return (*self.base.state_units, *("N m",) * n)

    def wheel_rates(self, y):
        return self.base.wheel_rates(y)

    def dynamics(self, t, y, tau):
        return self.base.augmented_dynamics(t, y, tau, self.effects)[0]

    def kinetic_energy(self, y):
        return self.base.kinetic_energy(y)

    def rolling_state(self, pose, V, theta=None):
        tau0 = jnp.stack([s(jnp.asarray(0.0)) for s in self.base.torques])
        extra = [e.initial_states(tau0) for e in self.effects]
        return jnp.concatenate([self.base.rolling_state(pose, V, theta), *extra])

    def default_initial_state(self):
        return self.rolling_state(jnp.zeros(3), jnp.zeros(3))

    def outputs(self, t, y):
        tau = jnp.stack([s(t) for s in self.base.torques])
        _, sig = self.base.augmented_dynamics(t, y, tau, self.effects)
        out = {f"slip{i + 1}": sig["slips"][i] for i in range(3)}
        out.update({f"traction{i + 1}": sig["traction"][i] for i in range(3)})
        out.update({f"resistance{i + 1}": sig["resistance"][i] for i in range(3)})
        out["kinetic_energy"] = self.kinetic_energy(y)
        measured = _measure(self.effects, dict(zip(self.state_names, y, strict=True)))
        out.update({f"{k}_measured": v for k, v in measured.items()})
        return out

    def measured(self, ts: Float[Array, " n"], ys: Float[Array, "n s"]) -> dict[str, Array]:
        """Every state and output along a trajectory as the sensors report it."""
        outs = self.evaluate_outputs(ts, ys)
        true = {n: ys[:, i] for i, n in enumerate(self.state_names)}
        true.update({k: v for k, v in outs.items() if not k.endswith("_measured")})
        return jax.tree.map(jnp.asarray, _measure(self.effects, true))
