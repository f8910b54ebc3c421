"""Simulation entry points over diffrax.

:func:`simulate` solves one trajectory, :func:`simulate_batch` a batch of models stacked
along a leading axis (one compiled solve, its members vmapped in lockstep or in groups:
``SolverConfig.group_size``). Both return a :class:`Solution` with a
per-trajectory status, in the manner of ``diffrax.diffeqsolve``: a member whose solve
failed is reported (which member, which diffrax result) and its states are NaN, never
presented as valid, while the other members keep their results.

Compilation is keyed only on structure (the model's class and static fields, array
shapes, the solver configuration): new parameter values of the same shapes reuse the
compiled solve.
"""

from __future__ import annotations

import collections
import dataclasses
import functools
from typing import Any

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, ArrayLike, Bool, Float, Int, PyTree

from jaxslip._batching import map_members, vmap_skip_one
from jaxslip._fields import concrete_value
from jaxslip._precision import float64_mode, float64_solve_entry
from jaxslip.simulation.solvers import JAXSLIP_SOLVERS, LINEAR_SOLVERS, AbstractRosenbrock
from jaxslip.vehicles.base import AbstractVehicleModel

__all__ = [
    "SolverConfig",
    "Solution",
    "simulate",
    "simulate_batch",
    "stack_models",
    "solver_names",
    "TRACE_COUNTS",
]

TRACE_COUNTS: collections.Counter[str] = collections.Counter()
"""How often each compiled entry point has been traced (a test hook for recompilation)."""

_ADJOINTS = {
    "recursive_checkpoint": diffrax.RecursiveCheckpointAdjoint,
    "forward": diffrax.ForwardMode,
    "direct": diffrax.DirectAdjoint,
    "backsolve": diffrax.BacksolveAdjoint,
}
_ROOT_FINDERS = {
    "newton": optx.Newton,
    "chord": optx.Chord,
    "verychord": diffrax.VeryChord,
}


# The diffrax solvers that integrate a plain ODE term (SDE-only and IMEX solvers excluded).
_DIFFRAX_ODE_SOLVERS = (
    "Euler", "Heun", "Midpoint", "Ralston", "Bosh3", "Tsit5", "Dopri5", "Dopri8",
    "ReversibleHeun", "LeapfrogMidpoint", "ImplicitEuler", "Kvaerno3", "Kvaerno4", "Kvaerno5",
)  # fmt: skip


def solver_names() -> list[str]:
    """Names of the ODE solvers that :class:`SolverConfig` accepts: diffrax's, and
    jaxslip's own (:mod:`jaxslip.simulation.solvers`)."""
    return sorted([n for n in _DIFFRAX_ODE_SOLVERS if hasattr(diffrax, n)] + list(JAXSLIP_SOLVERS))


def _solver_class(name: str) -> type[diffrax.AbstractSolver]:
    return JAXSLIP_SOLVERS[name] if name in JAXSLIP_SOLVERS else getattr(diffrax, name)


