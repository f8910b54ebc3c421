"""Cost of one gradient of the loader optimisation's objective, by method.

    python experiments/bench_loader_opt.py [--t1 6] [--seeds 0 1] [--methods ...]

The objective is the shipped ``configs/loader_optimise.yaml``'s (class-D road, 20 km/h,
empty bucket, rides of ``--t1`` s over the realisations of ``--seeds``, Rodas5 rtol 1e-5 /
atol 1e-7) as a function of its four parameters (``c1, c2, delta, ballast_mass``). Timed
in one run, each after its own compilation (also reported):

* ``value``: the objective alone (one batched forward solve);
* ``forward``: value and gradient in one ``jax.jacfwd`` pass (forward-mode solves), what
  ``optimise_loader(gradient="forward")`` does;
* ``reverse``: ``jax.value_and_grad`` through the solves (diffrax's recursive-checkpoint
  adjoint), ``gradient="reverse"``;
* ``central FD``: the peer without automatic differentiation: central differences, 2 x 4
  further objective values (the compiled ``value`` program, relative step 1e-4), so its
  time is 8 ``value`` calls plus the value itself.

Gradients are compared with the forward-mode one. Rows are printed as a table and written
to ``experiments/results/loader/bench_opt.json`` after each method, so an interrupted run
keeps what it measured.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import platform
import time
from pathlib import Path

import equinox as eqx
import jax
import numpy as np

import jaxslip
from jaxslip.identification.loader_opt import loader_objective

OUT = Path(__file__).parent / "results" / "loader"
NAMES = ("c1", "c2", "delta", "ballast_mass")
P0 = np.array([7.676e5, 1.383e6, 0.2, 200.0])


@eqx.filter_jit
def _value(obj, p):
    return obj(p)[0]


@eqx.filter_jit
def _forward(obj, p):
    def f(q):
        loss = obj(q)[0]
        return loss, loss

    g, loss = jax.jacfwd(f, has_aux=True)(p)
    return loss, g


@eqx.filter_jit
def _reverse(obj, p):
    return jax.value_and_grad(lambda q: obj(q)[0])(p)


def _timed(fn, repeats):
    t = time.perf_counter()
    out = jax.block_until_ready(fn())
    first = time.perf_counter() - t
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        out = jax.block_until_ready(fn())
        times.append(time.perf_counter() - t)
    return out, first, min(times)


def _group_size(text: str) -> int | None:
    if text.lower() == "none":
        return None
    if not text.isdigit() or int(text) < 1:
        raise argparse.ArgumentTypeError(f"a positive integer or none, got {text!r}")
    return int(text)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t1", type=float, default=6.0)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--methods", nargs="+", default=["value", "forward", "reverse", "fd"])
    ap.add_argument("--out", default="bench_opt.json")
    ap.add_argument(
        "--group-size", default=1, type=_group_size,
        help="SolverConfig.group_size: rides stepped together (the configs' 1: one ride "
        "after another), or none (all rides vmapped in lockstep)",
    )  # fmt: skip
    args = ap.parse_args()
    group_size = args.group_size
    base = jaxslip.SolverConfig(
        solver="Rodas5", rtol=1e-5, atol=1e-7, max_steps=100_000, group_size=group_size
    )
    common = dict(seeds=args.seeds, t1=args.t1, n_save=301, fade_in=2.0)
    objs = {
        "forward": loader_objective(
            NAMES, config=dataclasses.replace(base, adjoint="forward"), **common
        ),
        "reverse": loader_objective(
            NAMES, config=dataclasses.replace(base, adjoint="recursive_checkpoint"), **common
        ),
    }
    path = OUT / args.out
    path.parent.mkdir(parents=True, exist_ok=True)
    record = {
        "machine": platform.processor() or platform.machine(),
        "cpus": jax.local_device_count(),
        "jax": jax.__version__,
        "rides": len(args.seeds),
        "t1_s": args.t1,
        "group_size": group_size,
        "parameters": list(NAMES),
        "rows": [],
    }
    p = jax.numpy.asarray(P0)
    g_ref = None
    print(f"{'method':<12} {'wall (s)':>9} {'first call (s)':>15} {'gradient vs forward':>20}")
    with jaxslip.float64_mode():
        for method in args.methods:
            obj = objs["reverse" if method == "reverse" else "forward"]
            if method == "value":
                out, first, best = _timed(lambda o=obj: _value(o, p), args.repeats)
                grad = None
            elif method == "forward":
                (loss, grad), first, best = _timed(lambda o=obj: _forward(o, p), args.repeats)
            elif method == "reverse":
                (loss, grad), first, best = _timed(lambda o=obj: _reverse(o, p), args.repeats)
            elif method == "fd":

                def fd(o=obj):
                    h = 1e-4 * P0
                    v0 = _value(o, p)
                    g = [
                        (_value(o, p + h[i] * e) - _value(o, p - h[i] * e)) / (2 * h[i])
                        for i, e in enumerate(np.eye(len(P0)))
                    ]
                    return v0, jax.numpy.stack(g)

                (loss, grad), first, best = _timed(fd, args.repeats)
            else:
                raise SystemExit(f"unknown method {method!r}; allowed: value forward reverse fd")
            grad = None if grad is None else np.asarray(grad)
            if method == "forward":
                g_ref = grad
            err = (
                float(np.max(np.abs(grad - g_ref) / np.abs(g_ref)))
                if grad is not None and g_ref is not None
                else None
            )
            row = {
                "method": method,
                "wall_s": best,
                "first_call_s": first,
                "gradient": None if grad is None else grad.tolist(),
                "max_rel_diff_vs_forward": err,
            }
            record["rows"].append(row)
            path.write_text(json.dumps(record, indent=1))
            shown = "" if err is None else f"{err:.2e}"
            print(f"{method:<12} {best:9.1f} {first:15.1f} {shown:>20}", flush=True)
    print(f"written {path}")


if __name__ == "__main__":
    main()
