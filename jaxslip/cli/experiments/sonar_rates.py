"""``sonar_rates``: Monte-Carlo error rates of conventional firing and EERUF against the
firing rate (:func:`jaxslip.sensing.sonar.pooled_rate_sweep`: random rooms, both schedules on
the same scenes and noise draws, configurable EERUF delays; its dataset, table and key
figures from the library). Writes the table ``rates.md`` (every rate with its standard
error) and the plot ``rates`` (erroneous readings passed on and true obstacles missed,
against ``1 / T_p``).

``sonar_rates`` adds ``room`` (the random scenes) and ``monte_carlo`` (``seeds``, ``trials``,
``periods``); it solves no ODE, so it takes no ``time``, ``solver`` or ``sweep``. The ``ring``,
``noise`` and ``timing`` sections: :mod:`jaxslip.cli.experiments._sonar_common`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, ClassVar, Literal

from pydantic import Field, model_validator

from jaxslip._precision import float64_mode
from jaxslip.cli.config import ExperimentConfig, Plan
from jaxslip.cli.experiments._fitting_common import _title
from jaxslip.cli.experiments._sonar_common import (
    EerufTiming,
    SonarNoiseConfig,
    SonarRingConfig,
    _NoSolveConfig,
    _period_problem,
)
from jaxslip.cli.experiments.base import EXPERIMENTS, Experiment, MemberStatus, RunResult
from jaxslip.cli.fields import Finite, FiniteList, Integer, StrictModel, _fail_at
from jaxslip.io.store import atomic_write_text
from jaxslip.sensing import sonar

__all__ = [
    "MonteCarloConfig",
    "RatesTiming",
    "RoomConfig",
    "SonarRatesConfig",
    "SonarRatesExperiment",
]


# ======================================================================================
# sonar_rates


class RatesTiming(EerufTiming):
    """The periods of the sweep, and EERUF's delays and filter (see :class:`EerufTiming`).

    Attributes:
        T_p: the periods, s, in which each sensor fires once (firing rate ``1 / T_p``); each
            ``>= T_wind + max |T_wait_b - T_wait_a|``.
    """

    T_p: list[Finite(gt=0, le=100, unit="s")] = Field(
        default_factory=lambda: [1.0, 0.5, 0.3, 0.2, 0.15, 0.1, 0.07, 0.05, 0.035],
        min_length=1,
        description="periods, s",
    )


class RoomConfig(StrictModel):
    """The random scenes (:class:`jaxslip.sensing.sonar.RoomSpec`; a static robot at a random pose).

    Attributes:
        size: side of the square room, m.
        n_poles: poles per room.
        pole_diameter: ``[min, max]`` of the uniformly drawn pole diameters, m.
        n_robots: other robots (circles of ``robot_radius``).
        robot_radius: m.
        clearance: no circle or wall within this distance of the robot's centre, m.
    """

    size: Finite(gt=0, le=1000, unit="m") = Field(8.0, description="room side, m")
    n_poles: Integer(ge=0, le=1000) = Field(12, description="poles per room")
    pole_diameter: FiniteList(length=2) = Field(
        default_factory=lambda: [0.008, 0.1], description="[min, max] pole diameter, m"
    )
    n_robots: Integer(ge=0, le=100) = Field(1, description="other robots")
    robot_radius: Finite(gt=0, le=10, unit="m") = Field(0.3, description="other robots' radius, m")
    clearance: Finite(gt=0, le=100, unit="m") = Field(
        1.0, description="free radius around the robot, m"
    )

    @model_validator(mode="after")
    def _consistent(self) -> RoomConfig:
        lo, hi = self.pole_diameter
        bad = []
        if not (lo > 0 and hi >= lo):
            msg = f"must be [min, max] diameters, m, with 0 < min <= max, got [{lo:g}, {hi:g}]"
            bad.append((("pole_diameter",), msg, self.pole_diameter))
        if not self.clearance < 0.5 * self.size:
            msg = f"must be < size / 2 = {0.5 * self.size:g} m, got {self.clearance:g}"
            bad.append((("clearance",), msg, self.clearance))
        if self.n_poles + self.n_robots == 0:
            bad.append((("n_poles",), "n_poles + n_robots must be >= 1", self.n_poles))
        if bad:
            raise _fail_at("room", bad)
        return self

    def spec(self) -> sonar.RoomSpec:
        return sonar.RoomSpec(
            size=self.size,
            n_poles=self.n_poles,
            pole_diameter=(self.pole_diameter[0], self.pole_diameter[1]),
            n_robots=self.n_robots,
            robot_radius=self.robot_radius,
            clearance=self.clearance,
        )


class MonteCarloConfig(StrictModel):
    """The Monte-Carlo sizes.

    Attributes:
        seeds: PRNG seeds; each runs ``trials`` random rooms per period (the rooms and noise
            of a seed are shared by both schedules); the statistics pool all seeds.
        trials: random rooms per seed and period (the independent units of the standard
            errors; >= 2).
        periods: periods fired per trial (the first 2 are dropped: EERUF has no previous
            reading yet).
    """

    seeds: list[Integer(ge=0)] = Field(default_factory=lambda: [0, 1, 2], min_length=1)
    trials: Integer(ge=2, le=100_000) = Field(64, description="rooms per seed and period")
    periods: Integer(ge=3, le=100_000) = Field(40, description="periods per trial")


class SonarRatesConfig(_NoSolveConfig):
    """Config of the ``sonar_rates`` experiment kind (see the module docstring)."""

    unused_keys: ClassVar = {
        "time": "it fires sensors in static scenes, it simulates no motion",
        "solver": "it solves no ODE",
        "sweep": "one run covers every period of timing.T_p and both schedules",
    }
    plot_names: ClassVar[tuple[str, ...]] = ("rates",)
    default_plots: ClassVar[tuple[str, ...]] = ("rates",)

    experiment: Literal["sonar_rates"]
    ring: SonarRingConfig = Field(default_factory=SonarRingConfig)
    noise: SonarNoiseConfig = Field(default_factory=SonarNoiseConfig)
    timing: RatesTiming = Field(default_factory=RatesTiming)
    room: RoomConfig = Field(default_factory=RoomConfig)
    monte_carlo: MonteCarloConfig = Field(default_factory=MonteCarloConfig)

    @model_validator(mode="after")
    def _check_timing(self) -> SonarRatesConfig:
        ring = self.ring.module
        problems = self.timing.problems(ring)
        if not problems:
            need = self.timing.shortest_period(ring)
            for i, tp in enumerate(self.timing.T_p):
                if (msg := _period_problem(tp, need)) is not None:
                    problems.append((("timing", "T_p", i), msg, tp))
        if problems:
            raise _fail_at("sonar_rates", problems)
        return self


RATES_MD = "rates.md"


@dataclasses.dataclass
class _RatesPrepared:
    out: Path | None = None


@EXPERIMENTS.register("sonar_rates")
class SonarRatesExperiment(Experiment):
    """Error rates of conventional firing and EERUF against the firing rate (Monte-Carlo).

    One member (the whole sweep over ``timing.T_p``). The Monte Carlo reports counts, no
    status, and solves no ODE: the member's ``ok`` is
    :attr:`jaxslip.sensing.sonar.RateSweep.ok`, true when every trial fired
    (``firings > 0`` in total) and every count is finite.
    """

    output_files: ClassVar[tuple[str, ...]] = (RATES_MD,)
    name: ClassVar[str] = "sonar_rates"
    Config: ClassVar = SonarRatesConfig
    sweepable: ClassVar[tuple[str, ...]] = ()
    plots: ClassVar[dict[str, str]] = {
        "rates": "(a) erroneous readings passed on per firing (and EERUF's before its T_delta "
        "test), (b) fraction of obstacle firings missed, both schedules against the firing "
        "rate 1/T_p, with 1-SE bars",
    }

    def reserved_names(self, config: ExperimentConfig) -> set[str]:
        return {*super().reserved_names(config), "schedule", "rate", "trial"}

    def prepare(self, plan: Plan) -> _RatesPrepared:
        return _RatesPrepared()

    def open_out_dir(self, plan: Plan, prepared: _RatesPrepared, out: Path) -> None:
        prepared.out = out  # the table is written beside summary.json

    def run(self, plan: Plan, prepared: _RatesPrepared, reporter: Any) -> RunResult:
        with float64_mode():  # the sonar library computes in float64, as its scripts do
            return self._run(plan, prepared, reporter)

    def _run(self, plan: Plan, prepared: _RatesPrepared, reporter: Any) -> RunResult:
        cfg = plan.config
        ring, noise = cfg.ring.module, cfg.noise.module
        mc = cfg.monte_carlo
        with reporter.stage(
            "monte_carlo",
            f"{len(mc.seeds)} seed(s) x {mc.trials} rooms x {len(cfg.timing.T_p)} period(s) x "
            f"2 schedules, {mc.periods} periods each (the first call compiles)",
        ):
            sweep = sonar.pooled_rate_sweep(
                mc.seeds, ring, noise, cfg.timing.T_p, mc.trials, mc.periods,
                T_delta=cfg.timing.T_delta, stride=cfg.timing.stride, room=cfg.room.spec(),
                waits=cfg.timing.waits(ring.n_sensors),
                progress=lambda seeds: reporter.progress(seeds, "seeds"),
            )  # fmt: skip
        ds = sweep.to_xarray()
        ds.attrs.update(name=cfg.name, experiment=self.name, T_wind_s=float(ring.T_wind))
        metrics, defs = sonar.rate_metrics(sweep)
        table = sonar.rate_table(sweep)
        a, b = cfg.timing.waits(ring.n_sensors)
        effective = {
            "T_wind_s": float(ring.T_wind),
            "max_range_m": float(ring.max_range),
            "T_i_nom_s": (sweep.T_p / ring.n_sensors).tolist(),
            "T_wait_a_s": a.tolist(),
            "T_wait_b_s": b.tolist(),
            "shortest_allowed_T_p_s": cfg.timing.shortest_period(ring),
            "conventional_crosstalk_free_T_p_s": sonar.crosstalk_free_period(ring),
            "trials_total": int(ds.sizes["trial"]),
            "firings_per_trial": int((mc.periods - 2) * ring.n_sensors),
        }
        files = {}
        if prepared.out is not None:
            atomic_write_text(prepared.out / RATES_MD, _rates_markdown(plan, table, effective))
            files = {"markdown": RATES_MD}
        reporter.info("rates:\n" + _rates_table(table))
        status = MemberStatus(
            ok=sweep.ok,
            result=sweep.status,
            message="" if sweep.ok else "a trial fired no sensor or produced non-finite counts",
            stats={"trials": int(ds.sizes["trial"]), "periods": int(mc.periods)},
        )
        return RunResult(
            dataset=ds,
            members=[status],
            metrics=[metrics],
            metric_definitions=defs,
            extra={
                "time": None,
                "solver": None,
                "effective": effective,
                "table": table,
                "tables": files,
                "rate_definitions": {q: m for q, (_, _, m) in sonar.RATE_QUANTITIES.items()},
            },
            context={"sweep": sweep},
        )

    def plot(self, name: str, plan: Plan, result: RunResult, path: Path, dpi: int) -> None:
        """:func:`jaxslip.plot.sonar.rates`, titled and saved."""
        from jaxslip.plot import sonar as draw

        title = _title(plan, "EERUF vs conventional firing (Monte-Carlo, 1-SE bars)")
        draw.rates(result.context["sweep"], title=title).savefig(path, dpi=dpi)


def _fmt_ratio(x: float | None) -> str:
    return "inf" if x is None else f"{x:.1f}"


def _rates_table(table: Sequence[Mapping[str, float]]) -> str:
    lines = [
        "| T_p [s] | rate [Hz] | conv. errors | EERUF errors | ratio | conv. missed | "
        "EERUF missed |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in table:
        lines.append(
            f"| {r['T_p_s']:g} | {r['firing_rate_hz']:.3g} "
            f"| {r['conventional_error_rate']:.4f} +- {r['conventional_error_rate_se']:.4f} "
            f"| {r['eeruf_error_rate']:.4f} +- {r['eeruf_error_rate_se']:.4f} "
            f"| {_fmt_ratio(r['error_ratio_conventional_over_eeruf'])} "
            f"| {r['conventional_missed_rate']:.3f} +- {r['conventional_missed_rate_se']:.3f} "
            f"| {r['eeruf_missed_rate']:.3f} +- {r['eeruf_missed_rate_se']:.3f} |"
        )
    return "\n".join(lines)


def _rates_markdown(plan: Plan, table: Sequence[Mapping[str, float]], eff: Mapping) -> str:
    cfg = plan.config
    mc = cfg.monte_carlo
    return (
        "\n\n".join(
            [
                f"# {cfg.name}: EERUF vs conventional firing, error rates against firing rate",
                *([cfg.description.strip()] if cfg.description.strip() else []),
                f"{len(mc.seeds)} seed(s) x {mc.trials} random rooms x {mc.periods} periods per "
                f"T_p (first 2 dropped), {cfg.ring.n_sensors} sensors, T_wind = "
                f"{eff['T_wind_s'] * 1e3:.2f} ms, T_delta = {cfg.timing.T_delta * 1e3:g} ms. "
                "Errors: erroneous readings passed on per firing (+- 1 SE, trials as clusters); "
                "missed: obstacle firings without a correct accepted reading; ratio: conventional "
                "/ EERUF errors.",
                _rates_table(table),
            ]
        )
        + "\n"
    )