@dataclasses.dataclass(frozen=True)
class SolverConfig:
    """How to integrate: a hashable, static description of the diffrax solve.

    Attributes:
        solver: name of a diffrax solver (see :func:`solver_names`). Default ``"Kvaerno5"``,
            an L-stable 5th-order ESDIRK: the slip equations are stiff near rolling.
        rtol, atol: tolerances of the adaptive (PID) step-size controller.
        max_steps: step budget per trajectory; exceeding it fails that trajectory only.
        dt0: initial step, s; ``None`` lets the controller choose.
        root_finder: Newton iteration of implicit solvers: ``"newton"`` (default; the shared
            notes measured 27x fewer steps than diffrax's default ``"verychord"`` here),
            ``"chord"`` or ``"verychord"``. Ignored by explicit solvers.
        adjoint: ``"recursive_checkpoint"`` (default; reverse-mode gradients with
            ``O(sqrt(max_steps))`` checkpoints), ``"forward"`` (a plain while loop: forward-mode
            or no differentiation, the cheapest forward solve; :func:`jaxslip.sweep` uses it),
            ``"direct"`` or ``"backsolve"``.
        pcoeff, icoeff: PID controller coefficients (``0, 1`` is an I-controller).
        linear_solver: for jaxslip's Rosenbrock solvers, ``"lu"``, ``"inverse"`` or
            ``"gauss_jordan"`` (see
            :class:`jaxslip.simulation.solvers.AbstractRosenbrock`).
        differentiate_jacobian: for jaxslip's Rosenbrock solvers: ``False`` holds each
            step's Jacobian constant under differentiation (derivatives 1.6-3x cheaper in
            forward mode, within 0.3 % of the exact ones at rtol 1e-6; see
            :class:`jaxslip.simulation.solvers.AbstractRosenbrock`). Default ``True`` (exact).
        unroll_stages: for jaxslip's Rosenbrock solvers: ``True`` writes each stage into the
            program instead of a loop over them: about twice the compile time, and faster
            steps (the 1024-member circle sweep 1.1-1.2x on one core, see
            ``experiments/bench_cpu_cores.py``); for long sweeps. Default ``False``.
        group_size: how many members of a batch step together in one vmapped loop, in
            :func:`simulate_batch` and a :func:`jaxslip.sweep` chunk (and what is built on
            them, such as :mod:`jaxslip.identification.loader_opt`); the groups run one
            after another in the same compiled program, a short last group filled with
            copies of its last member. Other batched solves (the tuning and fitting
            losses) vmap their members regardless. ``None`` (default): the whole batch in
            lockstep, every member taking as many steps as the slowest one. ``1`` suits
            models with costly steps whose members' step counts differ widely (the
            loader's 12-ride speed sweep on one core: 9.9 s against 22.5 s, see
            ``experiments/bench_loader.py``); small cheap models gain from lockstep (the
            circle sweep).
        checkpoints: for ``adjoint="recursive_checkpoint"``: how many steps the reverse
            pass keeps (diffrax's ``RecursiveCheckpointAdjoint(checkpoints)``); ``None``
            (default) keeps about ``sqrt(2 max_steps)`` and recomputes the others from
            them. The recomputation must repeat the forward pass bit for bit: where it does
            not (XLA options that compile the two copies of a step differently, such as
            ``--xla_backend_optimization_level=0``; nondeterministic reductions on a GPU)
            a recomputed step can take another step-size decision and the gradient comes
            out wrong (2.4 % on the loader's test ride through Tsit5 with that option)
            while forward mode stays right. ``checkpoints=max_steps`` stores every
            step (memory grows with ``max_steps``) and recomputes none. Ignored by the
            other adjoints.
    """

    solver: str = "Kvaerno5"
    rtol: float = 1e-6
    atol: float = 1e-8
    max_steps: int = 16384
    dt0: float | None = None
    root_finder: str = "newton"
    adjoint: str = "recursive_checkpoint"
    pcoeff: float = 0.0
    icoeff: float = 1.0
    linear_solver: str = "lu"
    differentiate_jacobian: bool = True
    unroll_stages: bool = False
    group_size: int | None = None
    checkpoints: int | None = None

    def __post_init__(self):
        if self.solver not in solver_names():
            raise ValueError(
                f"solver {self.solver!r} is not a diffrax ODE solver; allowed: "
                + ", ".join(solver_names())
            )
        for name in ("rtol", "atol"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be finite and > 0, got {v!r}")
        if not (isinstance(self.max_steps, int) and self.max_steps > 0):
            raise ValueError(f"max_steps must be a positive integer, got {self.max_steps!r}")
        for name, default in (
            ("group_size", "the whole batch in lockstep"),
            ("checkpoints", "diffrax's default"),
        ):
            v = getattr(self, name)
            if v is not None and not (isinstance(v, int) and not isinstance(v, bool) and v >= 1):
                raise ValueError(
                    f"{name} must be None ({default}) or a positive integer, got {v!r}"
                )
        if self.dt0 is not None and not (np.isfinite(self.dt0) and self.dt0 > 0):
            raise ValueError(f"dt0 must be None or finite and > 0, got {self.dt0!r}")
        if self.root_finder not in _ROOT_FINDERS:
            raise ValueError(
                f"root_finder {self.root_finder!r} unknown; allowed: {', '.join(_ROOT_FINDERS)}"
            )
        if self.linear_solver not in LINEAR_SOLVERS:
            raise ValueError(
                f"linear_solver {self.linear_solver!r} unknown; "
                f"allowed: {', '.join(LINEAR_SOLVERS)}"
            )
        if self.adjoint not in _ADJOINTS:
            raise ValueError(f"adjoint {self.adjoint!r} unknown; allowed: {', '.join(_ADJOINTS)}")
        # The Rosenbrock-only flags, each with the value that only those solvers accept.
        rosenbrock = issubclass(_solver_class(self.solver), AbstractRosenbrock)
        for name, special in (("differentiate_jacobian", False), ("unroll_stages", True)):
            value = getattr(self, name)
            if not isinstance(value, bool):
                raise ValueError(f"{name} must be True or False, got {value!r}")
            if value is special and not rosenbrock:
                raise ValueError(
                    f"{name}={special} needs one of jaxslip's Rosenbrock solvers "
                    f"({', '.join(JAXSLIP_SOLVERS)}), got solver {self.solver!r}"
                )

    def make_solver(self) -> diffrax.AbstractSolver:
        cls = _solver_class(self.solver)
        if issubclass(cls, AbstractRosenbrock):
            return cls(
                linear_solver=self.linear_solver,
                differentiate_jacobian=self.differentiate_jacobian,
                unroll_stages=self.unroll_stages,
            )
        if issubclass(cls, diffrax.AbstractImplicitSolver):
            root = diffrax.with_stepsize_controller_tols(_ROOT_FINDERS[self.root_finder])()
            return cls(root_finder=root)
        return cls()

    @property
    def adaptive(self) -> bool:
        """Whether the solver has an error estimate (else constant steps of ``dt0``)."""
        return issubclass(_solver_class(self.solver), diffrax.AbstractAdaptiveSolver)

    def make_controller(self, jump_ts: Array | None):
        if not self.adaptive:
            return diffrax.ConstantStepSize()
        pid = diffrax.PIDController(
            rtol=self.rtol, atol=self.atol, pcoeff=self.pcoeff, icoeff=self.icoeff
        )
        if jump_ts is None:
            return pid
        return diffrax.ClipStepSizeController(pid, jump_ts=jump_ts)

    def make_adjoint(self):
        if self.checkpoints is not None and self.adjoint == "recursive_checkpoint":
            return diffrax.RecursiveCheckpointAdjoint(
                checkpoints=min(self.checkpoints, self.max_steps)
            )
        return _ADJOINTS[self.adjoint]()


_RESULT_NAMES = {int(item._value): name for name, item in diffrax.RESULTS._name_to_item.items()}


class Solution(eqx.Module):
    """The result of :func:`simulate` or :func:`simulate_batch`.

    Attributes:
        ts: save times, s, shape ``(*batch, n)``.
        ys: states at ``ts``, shape ``(*batch, n, num_states)``; NaN for failed members.
        result: diffrax's result code per member (``diffrax.RESULTS``).
        num_steps, num_accepted_steps, num_rejected_steps: step counts per member.
        state_names: names of the state entries (static).
    """

    ts: Float[Array, "*batch n"]
    ys: Float[Array, "*batch n s"]
    result: diffrax.RESULTS
    num_steps: Int[Array, "*batch"]
    num_accepted_steps: Int[Array, "*batch"]
    num_rejected_steps: Int[Array, "*batch"]
    state_names: tuple[str, ...] = eqx.field(static=True)

    @property
    def ok(self) -> Bool[Array, "*batch"]:
        """Whether each member's solve succeeded."""
        return self.result == diffrax.RESULTS.successful

    def result_codes(self) -> np.ndarray:
        """diffrax result indices per member, as a NumPy integer array."""
        return np.asarray(self.result._value)

    def status_names(self) -> np.ndarray:
        """diffrax result names per member (``"successful"``, ``"max_steps_reached"``, ...)."""
        codes = self.result_codes()
        return np.vectorize(lambda c: _RESULT_NAMES[int(c)], otypes=[object])(codes)

    def failures(self) -> list[dict[str, Any]]:
        """One entry per failed member: its index, diffrax result name and message.

        The index is ``None`` for an unbatched solution (from :func:`simulate`).
        """
        codes = self.result_codes()
        out = []
        # np.nonzero refuses 0-d arrays: an unbatched solution is handled after the loop.
        failed = np.nonzero(codes != 0) if codes.ndim else ()
        for idx in zip(*failed, strict=True):
            code = int(codes[idx])
            out.append(
                {
                    "member": tuple(int(i) for i in idx) if codes.ndim > 1 else int(idx[0]),
                    "result": _RESULT_NAMES[code],
                    "message": diffrax.RESULTS._index_to_message[code],
                }
            )
        if codes.ndim == 0 and codes != 0:
            code = int(codes)
            out.append(
                {
                    "member": None,
                    "result": _RESULT_NAMES[code],
                    "message": diffrax.RESULTS._index_to_message[code],
                }
            )
        return out

    def to_xarray(self, model: AbstractVehicleModel | None = None, *, outputs: bool = True):
        """The solution as an ``xarray.Dataset``, units as attributes.

        Arguments:
            model: the model solved (batched like the solution for a batch), for the states'
                units and, with ``outputs``, the derived outputs (slip, traction, ...)
                evaluated along the trajectories. Without it the states carry no units.
            outputs: evaluate ``model.outputs`` along the saved trajectories.

        Returns:
            A Dataset with dims ``(member, time)`` (``member_0, member_1, ..., time`` for a
            batch of several dims; ``(time,)`` unbatched): one variable per state (and
            output), ``status`` (diffrax's result code, 0 = successful, with
            ``flag_values``/``flag_meanings``) and ``num_steps`` per member, coordinates
            ``time`` (s) and ``member`` (an index). Failed members' values are NaN.

        Raises:
            ValueError: the members were saved at different times (no shared ``time``
                coordinate); ``model`` does not match the solution's states.
        """
        import xarray as xr

        codes = self.result_codes()
        batch = codes.shape
        ts = np.asarray(self.ts).reshape(-1, np.shape(self.ts)[-1])
        ok = (codes == 0).reshape(-1)
        rows = ts[ok] if ok.any() else ts[:1]
        if not np.allclose(rows, rows[0], rtol=0, atol=0):
            raise ValueError(
                "the members were saved at different times: there is no shared time axis "
                "(simulate them with the same ts)"
            )
        t = rows[0] if ok.any() else ts[0]
        if len(batch) == 0:
            bdims: tuple[str, ...] = ()
        elif len(batch) == 1:
            bdims = ("member",)
        else:
            bdims = tuple(f"member_{i}" for i in range(len(batch)))
        dims = (*bdims, "time")
        units = {}
        if model is not None:
            if tuple(model.state_names) != tuple(self.state_names):
                raise ValueError(
                    f"the model's states {tuple(model.state_names)} are not the solution's "
                    f"{self.state_names}"
                )
            units = dict(zip(model.state_names, model.state_units, strict=True))
        ys = np.asarray(self.ys)
        data: dict[str, Any] = {
            name: (dims, ys[..., i], {"units": units[name]} if name in units else {})
            for i, name in enumerate(self.state_names)
        }
        if model is not None and outputs:
            with float64_mode():
                tg = jnp.asarray(t)
                fn = lambda m, y: m.evaluate_outputs(tg, y)  # noqa: E731
                for _ in bdims:
                    fn = eqx.filter_vmap(fn)
                outs = fn(model, jnp.asarray(ys))
            out_units = model.output_units()
            for name, v in outs.items():
                attrs = {"units": out_units[name]} if name in out_units else {}
                data[name] = (dims, np.asarray(v), attrs)
        names = self.status_names()
        present = sorted(set(zip(np.ravel(codes).tolist(), np.ravel(names).tolist(), strict=True)))
        data["status"] = (
            bdims,
            codes.astype(np.int16),
            {
                "long_name": "diffrax result code of the member's solve (0 = successful)",
                "flag_values": [c for c, _ in present],
                "flag_meanings": " ".join(n for _, n in present),
            },
        )
        data["num_steps"] = (bdims, np.asarray(self.num_steps).astype(np.int64), {})
        coords: dict[str, Any] = {"time": ("time", t, {"units": "s"})}
        coords.update({d: (d, np.arange(n)) for d, n in zip(bdims, batch, strict=True)})
        return xr.Dataset(data, coords=coords)

    def state(self, name: str) -> Float[Array, "*batch n"]:
        """The saved trajectory of one state entry, by name."""
        try:
            i = self.state_names.index(name)
        except ValueError:
            raise KeyError(f"no state {name!r}; states are {self.state_names}") from None
        return self.ys[..., i]


def _solve_one(model, y0, t0, t1, ts, args, config: SolverConfig, progress: bool):
    bps = model.breakpoints()
    jump_ts = bps if bps.shape[0] > 0 else None
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(model.vector_field),
        config.make_solver(),
        t0,
        t1,
        config.dt0,
        y0,
        args=args,
        saveat=diffrax.SaveAt(ts=ts),
        stepsize_controller=config.make_controller(jump_ts),
        adjoint=config.make_adjoint(),
        max_steps=config.max_steps,
        throw=False,
        progress_meter=diffrax.TqdmProgressMeter() if progress else diffrax.NoProgressMeter(),
    )
    ok = sol.result == diffrax.RESULTS.successful
    # A failed member's states are never presented as valid.
    ys = jnp.where(ok, sol.ys, jnp.nan)
    stats = sol.stats
    return Solution(
        # The requested save times, also for a failed member (diffrax pads them with inf).
        ts=jnp.asarray(ts, dtype=ys.dtype),
        ys=ys,
        result=sol.result,
        num_steps=stats["num_steps"],
        num_accepted_steps=stats["num_accepted_steps"],
        num_rejected_steps=stats["num_rejected_steps"],
        state_names=model.state_names,
    )


