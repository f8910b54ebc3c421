"""Linearly implicit (Rosenbrock-Wanner) solvers for diffrax.

diffrax ships implicit Runge-Kutta methods (Kvaerno3-5), which solve a nonlinear system
by Newton iteration at every stage. A Rosenbrock method instead linearises once per step:
one Jacobian and one LU factorisation per step, then one triangular solve per stage, and
no iteration, no convergence failures and no step rejections caused by the root finder.
On the small dense systems of jaxslip (4-20 states) that makes a step several times
cheaper than Kvaerno5 + Newton at comparable step counts (see ``experiments/bench_sweep.py``).

:class:`Rodas4` is Hairer & Wanner's RODAS (order 4, embedded order 3, L-stable, stiffly
accurate) with its third-order stiff-aware dense output, in the transformed form of
Hairer & Wanner, *Solving ODEs II* (2nd ed.), Sec. IV.7, with the coefficients of their
``rodas.f`` (as also used by OrdinaryDiffEq.jl).

The solvers work on a 1-D array state (every jaxslip model uses one) and need the
vector field to be differentiable (the Jacobian is computed with ``jax.jacfwd``, the
time derivative with ``jax.jvp``).
"""

from __future__ import annotations

import abc
from collections.abc import Callable
from typing import ClassVar

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl
import numpy as np
from jaxtyping import Array, Float

from jaxslip._linalg import inverse_small

__all__ = [
    "AbstractRosenbrock",
    "Rodas4",
    "Rodas5",
    "RosenbrockInterpolation",
    "JAXSLIP_SOLVERS",
    "LINEAR_SOLVERS",
]


LINEAR_SOLVERS = ("lu", "inverse", "gauss_jordan")
"""The linear solvers of :class:`AbstractRosenbrock` (its ``linear_solver``)."""


class RosenbrockInterpolation(diffrax.AbstractLocalInterpolation):
    """Dense output of Rodas-type methods on one step:
    ``y(theta) = (1 - theta) y0 + theta (y1 + (1 - theta) (K1 + theta K2))``."""

    t0: Float[Array, ""]
    t1: Float[Array, ""]
    y0: Float[Array, " n"]
    y1: Float[Array, " n"]
    K1: Float[Array, " n"]
    K2: Float[Array, " n"]

    def evaluate(self, t0, t1=None, left: bool = True):
        del left
        if t1 is not None:
            return self.evaluate(t1) - self.evaluate(t0)
        dt = self.t1 - self.t0
        theta = jnp.where(dt == 0, 0.0, (t0 - self.t0) / jnp.where(dt == 0, 1.0, dt))
        return (1 - theta) * self.y0 + theta * (self.y1 + (1 - theta) * (self.K1 + theta * self.K2))


def _rodas4_tableau():
    gamma = 0.25
    a = np.zeros((6, 6))
    a[1, 0] = 1.544
    a[2, :2] = [0.9466785280815826, 0.2557011698983284]
    a[3, :3] = [3.314825187068521, 2.896124015972201, 0.9986419139977817]
    a[4, :4] = [1.221224509226641, 6.019134481288629, 12.53708332932087, -0.6878860361058950]
    # Stiffly accurate: stage 6 starts from the stage-5 solution, and y1 from stage 6's.
    a[5, :5] = [*a[4, :4], 1.0]
    C = np.zeros((6, 6))
    C[1, 0] = -5.6688
    C[2, :2] = [-2.430093356833875, -0.2063599157091915]
    C[3, :3] = [-0.1073529058151375, -9.594562251023355, -20.47028614809616]
    C[4, :4] = [7.496443313967647, -10.24680431464352, -33.99990352819905, 11.70890893206160]
    C[5, :5] = [
        8.083246795921522,
        -7.981132988064893,
        -31.52159432874371,
        16.31930543123136,
        -6.058818238834054,
    ]
    c = np.array([0.0, 0.386, 0.21, 0.63, 1.0, 1.0])
    d = np.array([0.25, -0.1043, 0.1035, -0.0362, 0.0, 0.0])
    m = np.array([*a[5, :5], 1.0])
    H = np.array(
        [
            [
                10.12623508344586,
                -7.487995877610167,
                -34.80091861555747,
                -7.992771707568823,
                1.025137723295662,
                0.0,
            ],
            [
                -0.6762803392801253,
                6.087714651680015,
                16.43084320892478,
                24.76722511418386,
                -6.594389125716872,
                0.0,
            ],
        ]
    )
    return gamma, a, C, c, d, m, H


