"""Error-dynamics analysis of the model-based controller, Balakrishna & Ghosal eq. (17)-(22).

Under the model-based law of eq. (16) the tracking error ``E = X_d - X`` obeys

``Eddot + K_v Edot + K_p E = f_d(t)`` (eq. (17)),

where the disturbance ``f_d`` is the difference between the acceleration the law commands
(``tau'``) and the one the slipping robot achieves. With ``Y = (E, Edot)``,
``Ydot = -[A] Y + D``, ``[A] = [[0, -I], [K_p, K_v]]``, ``D = (0, f_d)`` (eq. (19)), and the
Lyapunov function ``Y^T Y / 2`` decreases while ``||Y|| > ||[A]^{-1} D||`` (eq. (21)); since
``[A]^{-1} D = (K_p^{-1} f_d, 0)`` this bound is ``||K_p^{-1} f_d||``.

``f_d`` is computed here as ``tau' - Xddot`` along a simulated run (exact in any frame), and
also by the closed form of eq. (18), which holds in the paper's frame (``psi = 0``); the
two agree when the heading stays at zero (checked in the tests).

Eq. (22), the traction force for zero disturbance, follows from setting eq. (18) to zero:
``r [R]^T F_t = C - Delta^{-1} [M*]^{-1} [R]^T [I] thetaddot`` with
``Delta = [M*]^{-1} - [M]^{-1}`` and ``C = psidot [Q] V``. (As printed, eq. (22) applies
``Delta^{-1}`` after ``[R]^{-T}``; ``Delta`` acts on body coordinates, so it is applied
before the map to wheel forces here.) ``thetaddot`` is the wheels' actual acceleration in
the run, as in the paper.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Bool, Float

from jaxslip._precision import float64_entry
from jaxslip.control.closed_loop import ClosedLoop
from jaxslip.control.laws import ModelBased
from jaxslip.vehicles.omni_robot import OmniRobot, rotation

if TYPE_CHECKING:
    import xarray as xr

__all__ = [
    "ERROR_DYNAMICS_FIGURES",
    "ERROR_DYNAMICS_UNITS",
    "error_dynamics",
    "error_dynamics_dataset",
    "error_dynamics_figures",
]


def _one(model: ClosedLoop, t, y):
    plant = model.plant
    ctrl = model.controller
    yp, _ = model.split(y)
    ref = model.reference(t)
    tau = ctrl.torque(t, plant, yp, ref, jnp.zeros(0))
    dy = plant.dynamics(t, yp, tau)
    V = plant.body_velocity(yp)
    Vdot = dy[3:6]
    psi = yp[2]
    # World-frame acceleration: Xddot = Rot(psi) (Vdot + psidot J V).
    acc_xy = rotation(psi) @ (Vdot[:2] + V[2] * jnp.stack([-V[1], V[0]]))
    xddot = jnp.concatenate([acc_xy, Vdot[2:3]])
    tau_prime = ctrl.desired_acceleration(plant, yp, ref)
    f_d = tau_prime - xddot  # eq. (17)

    R = plant.jacobian()
    M = plant.body_mass_matrix()
    Ms = plant.ideal_mass_matrix()
    Iw = plant.wheel_inertia_matrix()
    C = plant.coriolis(V)
    F = plant.traction_forces(yp)
    thetaddot = plant.wheel_rates(dy)  # the thetadot slots of dy/dt
    Ms_inv = jnp.linalg.inv(Ms)
    M_inv = jnp.linalg.inv(M)
    Delta = Ms_inv - M_inv
    f_d_eq18 = (
        Ms_inv @ R.T @ Iw @ thetaddot + Delta @ (plant.radius * R.T @ F) - Delta @ C
    )  # eq. (18)
    kp = jnp.broadcast_to(ctrl.kp, (3,))
    bound = jnp.linalg.norm(f_d / kp)  # ||[A]^{-1} D||, eq. (21)
    e = ref[0] - plant.pose(yp)
    edot = ref[1] - plant.pose_rate(yp)
    y_norm = jnp.sqrt(e @ e + edot @ edot)
    body_force = C - jnp.linalg.solve(Delta, Ms_inv @ R.T @ Iw @ thetaddot)
    F_req = jnp.linalg.solve(R.T, body_force) / plant.radius  # eq. (22)
    _, mu_peak = plant.curve.peak()
    available = mu_peak * plant.wheel_loads
    return {
        "f_d": f_d,
        "f_d_eq18": f_d_eq18,
        "lyapunov_bound": bound,
        "error_norm": y_norm,
        "required_traction": F_req,
        "actual_traction": F,
        "available_traction": jnp.broadcast_to(available, (3,)),
        "traction_margin": 1.0 - jnp.abs(F_req) / available,
    }


# Built once, so that repeated calls on models of one structure reuse the compiled function
# (a fresh ``filter_jit(vmap(...))`` per call would retrace and recompile every time).
_along_run = eqx.filter_jit(jax.vmap(_one, in_axes=(None, 0, 0)))


@float64_entry
def error_dynamics(
    model: ClosedLoop, ts: Float[Array, " n"], ys: Float[Array, "n s"]
) -> dict[str, Float[Array, "n ..."]]:
    """The quantities of eq. (17)-(22) along a saved run of a model-based closed loop.

    Arguments:
        model: a :class:`~jaxslip.control.ClosedLoop` of an :class:`OmniRobot` under
            :class:`~jaxslip.control.laws.ModelBased` control.
        ts: save times, s, shape ``(n,)``; ys: states, shape ``(n, num_states)``.

    Returns:
        A dict of arrays over time: ``f_d`` and ``f_d_eq18`` (``(n, 3)``, m/s^2, m/s^2,
        rad/s^2), ``lyapunov_bound`` ``||[A]^{-1} D||`` and ``error_norm`` ``||Y||`` (``(n,)``;
        mixed units of ``(E, Edot)`` as in the paper), ``required_traction`` (eq. (22)),
        ``actual_traction`` and ``available_traction`` ``mu_peak N_i`` (``(n, 3)``, N), and
        ``traction_margin`` ``1 - |F_req| / (mu_peak N)`` (``(n, 3)``; negative where the
        ground cannot give the traction that zero disturbance needs).
    """
    if not isinstance(model, ClosedLoop) or not isinstance(model.plant, OmniRobot):
        raise TypeError("error_dynamics needs a ClosedLoop of an OmniRobot (with slip)")
    if not isinstance(model.controller, ModelBased):
        raise TypeError("error_dynamics applies to the ModelBased controller (eq. (16))")
    return _along_run(model, jnp.asarray(ts), jnp.asarray(ys))


_batch = eqx.filter_jit(eqx.filter_vmap(error_dynamics, in_axes=(0, None, 0)))

ERROR_DYNAMICS_UNITS = {
    "lyapunov_bound": "mixed: (m, m, rad, m/s, m/s, rad/s)",
    "error_norm": "mixed: (m, m, rad, m/s, m/s, rad/s)",
    **{f"traction_margin{i}": "1" for i in (1, 2, 3)},
    **{f"required_traction{i}": "N" for i in (1, 2, 3)},
    "f_d_x": "m/s^2",
    "f_d_y": "m/s^2",
    "f_d_psi": "rad/s^2",
}
"""Units of the variables of :func:`error_dynamics_dataset`."""


def error_dynamics_dataset(model: ClosedLoop, ts, ys):
    """:func:`error_dynamics` along saved runs, as an ``xarray.Dataset`` with units.

    Arguments:
        model: as :func:`error_dynamics`; for several runs, a batch of them
            (:func:`jaxslip.stack_models`, one per run).
        ts: save times, s, shape ``(n,)`` (shared by the runs).
        ys: states, shape ``(n, num_states)``, or ``(members, n, num_states)`` for a batch.

    Returns:
        Dims ``(time,)`` or ``(member, time)``: ``lyapunov_bound`` (eq. (21)),
        ``error_norm`` (eq. (19)), ``traction_margin1..3`` and ``required_traction1..3``
        (eq. (22)), ``f_d_x``, ``f_d_y``, ``f_d_psi`` (eq. (17)), each with ``units`` and
        ``equation`` attributes; coordinate ``time`` (s).
    """
    import numpy as np
    import xarray as xr

    from jaxslip._precision import float64_mode

    ys = np.asarray(ys)
    with float64_mode():
        t = jnp.asarray(ts)
        ed = (_batch if ys.ndim == 3 else error_dynamics)(model, t, jnp.asarray(ys))
        ed = {k: np.asarray(v) for k, v in ed.items()}
    dims = ("member", "time") if ys.ndim == 3 else ("time",)
    u = ERROR_DYNAMICS_UNITS
    data = {
        "lyapunov_bound": (dims, ed["lyapunov_bound"], {"units": u["lyapunov_bound"],
                                                       "equation": "(21)"}),
        "error_norm": (dims, ed["error_norm"], {"units": u["error_norm"], "equation": "(19)"}),
    }  # fmt: skip
    for i in range(3):
        data[f"traction_margin{i + 1}"] = (dims, ed["traction_margin"][..., i],
                                           {"units": "1", "equation": "(22)"})  # fmt: skip
        data[f"required_traction{i + 1}"] = (dims, ed["required_traction"][..., i],
                                             {"units": "N", "equation": "(22)"})  # fmt: skip
    for i, axis in enumerate(("x", "y", "psi")):
        data[f"f_d_{axis}"] = (dims, ed["f_d"][..., i], {"units": u[f"f_d_{axis}"],
                                                         "equation": "(17)"})  # fmt: skip
    return xr.Dataset(data, coords={"time": ("time", np.asarray(ts), {"units": "s"})})


ERROR_DYNAMICS_FIGURES = {
    "max_lyapunov_bound": (
        "max over time of ||[A]^-1 D|| = ||K_p^-1 f_d|| (eq. (21)); ||Y|| decreases while "
        "it is above this bound (mixed units of (E, Edot), as in the paper)"
    ),
    "max_error_norm": "max over time of ||Y|| = ||(E, Edot)|| (eq. (19))",
    "min_traction_margin": (
        "min over wheels and time of 1 - |F_req| / (mu_peak N_i), F_req the traction for zero "
        "disturbance (eq. (22)); negative: the ground cannot give it"
    ),
    "fraction_negative_margin": (
        "fraction of [t0, t1] during which some wheel's traction margin is negative "
        "(trapezoidal rule on the save grid)"
    ),
}
"""The figures of one run that :func:`error_dynamics_figures` gives, by name."""


def error_dynamics_figures(
    ed: xr.Dataset,
    *,
    ok: Bool[ArrayLike, " b"] | None = None,
    t0: float | None = None,
    t1: float | None = None,
) -> list[dict[str, float | None]]:
    """The figures of :data:`ERROR_DYNAMICS_FIGURES` for each run of an error-dynamics
    Dataset (plain numbers, ``None`` where not finite).

    Arguments:
        ed: :func:`error_dynamics_dataset` of the runs, dims ``(member, time)`` (or
            ``(time,)`` for one run), or a Dataset holding its variables.
        ok: which runs succeeded, shape ``(members,)`` (default all); a failed run's
            figures are all ``None``.
        t0, t1: the span the negative-margin fraction is of, s (default the first and the
            last save time).

    Returns:
        One dict per run: ``max_lyapunov_bound``, ``max_error_norm`` (mixed units of
        ``(E, Edot)``), ``min_traction_margin`` (dimensionless) and
        ``fraction_negative_margin`` (of ``[t0, t1]``).
    """
    import numpy as np

    if "member" not in ed.dims:
        ed = ed.expand_dims("member")
    ts = np.asarray(ed["time"].values, dtype=np.float64)
    t0 = float(ts[0]) if t0 is None else t0
    t1 = float(ts[-1]) if t1 is None else t1
    span = float(t1 - t0)
    n = ed.sizes["member"]
    ok = np.ones(n, dtype=bool) if ok is None else np.asarray(ok, dtype=bool)
    margins = np.stack([ed[f"traction_margin{i}"].values for i in (1, 2, 3)], axis=-1)
    out = []
    for k in range(n):
        if not ok[k]:
            out.append(dict.fromkeys(ERROR_DYNAMICS_FIGURES))
            continue
        margin = margins[k]
        neg = np.any(margin < 0, axis=-1).astype(np.float64)
        frac = float(np.sum(0.5 * (neg[1:] + neg[:-1]) * np.diff(ts))) / span
        figs = {
            "max_lyapunov_bound": float(np.max(ed["lyapunov_bound"].values[k])),
            "max_error_norm": float(np.max(ed["error_norm"].values[k])),
            "min_traction_margin": float(np.min(margin)),
            "fraction_negative_margin": frac,
        }
        out.append({name: (v if np.isfinite(v) else None) for name, v in figs.items()})
    return out
