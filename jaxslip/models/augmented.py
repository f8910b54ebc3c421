"""Models augmented with physical effects from :mod:`jaxslip.effects`."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from ..effects import AbstractEffect
from .base import VEHICLE_MODELS, AbstractVehicleModel
from .single_wheel import SingleWheel

__all__ = ["AugmentedWheel"]


def _check_effects(owner, effects):
    for i, e in enumerate(effects):
        if not isinstance(e, AbstractEffect):
            raise TypeError(
                f"{owner}.effects[{i}] must be a jaxslip.effects effect, got {type(e).__name__}"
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
        effects: a tuple of :class:`~jaxslip.effects.AbstractEffect`.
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
        out = {}
        for name, x in channels.items():
            for e in self.effects:
                x = e.measure(name, x)
            out[name] = x
        return out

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