@eqx.filter_jit
def _solve_single(model, y0, t0, t1, ts, args, config, progress):
    TRACE_COUNTS["simulate"] += 1
    return _solve_one(model, y0, t0, t1, ts, args, config, progress)


@eqx.filter_jit
def _solve_batched(models, y0, y0_batched, t0, t1, ts, args, config, progress):
    TRACE_COUNTS["simulate_batch"] += 1
    fn = functools.partial(_solve_one, config=config, progress=progress)
    if config.group_size is None or config.group_size >= _batch_size(models):
        in_axes = (eqx.if_array(0), 0 if y0_batched else None, None, None, None, None)
        return vmap_skip_one(fn, in_axes)(models, y0, t0, t1, ts, args)
    arrays, static = eqx.partition(models, eqx.is_array)

    def one(xs):
        a, y = xs
        return fn(eqx.combine(a, static), y if y0_batched else y0, t0, t1, ts, args)

    return map_members(one, (arrays, y0 if y0_batched else None), config.group_size)


def _save_times(t0, t1, ts, n_save):
    if ts is None:
        if not (isinstance(n_save, int) and n_save >= 2):
            raise ValueError(f"n_save must be an integer >= 2, got {n_save!r}")
        return jnp.linspace(t0, t1, n_save)
    ts = jnp.asarray(ts, dtype=jnp.float64)
    if ts.ndim != 1:
        raise ValueError(f"ts must be 1-D, got shape {ts.shape}")
    return ts


