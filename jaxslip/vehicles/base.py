"""The vehicle-model interface."""

from __future__ import annotations

import abc
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float, PyTree

from jaxslip._compiled import compiled
from jaxslip._precision import float64_mode
from jaxslip._registry import Registry

__all__ = ["AbstractVehicleModel", "VEHICLE_MODELS"]

VEHICLE_MODELS: Registry[type[AbstractVehicleModel]] = Registry("vehicle model")


class AbstractVehicleModel(eqx.Module):
    """A vehicle model: a diffrax vector field ``f(t, y, args)`` on a flat state vector.

    Subclasses define:

    * ``state_names`` (class variable): the name of each entry of the state ``y``;
    * :meth:`vector_field`: ``dy/dt`` at time ``t`` (s);
    * :meth:`default_initial_state`: the state a run starts from unless told otherwise;
    * optionally :meth:`outputs` (derived signals such as slip and traction force, for
      tables, plots and losses) and :meth:`breakpoints` (times where the inputs jump).
    """

    state_names: ClassVar[tuple[str, ...]]
    state_units: ClassVar[tuple[str, ...]]

    @abc.abstractmethod
    def vector_field(self, t: ArrayLike, y: Float[Array, " s"], args: PyTree) -> Float[Array, " s"]:
        """Time derivative of the state, in the state's units per second."""

    @abc.abstractmethod
    def default_initial_state(self) -> Float[Array, " s"]:
        """The initial state, shape ``(len(state_names),)``."""

    def outputs(self, t: ArrayLike, y: Float[Array, " s"]) -> dict[str, Float[Array, ""]]:
        """Derived signals at one time and state (scalars), by name. Default: none."""
        return {}

    def output_units(self) -> dict[str, str]:
        """Units of the signals of :meth:`outputs`."""
        return {}

    def output_names(self) -> tuple[str, ...]:
        """Names of the signals of :meth:`outputs` (traced on shapes only: nothing is
        evaluated)."""
        with float64_mode():
            y = jax.ShapeDtypeStruct((self.num_states,), jnp.float64)
            return tuple(jax.eval_shape(lambda y: self.outputs(0.0, y), y))

    def trajectory_units(self) -> dict[str, str]:
        """Unit of every state and output, by name (``""`` where an output has none)."""
        units = dict(zip(self.state_names, self.state_units, strict=True))
        known = self.output_units()
        units.update({k: known.get(k, "") for k in self.output_names()})
        return units

    def breakpoints(self) -> Float[Array, " k"]:
        """Times (s) at which the inputs are not smooth. Default: none."""
        return jnp.zeros((0,))

    def __call__(self, t: ArrayLike, y: Float[Array, " s"], args: PyTree = None):
        return self.vector_field(t, y, args)

    @compiled
    def evaluate_outputs(
        self, ts: Float[Array, " n"], ys: Float[Array, "n s"]
    ) -> dict[str, Float[Array, " n"]]:
        """:meth:`outputs` along a saved trajectory (vectorised over time)."""
        return jax.vmap(self.outputs)(jnp.asarray(ts), jnp.asarray(ys))

    @property
    def num_states(self) -> int:
        return len(self.state_names)