def _rodas5_tableau():
    gamma = 0.19
    a = np.zeros((8, 8))
    a[1, 0] = 2.0
    a[2, :2] = [3.040894194418781, 1.041747909077569]
    a[3, :3] = [2.576417536461461, 1.622083060776640, -0.9089668560264532]
    a[4, :4] = [2.760842080225597, 1.446624659844071, -0.3036980084553738, 0.2877498600325443]
    a[5, :5] = [
        -14.09640773051259,
        6.925207756232704,
        -41.47510893210728,
        2.343771018586405,
        24.13215229196062,
    ]
    a[6, :6] = [*a[5, :5], 1.0]
    a[7, :7] = [*a[5, :5], 1.0, 1.0]
    C = np.zeros((8, 8))
    C[1, 0] = -10.31323885133993
    C[2, :2] = [-21.04823117650003, -7.234992135176716]
    C[3, :3] = [32.22751541853323, -4.943732386540191, 19.44922031041879]
    C[4, :4] = [-20.69865579590063, -8.816374604402768, 1.260436877740897, -0.7495647613787146]
    C[5, :5] = [
        -46.22004352711257,
        -17.49534862857472,
        -289.6389582892057,
        93.60855400400906,
        318.3822534212147,
    ]
    C[6, :6] = [
        34.20013733472935,
        -14.15535402717690,
        57.82335640988400,
        25.83362985412365,
        1.408950972071624,
        -6.551835421242162,
    ]
    C[7, :7] = [
        42.57076742291101,
        -13.80770672017997,
        93.98938432427124,
        18.77919633714503,
        -31.58359187223370,
        -6.685968952921985,
        -5.810979938412932,
    ]
    c = np.array(
        [0.0, 0.38, 0.3878509998321533, 0.4839718937873840, 0.4570477008819580, 1.0, 1.0, 1.0]
    )
    d = np.array(
        [
            0.19,
            -0.1823079225333714636,
            -0.319231832186874912,
            0.3449828624725343,
            -0.377417564392089818,
            0.0,
            0.0,
            0.0,
        ]
    )
    m = np.array([*a[7, :7], 1.0])
    return gamma, a, C, c, d, m


