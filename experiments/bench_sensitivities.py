"""What a fit's Jacobian costs through the solve, exact or with each step's Jacobian held
constant (``SolverConfig(differentiate_jacobian=False)``, see
:class:`jaxslip.simulation.solvers.AbstractRosenbrock`).

The models are the diagnosis' superset models (every candidate effect of the library, at
its start value) of the single wheel and the omni robot, on one run of
``experiments/diagnose_independent.py`` (20 s at 100 Hz = 2000 samples, a torque that
changes at every sample); the tangents are the baseline's ``mu_peak`` and the first
effect parameters, as many as a screening fit frees. Both variants run the same
Rodas4 solve at the diagnosis' tolerances (rtol 1e-6, atol 1e-8, forward mode).

Printed per vehicle: the primal solve, then the forward-mode Jacobian of the saved
trajectory, exact and frozen (compile + first run, then the best of seven runs), and the
frozen Jacobian's relative error (Frobenius, per tangent; the largest) against the exact.

    python experiments/bench_sensitivities.py                # wheel and robot, 9 tangents
    python experiments/bench_sensitivities.py --vehicles wheel --tangents 3
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import diagnose_independent as di  # noqa: E402
import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import jaxslip as js  # noqa: E402
from jaxslip.identification import diagnosis as dg  # noqa: E402
from jaxslip.identification.diagnosis._superset import _setup  # noqa: E402

CASE = {"wheel": "rolling_resistance", "robot": "viscous_bearing"}


def _timed(fn, x, repeats=7):
    t0 = time.perf_counter()
    jax.block_until_ready(fn(x))
    first = time.perf_counter() - t0
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn(x))
        best = min(best, time.perf_counter() - t0)
    return first, best, out


def bench(vehicle: str, n_tangents: int) -> dict:
    runs = di.measured_runs(vehicle, CASE[vehicle], 2000, 1, 0)
    setup = _setup(runs, di.PARAMS, None, None, 15)
    model = setup.models(setup.train)[0]
    y0 = setup.y0(runs[0], model)
    ts = np.asarray(runs[0].ts)

    def base(m):
        return (m.base if hasattr(m, "base") else m).curve.mu_peak

    leaves = [base] + [
        (lambda m, i=i, p=p: getattr(m.effects[i], p))
        for i, e in enumerate(model.effects)
        for p in type(e).fitted_parameters()
    ]
    leaves = leaves[:n_tangents]
    theta0 = jnp.stack([jnp.asarray(get(model), float) for get in leaves])

    def put(theta):
        m = model
        for k, get in enumerate(leaves):
            m = eqx.tree_at(get, m, theta[k])
        return m

    def trajectory(theta, cfg):
        return js.simulate(put(theta), y0, t0=ts[0], t1=ts[-1], ts=ts, config=cfg).ys

    exact = dataclasses.replace(dg.DEFAULT_CONFIG, differentiate_jacobian=True)
    frozen = dataclasses.replace(dg.DEFAULT_CONFIG, differentiate_jacobian=False)
    primal = jax.jit(lambda th: js.simulate(put(th), y0, t0=ts[0], t1=ts[-1], ts=ts,
                                            config=exact))  # fmt: skip
    p_first, p_run, sol = _timed(primal, theta0)
    e_first, e_run, j_exact = _timed(jax.jit(jax.jacfwd(lambda th: trajectory(th, exact))), theta0)
    f_first, f_run, j_frozen = _timed(
        jax.jit(jax.jacfwd(lambda th: trajectory(th, frozen))), theta0
    )
    j_exact, j_frozen = np.asarray(j_exact), np.asarray(j_frozen)
    err = max(
        np.linalg.norm(j_frozen[..., k] - j_exact[..., k])
        / max(np.linalg.norm(j_exact[..., k]), 1e-300)
        for k in range(j_exact.shape[-1])
    )
    return {
        "vehicle": vehicle,
        "states": int(sol.ys.shape[-1]),
        "tangents": len(leaves),
        "steps": int(sol.num_steps),
        "primal_first": p_first,
        "primal_run": p_run,
        "exact_first": e_first,
        "exact_run": e_run,
        "frozen_first": f_first,
        "frozen_run": f_run,
        "max_rel_error": float(err),
    }


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicles", nargs="+", default=["wheel", "robot"], choices=list(CASE))
    ap.add_argument("--tangents", type=int, default=9)
    args = ap.parse_args(argv)
    rows = [bench(v, args.tangents) for v in args.vehicles]
    print(
        "| vehicle | states | tangents | steps | primal run s | exact Jacobian: compile+1st s,"
        " run s | frozen: compile+1st s, run s | run speed-up | frozen's max rel. error |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['vehicle']} | {r['states']} | {r['tangents']} | {r['steps']} "
            f"| {r['primal_run']:.3f} | {r['exact_first']:.1f}, {r['exact_run']:.3f} "
            f"| {r['frozen_first']:.1f}, {r['frozen_run']:.3f} "
            f"| {r['exact_run'] / r['frozen_run']:.1f}x | {r['max_rel_error']:.1e} |"
        )


if __name__ == "__main__":
    main()
