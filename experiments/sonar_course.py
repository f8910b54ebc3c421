"""The slipping omni robot through a course of thin poles, fed by the sonar ring.

Three firing set-ups (EERUF at T_p = 50 ms; conventional at the same 50 ms; conventional
at its crosstalk-free ~1 s period) x mu_peak 0.8 / 0.3 / 0.1 x a few course seeds, each a
``jaxslip.sensing.avoidance.run_course`` closed loop (vmapped over mu_peak and seeds). Writes
``experiments/results/sonar/course.json`` / ``course.md`` / ``course.png``.

    python experiments/sonar_course.py [--seeds 3]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)

from jaxslip.sensing import avoidance as A  # noqa: E402
from jaxslip.sensing import sonar as S  # noqa: E402
from jaxslip.tires.traction import SmoothPiecewiseLinear  # noqa: E402
from jaxslip.vehicles import OmniRobot  # noqa: E402

OUT = Path(__file__).resolve().parent / "results" / "sonar"
MU = [0.8, 0.3, 0.1]
GOAL = (15.0, 0.0)
DT, T1 = 0.05, 25.0


def setups(ring):
    return {
        "eeruf_50ms": S.EERUFSchedule.default(0.05),
        "conventional_50ms": S.ConventionalSchedule(T_p=0.05),
        # The crosstalk-free period (0.99 s) rounded up to whole control steps.
        "conventional_safe": S.ConventionalSchedule(
            T_p=float(np.ceil(float(S.conventional_period(ring)) / DT - 1e-9) * DT)
        ),
    }


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--out", type=Path, default=OUT)
    a = ap.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    ring, noise = S.SonarRing(), S.NoiseModel()
    law = A.AvoidanceLaw(goal=jnp.array(GOAL))
    worlds = [A.pole_course(jax.random.key(100 + s)) for s in range(a.seeds)]
    world = jax.tree.map(lambda *xs: jnp.stack(xs), *worlds)
    start = jnp.array([0.0, 0.0, 0.0])
    res: dict = {"mu_peak": MU, "seeds": a.seeds, "dt_s": DT, "t1_s": T1, "goal": GOAL, "runs": {}}
    t0 = time.perf_counter()
    traces = {}
    for name, sch in setups(ring).items():

        def one(mu, w, seed, sch=sch):
            curve = SmoothPiecewiseLinear(mu_peak=mu, lambda_peak=0.15)
            plant = OmniRobot(curve=curve, wheel_angles=False)
            key = jax.random.key(seed)
            return A.run_course(key, plant, ring, sch, noise, w, law, start, DT, T1)

        f = jax.jit(jax.vmap(jax.vmap(one, in_axes=(None, 0, 0)), in_axes=(0, None, None)))
        r = f(jnp.array(MU), world, jnp.arange(a.seeds))
        r = jax.tree.map(np.asarray, r)
        traces[name] = r
        pos = r.pose
        reached = np.hypot(pos[..., 0] - GOAL[0], pos[..., 1] - GOAL[1]) < 0.3
        t_goal = np.where(reached.any(-1), reached.argmax(-1) * DT + DT, np.nan)
        length = np.sum(np.hypot(np.diff(pos[..., 0], axis=-1), np.diff(pos[..., 1], axis=-1)), -1)
        res["runs"][name] = {
            "T_p_s": float(sch.T_p),
            "collisions_poles_touched": r.contacts[..., -1].tolist(),
            "min_clearance_m": r.clearance.min(-1).tolist(),
            "max_lateral_deviation_m": np.abs(pos[..., 1]).max(-1).tolist(),
            "path_length_m": length.tolist(),
            "time_to_goal_s": t_goal.tolist(),
            "accepted_erroneous_readings": r.errors.sum(-1).tolist(),
            "max_abs_slip": r.slip.max(-1).tolist(),
            "solver_failures": int((r.result != 0).sum()),
        }
    res["wall_time_s"] = time.perf_counter() - t0
    lines = [
        "| setup | mu_peak | poles touched (per seed) | max lateral dev. [m] | time to goal [s] | accepted T_err |",
        "|---|---|---|---|---|---|",
    ]
    for name, d in res["runs"].items():
        for i, mu in enumerate(MU):
            lines.append(
                f"| {name} | {mu} | {d['collisions_poles_touched'][i]} | "
                f"{np.round(d['max_lateral_deviation_m'][i], 2).tolist()} | "
                f"{np.round(d['time_to_goal_s'][i], 1).tolist()} | {d['accepted_erroneous_readings'][i]} |"
            )
    (a.out / "course.json").write_text(json.dumps(res, indent=1))
    (a.out / "course.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    _plot(traces, worlds[0], a.out / "course.png")
    return res


def _plot(traces, world, path):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(12, 7), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(traces), 1, sharex=True)
    c = np.asarray(world.circles)
    for ax, (name, r) in zip(axes, traces.items(), strict=True):
        ax.plot(c[:, 0], c[:, 1], "k.", ms=4)
        for i, mu in enumerate(MU):
            ax.plot(r.pose[i, 0, :, 0], r.pose[i, 0, :, 1], lw=1.2, label=f"mu_peak {mu}")
        ax.set(title=f"{name} (course seed 0)", ylabel="Y [m]", aspect="equal")
        ax.legend(fontsize=7, loc="upper right")
    axes[-1].set_xlabel("X [m]")
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    main()