class AbstractRosenbrock(diffrax.AbstractAdaptiveSolver):
    """A Rosenbrock-Wanner method in Hairer & Wanner's transformed form.

    Stage ``i`` solves ``(I / (h gamma) - J) k_i = f(t0 + c_i h, y0 + sum_j a_ij k_j)
    + sum_j (C_ij / h) k_j + h d_i f_t``; then ``y1 = y0 + sum_j m_j k_j``. The last stage is
    the error estimate (both methods here are stiffly accurate).

    ``linear_solver`` (static): ``"lu"`` solves each stage with the step's LU factors;
    ``"inverse"`` forms ``W^{-1}`` once per step from them and multiplies (faster on the
    small batched systems of jaxslip; both agree to rounding on well-conditioned ``W``);
    ``"gauss_jordan"`` forms ``W^{-1}`` by Gauss-Jordan elimination with partial pivoting in
    plain array operations, unrolled over the state size (no LAPACK call per member under
    ``vmap``: 1.8x cheaper than ``"inverse"`` for 256 robots' 9 x 9 matrices on one CPU
    core; slower than ``"lu"`` at the loader's 18 states, see
    ``experiments/bench_loader.py --linear-solver``).

    ``unroll_stages`` (static, default ``False``): the stages run as a ``lax.scan``, so the
    vector field is traced and compiled once for all of them (and once more, in forward
    mode, for the Jacobian, its time derivative and ``f(t0, y0)`` together). Unrolled, the
    program holds one copy per stage: about twice the compile time for the robot's closed
    loop with Rodas5 (measured: 13.8 s against 6.3 s), and steps about 1.1x faster (the
    1024-member circle sweep, ``experiments/bench_step_options.py``). Both give the same
    steps to rounding.

    ``differentiate_jacobian`` (static, default ``True``): derivatives through the solve
    (``jax.jvp``, ``jax.grad``, a forward-mode fit Jacobian) include the derivative of each
    step's Jacobian ``J`` and time derivative ``f_t``, so they are the exact derivatives of
    the discrete solution. ``False`` holds ``J`` and ``f_t`` constant under differentiation:
    the sensitivities are then integrated by the same stages with the primal's matrix
    ``I / (h gamma) - J``, as stiff sensitivity solvers do (a W-method for the tangent
    system, whose own Jacobian ``[[J, 0], [J' s, J]]`` loses its off-diagonal block). The
    primal solution is unchanged to the bit; the derivatives are those of the continuous
    problem to a lower order in ``h``. Measured on the diagnosis' superset models (3 x
    2000-sample runs, Rodas4, rtol 1e-6, 9 forward-mode tangents;
    ``experiments/bench_sensitivities.py``): the Jacobian of the trajectory 1.6x (wheel, 6
    states) and 3.0x (robot, 15 states) cheaper to run, about as costly to compile, and
    within 0.3 % of the exact one.
    For fits (the residuals stay exact, only the search direction is approximate), not for
    gradient checks against finite differences at tight tolerances.
    """

    term_structure: ClassVar = diffrax.AbstractTerm
    linear_solver: eqx.AbstractVar[str]
    unroll_stages: eqx.AbstractVar[bool]
    differentiate_jacobian: eqx.AbstractVar[bool]

    @abc.abstractmethod
    def tableau(self) -> tuple:
        """``(gamma, a, C, c, d, m)``."""

    def __check_init__(self):
        if self.linear_solver not in LINEAR_SOLVERS:
            raise ValueError(
                f"linear_solver must be one of {', '.join(map(repr, LINEAR_SOLVERS))}, "
                f"got {self.linear_solver!r}"
            )

    def init(self, terms, t0, t1, y0, args):
        return None

    def _stages(self, terms, t0, t1, y0, args):
        gamma, a, C, c, d, m = self.tableau()[:6]
        h = t1 - t0
        # Under vmap, members that have finished keep being stepped (and masked) with
        # t1 == t0; dividing by that h would put inf/NaN into their (discarded) stages,
        # and the NaN would leak into reverse-mode gradients through the mask (0 * NaN).
        h_div = jnp.where(h == 0, jnp.ones_like(h), h)
        s = len(c)

        def f(t, y):
            return terms.vf(t, y, args)

        n = y0.shape[0]
        # The Jacobian in (t, y) from one forward-mode pass: df/dt is its first column and
        # the primal value comes along, so the vector field is traced once for all three.
        ty0 = jnp.concatenate([jnp.reshape(t0, (1,)).astype(y0.dtype), y0])

        def f_ty(ty):
            out = f(ty[0], ty[1:])
            return out, out

        Jty, f0 = jax.jacfwd(f_ty, has_aux=True)(ty0)
        if not self.differentiate_jacobian:
            # f0 keeps its tangent: it is the first stage's right-hand side, not part of W.
            Jty = jax.lax.stop_gradient(Jty)
        ft, J = Jty[:, 0], Jty[:, 1:]
        W = jnp.eye(n, dtype=y0.dtype) / (h_div * gamma) - J
        if self.linear_solver == "lu":
            lu = jsl.lu_factor(W)

            def solve(b):
                return jsl.lu_solve(lu, b)
        else:
            # W^{-1} once per step, then a matrix-vector product per stage: on small batched
            # systems the per-call cost of a triangular solve dominates, so this is ~25%
            # faster than a solve per stage (by LU), more without LAPACK (Gauss-Jordan).
            if self.linear_solver == "gauss_jordan":
                W_inv = inverse_small(W)
            else:
                W_inv = jsl.lu_solve(jsl.lu_factor(W), jnp.eye(n, dtype=y0.dtype))

            def solve(b):
                return W_inv @ b

        if self.unroll_stages:
            ks = []
            for i in range(s):
                if i == 0:
                    fi = f0
                else:
                    u = y0 + sum(a[i, j] * ks[j] for j in range(i) if a[i, j] != 0.0)
                    fi = f(t0 + c[i] * h, u)
                rhs = fi + sum((C[i, j] / h_div) * ks[j] for j in range(i) if C[i, j] != 0.0)
                if d[i] != 0.0:
                    rhs = rhs + (d[i] * h) * ft
                ks.append(solve(rhs))
            y1 = y0 + sum(m[j] * ks[j] for j in range(s) if m[j] != 0.0)
        else:
            # One traced copy of the vector field for all stages (a scan over them): the
            # compiled program, and its compile time, no longer grow with the stage count.
            dtype = y0.dtype

            def stage(K, row):
                i, a_i, C_i, c_i, d_i = row
                u = y0 + a_i @ K
                fi = f(t0 + c_i * h, u)
                k = solve(fi + (C_i / h_div) @ K + (d_i * h) * ft)
                return K.at[i].set(k), None

            # The first stage's right-hand side is f0 (no a_0j, C_0j): solved before the
            # scan, which then evaluates the vector field once per remaining stage.
            rows = (
                jnp.arange(1, s),
                jnp.asarray(a[1:], dtype),
                jnp.asarray(C[1:], dtype),
                jnp.asarray(c[1:], dtype),
                jnp.asarray(d[1:], dtype),
            )
            K0 = jnp.zeros((s, n), dtype).at[0].set(solve(f0 + (d[0] * h) * ft))
            K, _ = jax.lax.scan(stage, K0, rows)
            ks = list(K)
            y1 = y0 + jnp.asarray(m, dtype) @ K
        # A non-finite step (e.g. into a region where the vector field blows up) gets an
        # infinite error, so the controller rejects it and shrinks the step, instead of NaN.
        finite = jnp.all(jnp.isfinite(y1)) & jnp.all(jnp.isfinite(ks[-1]))
        y_error = jnp.where(finite, ks[-1], jnp.inf)
        return y1, y_error, f0, ks

    def func(self, terms, t0, y0, args):
        return terms.vf(t0, y0, args)