def _check_times(t0, t1, ts=None):
    """Concrete (non-traced) times must be finite, ordered, and save times inside [t0, t1]."""
    a0, a1 = concrete_value(t0), concrete_value(t1)
    for name, a in (("t0", a0), ("t1", a1)):
        if a is not None and not np.all(np.isfinite(a)):
            raise ValueError(f"{name} must be finite, got {a.tolist()}")
    if a0 is None or a1 is None:
        return
    if not np.all(a1 > a0):
        raise ValueError(f"t1 must be > t0, got t0={a0}, t1={a1}")
    at = None if ts is None else concrete_value(ts)
    if at is not None and at.size and (at.min() < a0.min() or at.max() > a1.max()):
        raise ValueError(
            f"save times: saveat.ts must lie between t0 and t1 = [{a0}, {a1}], got ts in "
            f"[{at.min()}, {at.max()}]"
        )


@float64_solve_entry
def simulate(
    model: AbstractVehicleModel,
    y0: Float[ArrayLike, " s"] | None = None,
    *,
    t1: float | Float[ArrayLike, ""],
    t0: float | Float[ArrayLike, ""] = 0.0,
    ts: Float[ArrayLike, " n"] | None = None,
    n_save: int = 201,
    config: SolverConfig | None = None,
    args: PyTree = None,
    progress: bool = False,
) -> Solution:
    """Integrate one model from ``t0`` to ``t1`` (s).

    Arguments:
        model: any :class:`~jaxslip.vehicles.AbstractVehicleModel`.
        y0: initial state, shape ``(num_states,)``; default ``model.default_initial_state()``.
        t1, t0: end and start times, s.
        ts: save times, s, shape ``(n,)``; default ``n_save`` equally spaced times.
        config: a :class:`SolverConfig` (default: Kvaerno5 + Newton, rtol 1e-6, atol 1e-8).
        args: passed to the vector field.
        progress: show a tqdm progress bar over time.

    Returns:
        A :class:`Solution`. The solve does not raise on failure: check ``solution.ok``
        or ``solution.failures()``.
    """
    config = SolverConfig() if config is None else config
    _check_times(t0, t1, ts)
    t0 = jnp.asarray(t0, dtype=jnp.float64)
    t1 = jnp.asarray(t1, dtype=jnp.float64)
    ts = _save_times(t0, t1, ts, n_save)
    y0 = model.default_initial_state() if y0 is None else y0
    y0 = jnp.asarray(y0, dtype=jnp.float64)
    if y0.shape != (model.num_states,):
        raise ValueError(
            f"y0 must have shape ({model.num_states},) for states {model.state_names}, "
            f"got {y0.shape}"
        )
    return _solve_single(model, y0, t0, t1, ts, args, config, progress)


