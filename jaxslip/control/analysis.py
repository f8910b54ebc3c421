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

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from jaxslip._precision import float64_entry
from jaxslip.control.closed_loop import ClosedLoop
from jaxslip.control.laws import ModelBased
from jaxslip.vehicles.omni_robot import OmniRobot, rotation

__all__ = ["error_dynamics"]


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