class Rodas4(AbstractRosenbrock):
    """Rodas4: 6 stages, order 4(3), L-stable, stiffly accurate, with its own third-order
    dense output.

    Per step: one Jacobian (``jax.jacfwd``), one time derivative, one LU factorisation of
    ``I / (h gamma) - J`` and six triangular solves.
    """

    interpolation_cls: ClassVar[Callable[..., RosenbrockInterpolation]] = RosenbrockInterpolation
    linear_solver: str = eqx.field(default="lu", static=True)
    unroll_stages: bool = eqx.field(default=False, static=True)
    differentiate_jacobian: bool = eqx.field(default=True, static=True)

    def tableau(self):
        return _rodas4_tableau()

    def order(self, terms):
        return 4

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        del solver_state, made_jump
        H = _rodas4_tableau()[6]
        y1, y_error, _, ks = self._stages(terms, t0, t1, y0, args)
        K1 = sum(H[0, j] * ks[j] for j in range(5))
        K2 = sum(H[1, j] * ks[j] for j in range(5))
        dense_info = dict(y0=y0, y1=y1, K1=K1, K2=K2)
        return y1, y_error, dense_info, None, diffrax.RESULTS.successful


class Rodas5(AbstractRosenbrock):
    """Rodas5 (Di Marzo, 1993): 8 stages, order 5(4), L-stable, stiffly accurate.

    Dense output: cubic Hermite from the end values and slopes (one extra vector-field
    evaluation per step, at ``y1``). It is not stiffly accurate: on very stiff runs it can
    misread fast components between steps (save points); :class:`Rodas4`'s interpolant
    does not have this problem.
    """

    interpolation_cls: ClassVar[Callable[..., diffrax.ThirdOrderHermitePolynomialInterpolation]] = (
        diffrax.ThirdOrderHermitePolynomialInterpolation
    )

    linear_solver: str = eqx.field(default="lu", static=True)
    unroll_stages: bool = eqx.field(default=False, static=True)
    differentiate_jacobian: bool = eqx.field(default=True, static=True)

    def tableau(self):
        return _rodas5_tableau()

    def order(self, terms):
        return 5

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        del solver_state, made_jump
        y1, y_error, f0, _ = self._stages(terms, t0, t1, y0, args)
        h = t1 - t0
        f1 = terms.vf(t1, y1, args)
        dense_info = dict(y0=y0, y1=y1, k0=h * f0, k1=h * f1)
        return y1, y_error, dense_info, None, diffrax.RESULTS.successful


JAXSLIP_SOLVERS: dict[str, type[diffrax.AbstractSolver]] = {"Rodas4": Rodas4, "Rodas5": Rodas5}
"""jaxslip's own solvers, accepted by name beside diffrax's."""