def _batch_size(models) -> int:
    leaves = [x for x in jax.tree.leaves(eqx.filter(models, eqx.is_array))]
    sizes = {np.shape(x)[0] if np.ndim(x) > 0 else None for x in leaves}
    if None in sizes or len(sizes) != 1:
        raise ValueError(
            "simulate_batch needs every array leaf of the models to share one leading batch "
            f"axis (use jaxslip.stack_models); leading sizes found: {sorted(map(str, sizes))}"
        )
    return sizes.pop()


@float64_solve_entry
def simulate_batch(
    models: AbstractVehicleModel,
    y0: Float[ArrayLike, "*b s"] | None = None,
    *,
    t1: float | Float[ArrayLike, ""],
    t0: float | Float[ArrayLike, ""] = 0.0,
    ts: Float[ArrayLike, " n"] | None = None,
    n_save: int = 201,
    config: SolverConfig | None = None,
    args: PyTree = None,
    progress: bool = False,
) -> Solution:
    """Integrate a batch of models in one compiled solve: all members vmapped in lockstep,
    or ``config.group_size`` at a time, the groups one after another (see
    :class:`SolverConfig`).

    Arguments:
        models: a model whose array leaves all carry a leading batch axis of size ``B``
            (build it with :func:`stack_models` or ``eqx.filter_vmap``).
        y0: shape ``(num_states,)`` (shared) or ``(B, num_states)``; default each member's
            ``default_initial_state()``.
        t1, t0, ts, n_save, config, args, progress: as :func:`simulate` (shared).

    Returns:
        A :class:`Solution` with a leading batch axis. Failed members have NaN states and
        are listed by ``solution.failures()``; the others are unaffected.
    """
    config = SolverConfig() if config is None else config
    _check_times(t0, t1, ts)
    batch = _batch_size(models)
    t0 = jnp.asarray(t0, dtype=jnp.float64)
    t1 = jnp.asarray(t1, dtype=jnp.float64)
    ts = _save_times(t0, t1, ts, n_save)
    n = models.num_states
    if y0 is None:
        y0 = eqx.filter_vmap(lambda m: m.default_initial_state())(models)
    y0 = jnp.asarray(y0, dtype=jnp.float64)
    if y0.shape == (n,):
        y0_batched = False
    elif y0.shape == (batch, n):
        y0_batched = True
    else:
        raise ValueError(f"y0 must have shape ({n},) or ({batch}, {n}), got {y0.shape}")
    return _solve_batched(models, y0, y0_batched, t0, t1, ts, args, config, progress)


def stack_models(models: list[AbstractVehicleModel] | tuple[AbstractVehicleModel, ...]):
    """Stack models of one structure along a new leading axis, for :func:`simulate_batch`.

    Every array leaf is stacked (NumPy leaves stay NumPy, keeping float64); static fields
    must agree.
    """
    if not models:
        raise ValueError("stack_models needs at least one model")
    parts = [eqx.partition(m, eqx.is_array) for m in models]
    statics = [s for _, s in parts]
    treedef = jax.tree.structure(statics[0])
    for i, s in enumerate(statics[1:], 1):
        if jax.tree.structure(s) != treedef or s != statics[0]:
            raise ValueError(f"model {i} differs in structure or static fields from model 0")

    def stack(*xs):
        if all(isinstance(x, np.ndarray) for x in xs):
            return np.stack(xs)
        return jnp.stack(xs)

    arrays = jax.tree.map(stack, *[a for a, _ in parts])
    return eqx.combine(arrays, statics[0])
