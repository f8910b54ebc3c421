"""Experiment kinds of the ultrasonic sonar ring (:mod:`jaxslip.sensing.sonar`, Borenstein &
Koren's EERUF).

* ``sonar_rates``: Monte-Carlo error rates of conventional firing and EERUF against the
  firing rate (:func:`jaxslip.sensing.sonar.monte_carlo` in random rooms, both schedules on the same
  scenes and noise draws, as :func:`jaxslip.sensing.sonar.rate_sweep` does, with configurable EERUF
  delays). Writes the table ``rates.md`` (every rate with its standard error) and the plot
  ``rates`` (erroneous readings passed on and true obstacles missed, against ``1 / T_p``).
* ``sonar_course``: the slipping omni robot driven through a corridor of thin poles by a
  reactive law fed by the ring (:func:`jaxslip.sensing.avoidance.run_course`), for every firing
  set-up of ``setups`` x every member (a sweep of ``model``, e.g. ``model.traction.mu_peak``) x
  every course seed; collisions, path deviation and time to goal; plot ``paths``.

Sections shared by both kinds (timing quantities carry the paper's names)::

    ring:   {n_sensors: 24, ring_radius: 0.6, beam_width_deg: 25.0, max_range: 3.0,
             T_wind: null, speed_of_sound: 343.0, echo_threshold: 0.02,
             reference_diameter: 0.1, heading_offset_deg: 0.0, walls: specular}
    noise:  {noise_rate: 0.5, foreign_period: 0.1, foreign_exposure: 0.1, jitter: 2.0e-5,
             error_tolerance: 5.0e-4}
    timing: {T_delta: 1.0e-3, T_wait_a: null, T_wait_b: null, wait_step_factor: 1.5,
             wait_levels: 12, stride: 7}          # sonar_rates adds T_p: [periods, s]

``sonar_rates`` adds ``room`` (the random scenes) and ``monte_carlo`` (``seeds``, ``trials``,
``periods``); it solves no ODE, so it takes no ``time``, ``solver`` or ``sweep``.
``sonar_course`` adds ``model`` (the robot, the keys of the ``robot`` kind's model; the slip
plant only), ``avoidance`` (:class:`jaxslip.sensing.avoidance.AvoidanceLaw`), ``course``, ``setups``
(``[{label, schedule: eeruf | conventional, T_p}]``), ``time: {t1, dt}`` (duration and control
step, s) and ``solver`` (each control step's solve).

Every section is validated into the library's objects (``SonarRing``, ``NoiseModel``,
``AvoidanceLaw``, ``OmniRobot``) once, during validation, outside any jit.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, ClassVar, Literal

import equinox as eqx
import numpy as np
from pydantic import Field, model_validator

from jaxslip._precision import float64_entry, float64_mode
from jaxslip.cli.config import (
    ExperimentConfig,
    Finite,
    FiniteList,
    Integer,
    KindSolverSection,
    ModuleSpec,
    Plan,
    SolverSection,
    StrictModel,
    SweepConfig,
    Text,
    TimeConfig,
    _fail_at,
)
from jaxslip.cli.errors import Problem
from jaxslip.cli.experiments.base import EXPERIMENTS, Experiment, MemberStatus, RunResult
from jaxslip.cli.experiments.fitting import _figure, _title
from jaxslip.cli.experiments.robot import RobotModelConfig
from jaxslip.cli.output import atomic_write_text
from jaxslip.sensing import sonar
from jaxslip.sensing.avoidance import AvoidanceLaw

__all__ = [
    "SonarRingConfig",
    "SonarNoiseConfig",
    "EerufTiming",
    "RatesTiming",
    "RoomConfig",
    "MonteCarloConfig",
    "SonarRatesConfig",
    "SonarRatesExperiment",
    "AvoidanceConfig",
    "CourseConfig",
    "CourseSetup",
    "CourseTime",
    "CourseSolver",
    "SonarCourseConfig",
    "SonarCourseExperiment",
]


# --------------------------------------------------------------------------------------
# Shared sections


def _make_ring(
    n_sensors, ring_radius, beam_width_deg, max_range, T_wind, speed_of_sound, echo_threshold,
    reference_diameter, heading_offset_deg, walls,
):  # fmt: skip
    """The :class:`jaxslip.sensing.sonar.SonarRing` of ``ring`` (degrees -> rad; ``T_wind`` ->
    range)."""
    if max_range is None and T_wind is None:
        raise ValueError("max_range must be given (m), or T_wind (s)")
    if max_range is None:
        max_range = 0.5 * T_wind * speed_of_sound  # T_wind = 2 max_range / c
    return sonar.SonarRing(
        n_sensors=n_sensors,
        ring_radius=ring_radius,
        beam_width=math.radians(beam_width_deg),
        max_range=max_range,
        speed_of_sound=speed_of_sound,
        echo_threshold=echo_threshold,
        reference_diameter=reference_diameter,
        heading_offset=math.radians(heading_offset_deg),
        walls=walls,
    )


class SonarRingConfig(ModuleSpec):
    """The sonar ring: builds :class:`jaxslip.sensing.sonar.SonarRing`.

    Attributes:
        n_sensors: ``N``, sensors equally spaced around the robot (paper's ring: 24 at 15 deg).
        ring_radius: distance of the transducers from the robot's centre, m.
        beam_width_deg: full angle of a beam cone, degrees (in (0, 180)).
        max_range: range limit, m; sets ``T_wind = 2 max_range / c``. Give it or ``T_wind``.
        T_wind: the time a sensor listens after firing, s; null: ``2 max_range / c``
            (17.5 ms for 3 m). Giving it replaces ``max_range`` (which must then be null or
            left out).
        speed_of_sound: ``c``, m/s.
        echo_threshold: smallest detected echo amplitude, relative to a wall at 1 m
            (dimensionless; 0.02 sees walls to 7.1 m and an 8-mm pole to 3.8 m).
        reference_diameter: circles at least this thick echo like a wall, m.
        heading_offset_deg: body-frame direction of sensor 0, degrees.
        walls: ``specular`` (smooth walls: an echo only where the mirror point lies in the
            beams) or ``diffuse`` (every wall point in the beam echoes).
    """

    target: ClassVar = staticmethod(_make_ring)

    n_sensors: Integer(ge=3, le=360) = Field(24, description="N, sensors on the ring")
    ring_radius: Finite(gt=0, le=10, unit="m") = Field(0.6, description="ring radius, m")
    beam_width_deg: Finite(gt=0, lt=180, unit="deg") = Field(
        25.0, description="full beam angle, degrees"
    )
    max_range: Finite(gt=0, le=100, unit="m", optional=True) = Field(
        3.0, description="range limit, m (T_wind = 2 max_range / c)"
    )
    T_wind: Finite(gt=0, le=1, unit="s", optional=True) = Field(
        None, description="listening window, s; null: 2 max_range / c"
    )
    speed_of_sound: Finite(gt=0, le=2000, unit="m/s") = Field(
        sonar.SPEED_OF_SOUND, description="c, m/s"
    )
    echo_threshold: Finite(gt=0, le=1) = Field(
        0.02, description="smallest echo amplitude, relative to a wall at 1 m"
    )
    reference_diameter: Finite(gt=0, le=10, unit="m") = Field(
        0.1, description="circles this thick echo like a wall, m"
    )
    heading_offset_deg: Finite(ge=-360, le=360, unit="deg") = Field(
        0.0, description="direction of sensor 0 in the body frame, degrees"
    )
    walls: Text(choices=("specular", "diffuse")) = Field(
        "specular", description="wall reflection: specular or diffuse"
    )

    @model_validator(mode="before")
    @classmethod
    def _window_or_range(cls, data: Any) -> Any:
        if isinstance(data, Mapping) and data.get("T_wind") is not None:
            if data.get("max_range") is not None:
                msg = "give max_range (m) or T_wind (s), not both (T_wind = 2 max_range / c)"
                raise _fail_at("ring", [((k,), msg, data[k]) for k in ("max_range", "T_wind")])
            data = {**data, "max_range": None}
        return data


class SonarNoiseConfig(ModuleSpec):
    """External noise and timing jitter: builds :class:`jaxslip.sensing.sonar.NoiseModel`.

    Attributes:
        noise_rate: Poisson rate of noise pulses at every sensor, 1/s.
        foreign_period: firing period of a foreign robot's sensors, s.
        foreign_exposure: probability that a sensor of ours hears the foreign robot in a
            trial (dimensionless, in [0, 1]; 0 switches it off).
        jitter: standard deviation of every arrival time, s.
        error_tolerance: a reading further than this from the true one is ``T_err``, s.
    """

    target: ClassVar = sonar.NoiseModel

    noise_rate: Finite(ge=0, le=1e4, unit="1/s") = Field(
        0.5, description="Poisson noise pulses per sensor, 1/s"
    )
    foreign_period: Finite(gt=0, le=100, unit="s") = Field(
        0.1, description="foreign robot's firing period, s"
    )
    foreign_exposure: Finite(ge=0, le=1) = Field(
        0.1, description="probability a sensor hears the foreign robot"
    )
    jitter: Finite(ge=0, le=0.01, unit="s") = Field(2e-5, description="arrival-time sd, s")
    error_tolerance: Finite(gt=0, le=0.1, unit="s") = Field(
        5e-4, description="a reading further than this from the true one is T_err, s"
    )


class EerufTiming(StrictModel):
    """EERUF's delays and filter, and the firing order of both schedules.

    Attributes:
        T_delta: largest allowed difference of two consecutive readings of a sensor, s.
        T_wait_a: EERUF's delay after the scheduled time in even periods, s, one per sensor
            (a list of ``n_sensors``); null: 0 for every sensor.
        T_wait_b: the delay in odd periods, s, one per sensor; null:
            ``wait_step_factor T_delta (5 i mod wait_levels)`` for sensor ``i``
            (:func:`jaxslip.sensing.sonar.default_waits`).
        wait_step_factor: step of the default ``T_wait_b`` in units of ``T_delta``
            (dimensionless, > 1 so that alternations differ by more than ``T_delta``).
        wait_levels: number of distinct default ``T_wait_b`` levels.
        stride: firing order ``0, s, 2 s, ...`` mod ``N`` of both schedules (coprime with
            ``n_sensors``; 7: consecutive firings 105 degrees apart on a 24-ring).
    """

    T_delta: Finite(gt=0, le=0.1, unit="s") = Field(
        1e-3, description="largest difference of consecutive readings, s"
    )
    T_wait_a: list[Finite(ge=0, le=1, unit="s")] | None = Field(
        None, description="even-period delays, s, one per sensor; null: 0"
    )
    T_wait_b: list[Finite(ge=0, le=1, unit="s")] | None = Field(
        None, description="odd-period delays, s, one per sensor; null: default_waits"
    )
    wait_step_factor: Finite(gt=0, le=100) = Field(
        1.5, description="default T_wait_b step, in units of T_delta"
    )
    wait_levels: Integer(ge=1, le=360) = Field(12, description="default T_wait_b levels")
    stride: Integer(ge=1, le=359) = Field(7, description="firing order stride")

    def waits(self, n_sensors: int) -> tuple[np.ndarray, np.ndarray]:
        """``(T_wait_a, T_wait_b)``, s, shape ``(N,)`` each."""
        a, b = sonar.default_waits(n_sensors, self.T_delta, self.wait_step_factor, self.wait_levels)
        if self.T_wait_a is not None:
            a = np.asarray(self.T_wait_a, dtype=np.float64)
        if self.T_wait_b is not None:
            b = np.asarray(self.T_wait_b, dtype=np.float64)
        return a, b

    def eeruf(self, T_p: float, n_sensors: int) -> sonar.EERUFSchedule:
        a, b = self.waits(n_sensors)
        return sonar.EERUFSchedule(
            T_p=T_p, T_wait_a=a, T_wait_b=b, T_delta=self.T_delta, stride=self.stride
        )

    def conventional(self, T_p: float) -> sonar.ConventionalSchedule:
        return sonar.ConventionalSchedule(T_p=T_p, stride=self.stride)

    def problems(self, ring: sonar.SonarRing, prefix: str = "timing") -> list[tuple]:
        """Checks against the ring: lengths of the delays, the stride."""
        N = ring.n_sensors
        out = []
        for key in ("T_wait_a", "T_wait_b"):
            v = getattr(self, key)
            if v is not None and len(v) != N:
                msg = f"must have one delay per sensor: {N} values (ring.n_sensors), got {len(v)}"
                out.append(((prefix, key), msg, v))
        if math.gcd(self.stride, N) != 1:
            msg = f"must be coprime with ring.n_sensors = {N}, got {self.stride}"
            out.append(((prefix, "stride"), msg, self.stride))
        return out

    def shortest_period(self, ring: sonar.SonarRing) -> float:
        """``T_wind + max |T_wait_b - T_wait_a|``, s: no sensor may fire while it listens."""
        a, b = self.waits(ring.n_sensors)
        return float(ring.T_wind) + float(np.max(np.abs(b - a)))


def _conventional_period(ring: sonar.SonarRing) -> float:
    """:func:`jaxslip.sensing.sonar.conventional_period` in NumPy (no JAX op outside float64 mode):
    ``N (T_wind + T_idle)``, s, ``T_idle`` the time the longest detectable path outlasts
    the window."""
    c = float(ring.speed_of_sound)
    T_wind = float(ring.T_wind)
    max_path = 2.0 * math.sqrt(1.0 / float(ring.echo_threshold))
    return ring.n_sensors * (T_wind + max(max_path / c - T_wind, 0.0))


def _period_problem(T_p: float, need: float) -> str | None:
    if T_p < need:
        return (
            f"must be >= T_wind + max |T_wait_b - T_wait_a| = {need:.4g} s so that no sensor "
            f"fires while it listens, got {T_p:g}"
        )
    return None


class _NoSolveConfig(ExperimentConfig):
    """Base of a kind that solves no ODE: refuses ``time``, ``solver`` and ``sweep``."""

    time: TimeConfig = Field(
        default_factory=lambda: TimeConfig.model_construct(t0=0.0, t1=1.0, n_save=2),
        exclude=True,
    )
    solver: SolverSection = Field(default_factory=SolverSection, exclude=True)
    sweep: SweepConfig | None = Field(None, exclude=True)


def _finite_or_none(x: Any) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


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


RATE_QUANTITIES = {
    "error_rate": ("errors", "firings", "erroneous readings passed on (T_err accepted) per firing"),
    "raw_error_rate": ("errors_raw", "firings", "erroneous readings produced per firing"),
    "missed_rate": (
        "missed",
        "obstacle_firings",
        "fraction of obstacle firings (own echo inside the window) without a correct accepted "
        "reading",
    ),
    "accepted_rate": ("accepted", "firings", "readings accepted per firing"),
    "crosstalk_rate": ("crosstalk", "firings", "erroneous readings by crosstalk per firing"),
    "poisson_rate": ("poisson", "firings", "erroneous readings by Poisson noise per firing"),
    "foreign_rate": ("foreign", "firings", "erroneous readings by the foreign robot per firing"),
}
"""Pooled ratio name -> (numerator, denominator, meaning) of :meth:`RateSweep.rate`."""

SCHEDULES = ("conventional", "eeruf")
RATES_MD = "rates.md"


@float64_entry  # the sonar library computes in float64, as its scripts do
def _pool(sweeps: Sequence[sonar.RateSweep]) -> sonar.RateSweep:
    import jax

    stats = {
        name: jax.tree.map(lambda *xs: np.concatenate(xs, axis=1), *[s.stats[name] for s in sweeps])
        for name in SCHEDULES
    }
    return sonar.RateSweep(T_p=sweeps[0].T_p, stats=stats)


@dataclasses.dataclass
class _RatesPrepared:
    out: Path | None = None


@EXPERIMENTS.register("sonar_rates")
class SonarRatesExperiment(Experiment):
    """Error rates of conventional firing and EERUF against the firing rate (Monte-Carlo).

    One member (the whole sweep over ``timing.T_p``). :func:`jaxslip.sensing.sonar.monte_carlo`
    reports counts, no status, and solves no ODE: the member's ``ok`` is derived from
    them, true when every trial fired (``firings > 0`` in total) and every count is finite.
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
        import jax
        import xarray as xr

        cfg = plan.config
        ring, noise = cfg.ring.module, cfg.noise.module
        mc = cfg.monte_carlo
        n_rates = len(cfg.timing.T_p)
        with reporter.stage(
            "monte_carlo",
            f"{len(mc.seeds)} seed(s) x {mc.trials} rooms x {n_rates} period(s) x 2 schedules, "
            f"{mc.periods} periods each (the first call compiles)",
        ):
            sweeps = [
                sonar.rate_sweep(
                    jax.random.key(seed),
                    ring,
                    noise,
                    cfg.timing.T_p,
                    mc.trials,
                    mc.periods,
                    T_delta=cfg.timing.T_delta,
                    stride=cfg.timing.stride,
                    room=cfg.room.spec(),
                    waits=cfg.timing.waits(ring.n_sensors),
                )
                for seed in reporter.progress(mc.seeds, "seeds")
            ]
        sweep = _pool(sweeps)
        T_p = sweep.T_p
        rate_hz = 1.0 / T_p
        rates = {
            s: {q: sweep.rate(s, num, den) for q, (num, den, _) in RATE_QUANTITIES.items()}
            for s in SCHEDULES
        }

        # Dataset: per-trial counts and pooled rates.
        fields = [f.name for f in dataclasses.fields(sonar.TrialStats)]
        data: dict[str, Any] = {}
        for f in fields:
            data[f] = (
                ("schedule", "rate", "trial"),
                np.stack([np.asarray(getattr(sweep.stats[s], f)) for s in SCHEDULES]),
                {"units": "1", "long_name": f"count per trial: {f}"},
            )
        for q, (_, _, meaning) in RATE_QUANTITIES.items():
            data[q] = (
                ("schedule", "rate"),
                np.stack([rates[s][q][0] for s in SCHEDULES]),
                {"units": "1", "long_name": meaning},
            )
            data[f"{q}_se"] = (
                ("schedule", "rate"),
                np.stack([rates[s][q][1] for s in SCHEDULES]),
                {"units": "1", "long_name": f"standard error of {q} (trials as clusters)"},
            )
        n_trials = sweep.stats["eeruf"].firings.shape[1]
        seed_of_trial = np.repeat(np.asarray(mc.seeds), mc.trials)
        firings = sum(float(np.sum(np.asarray(sweep.stats[s].firings))) for s in SCHEDULES)
        counts = np.concatenate(
            [np.asarray(getattr(sweep.stats[s], f)).ravel() for s in SCHEDULES for f in fields]
        )
        ok = bool(np.all(np.isfinite(counts)) and firings > 0)
        data["status"] = (
            ("member",),
            np.asarray([0 if ok else 1], dtype=np.int16),
            {"long_name": "0: every trial fired and its counts are finite; 1: not"},
        )
        ds = xr.Dataset(
            data,
            coords={
                "member": ("member", np.arange(1)),
                "schedule": ("schedule", np.asarray(SCHEDULES)),
                "rate": ("rate", np.arange(n_rates)),
                "trial": ("trial", np.arange(n_trials)),
                "T_p": ("rate", T_p, {"units": "s", "long_name": "period T_p"}),
                "firing_rate": ("rate", rate_hz, {"units": "Hz", "long_name": "1 / T_p"}),
                "seed": ("trial", seed_of_trial),
            },
        )
        ds.attrs.update(name=cfg.name, experiment=self.name, T_wind_s=float(ring.T_wind))

        # Key figures.
        ec, ec_se = rates["conventional"]["error_rate"]
        ee, ee_se = rates["eeruf"]["error_rate"]
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(ee > 0, ec / np.where(ee > 0, ee, 1.0), np.inf)  # inf: EERUF 0
        slowest = int(np.argmax(T_p))
        under = ee <= ec[slowest]
        speedup = float(rate_hz[under].max() / rate_hz[slowest]) if under.any() else None
        conv_ok = ec <= 1.5 * ec[slowest]
        metrics: dict[str, float | None] = {}
        defs: dict[str, str] = {}
        for i, tp in enumerate(T_p):
            tag = f"Tp_{tp:g}s"
            for s in SCHEDULES:
                for q in ("error_rate", "missed_rate", "raw_error_rate"):
                    p, se = rates[s][q]
                    metrics[f"{s}_{q}_{tag}"] = float(p[i])
                    metrics[f"{s}_{q}_se_{tag}"] = float(se[i])
                    meaning = RATE_QUANTITIES[q][2]
                    defs[f"{s}_{q}_{tag}"] = f"{s}: {meaning}, at T_p = {tp:g} s (dimensionless)"
                    defs[f"{s}_{q}_se_{tag}"] = "its standard error (trials as clusters)"
            metrics[f"error_ratio_conventional_over_eeruf_{tag}"] = _finite_or_none(ratio[i])
            defs[f"error_ratio_conventional_over_eeruf_{tag}"] = (
                f"conventional error_rate / EERUF error_rate at T_p = {tp:g} s (null: EERUF "
                "passed on no erroneous reading)"
            )
        metrics["eeruf_speedup_at_conventional_slowest_error"] = speedup
        defs["eeruf_speedup_at_conventional_slowest_error"] = (
            "highest tested EERUF firing rate whose error_rate is <= conventional firing's at "
            "the slowest tested period, over that slowest rate (null: none; a lower bound if "
            "the fastest tested rate qualifies)"
        )
        metrics["conventional_max_rate_within_1.5x_of_slowest_error_hz"] = float(
            rate_hz[conv_ok].max()
        )
        defs["conventional_max_rate_within_1.5x_of_slowest_error_hz"] = (
            "highest tested conventional firing rate whose error_rate is <= 1.5 x its rate at "
            "the slowest tested period, Hz"
        )

        table = [
            {
                "T_p_s": float(tp),
                "firing_rate_hz": float(rate_hz[i]),
                **{
                    f"{s}_{q}{suffix}": float(rates[s][q][j][i])
                    for s in SCHEDULES
                    for q in RATE_QUANTITIES
                    for j, suffix in ((0, ""), (1, "_se"))
                },
                "error_ratio_conventional_over_eeruf": _finite_or_none(ratio[i]),
            }
            for i, tp in enumerate(T_p)
        ]
        a, b = cfg.timing.waits(ring.n_sensors)
        effective = {
            "T_wind_s": float(ring.T_wind),
            "max_range_m": float(ring.max_range),
            "T_i_nom_s": (T_p / ring.n_sensors).tolist(),
            "T_wait_a_s": a.tolist(),
            "T_wait_b_s": b.tolist(),
            "shortest_allowed_T_p_s": cfg.timing.shortest_period(ring),
            "conventional_crosstalk_free_T_p_s": _conventional_period(ring),
            "trials_total": int(n_trials),
            "firings_per_trial": int((mc.periods - 2) * ring.n_sensors),
        }
        files = {}
        if prepared.out is not None:
            atomic_write_text(prepared.out / RATES_MD, _rates_markdown(plan, table, effective))
            files = {"markdown": RATES_MD}
        reporter.info("rates:\n" + _rates_table(table))
        status = MemberStatus(
            ok=ok,
            result="successful" if ok else "no_firings_or_non_finite_counts",
            message="" if ok else "a trial fired no sensor or produced non-finite counts",
            stats={"trials": int(n_trials), "periods": int(mc.periods)},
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
                "rate_definitions": {q: m for q, (_, _, m) in RATE_QUANTITIES.items()},
            },
            context={"sweep": sweep, "rates": rates},
        )

    def plot(self, name: str, plan: Plan, result: RunResult, path: Path, dpi: int) -> None:
        if name != "rates":  # pragma: no cover - names are validated in the config
            raise ValueError(f"unknown plot {name!r}")
        rates = result.context["rates"]
        f = 1.0 / result.context["sweep"].T_p
        fig = _figure(11, 4.8)
        ax1, ax2 = fig.subplots(1, 2)
        for s, c in (("conventional", "C3"), ("eeruf", "C0")):
            p, se = rates[s]["error_rate"]
            ax1.errorbar(f, p, yerr=se, color=c, marker="o", capsize=3,
                         label=f"{s}: erroneous readings passed on")  # fmt: skip
            p, se = rates[s]["missed_rate"]
            ax2.errorbar(f, p, yerr=se, color=c, marker="s", capsize=3, label=s)
        ax1.plot(f, rates["eeruf"]["raw_error_rate"][0], color="C0", ls=":",
                 label="eeruf: before the T_delta test")  # fmt: skip
        positive = np.concatenate([rates[s]["error_rate"][0] for s in SCHEDULES])
        ax1.set(xscale="log", xlabel="firing rate per sensor 1/T_p [Hz]",
                ylabel="erroneous readings per firing [-]",
                title="(a) erroneous readings (T_err)")  # fmt: skip
        if np.any(positive > 0):
            ax1.set_yscale("log")
        ax2.set(xscale="log", xlabel="firing rate per sensor 1/T_p [Hz]",
                ylabel="obstacle firings without a correct reading [-]",
                title="(b) true obstacles missed")  # fmt: skip
        for ax in (ax1, ax2):
            ax.legend(fontsize=8)
            ax.grid(True, which="both", alpha=0.3)
        fig.suptitle(_title(plan, "EERUF vs conventional firing (Monte-Carlo, 1-SE bars)"))
        fig.savefig(path, format="png", dpi=dpi)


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


# ======================================================================================
# sonar_course


class AvoidanceConfig(ModuleSpec):
    """The reactive law and velocity loop: builds :class:`jaxslip.sensing.avoidance.AvoidanceLaw`.

    Attributes:
        goal: world position to reach ``[X, Y]``, m.
        v_max: cruise speed, m/s.
        body_radius: robot radius of the free-corridor test, m.
        margin: extra clearance of the corridor, m.
        look_ahead: corridor length checked, m.
        d_slow: distance over which the speed ramps down before an obstacle, m.
        hold: how long an accepted range is remembered, s.
        k_v: velocity-loop gain, 1/s.
        a_max: acceleration command limit, m/s^2.
        k_psi: heading-hold gain, 1/s^2.
        n_headings: candidate headings around the circle.
    """

    target: ClassVar = AvoidanceLaw

    goal: FiniteList(length=2) = Field(
        default_factory=lambda: [15.0, 0.0], description="[X, Y] to reach, m"
    )
    v_max: Finite(gt=0, le=20, unit="m/s") = Field(1.0, description="cruise speed, m/s")
    body_radius: Finite(gt=0, le=10, unit="m") = Field(0.6, description="robot radius, m")
    margin: Finite(ge=0, le=10, unit="m") = Field(0.15, description="extra clearance, m")
    look_ahead: Finite(gt=0, le=100, unit="m") = Field(1.5, description="corridor length, m")
    d_slow: Finite(gt=0, le=100, unit="m") = Field(1.0, description="speed ramp distance, m")
    hold: Finite(gt=0, le=100, unit="s") = Field(0.5, description="range memory, s")
    k_v: Finite(gt=0, le=1000, unit="1/s") = Field(3.0, description="velocity gain, 1/s")
    a_max: Finite(gt=0, le=100, unit="m/s^2") = Field(1.5, description="acceleration limit")
    k_psi: Finite(ge=0, le=1000, unit="1/s^2") = Field(4.0, description="heading gain, 1/s^2")
    n_headings: Integer(ge=4, le=3600) = Field(72, description="candidate headings")


class CourseConfig(StrictModel):
    """The pole course (:func:`jaxslip.sensing.avoidance.pole_course`) and the start.

    Attributes:
        seeds: course seeds; seed ``s`` lays out the poles with ``jax.random.key(100 + s)``
            and draws the sonar noise with ``jax.random.key(s)`` (as
            ``experiments/sonar_course.py``).
        rows: rows of poles, every ``spacing`` m from x = 2 m.
        spacing: distance between rows, m.
        gap: distance between poles across a row, m (alternate rows staggered by gap / 2).
        pole_diameter: m (the paper's thinnest: 8 mm).
        jitter: uniform jitter of every pole position, +- m.
        corridor: walls along ``Y = +-corridor``, m.
        start: start position ``[X, Y]``, m (at rest, heading 0).
        goal_tolerance: the goal counts as reached within this distance, m.
        body_radius: robot radius for collisions, m; null: ``ring.ring_radius``.
    """

    seeds: list[Integer(ge=0)] = Field(default_factory=lambda: [0, 1, 2], min_length=1)
    rows: Integer(ge=1, le=200) = Field(6, description="rows of poles")
    spacing: Finite(gt=0, le=100, unit="m") = Field(1.5, description="row spacing, m")
    gap: Finite(gt=0, le=100, unit="m") = Field(2.5, description="pole gap across a row, m")
    pole_diameter: Finite(gt=0, le=2, unit="m") = Field(0.008, description="pole diameter, m")
    jitter: Finite(ge=0, le=10, unit="m") = Field(0.2, description="position jitter, +- m")
    corridor: Finite(gt=0, le=100, unit="m") = Field(3.0, description="half width, m")
    start: FiniteList(length=2) = Field(
        default_factory=lambda: [0.0, 0.0], description="start [X, Y], m"
    )
    goal_tolerance: Finite(gt=0, le=100, unit="m") = Field(0.3, description="goal radius, m")
    body_radius: Finite(gt=0, le=10, unit="m", optional=True) = Field(
        None, description="collision radius, m; null: ring.ring_radius"
    )

    def world(self, seed: int) -> sonar.World:
        import jax

        from jaxslip.sensing.avoidance import pole_course

        return pole_course(
            jax.random.key(100 + seed), rows=self.rows, spacing=self.spacing, gap=self.gap,
            diameter=self.pole_diameter, jitter=self.jitter, corridor=self.corridor,
        )  # fmt: skip


class CourseSetup(StrictModel):
    """One firing set-up.

    Attributes:
        label: its name in tables, metrics and plots.
        schedule: ``eeruf`` or ``conventional``.
        T_p: period, s (a whole number of control steps ``time.dt``); null: conventional
            firing's crosstalk-free period ``N (T_wind + T_idle)``
            (:func:`jaxslip.sensing.sonar.conventional_period`) rounded up to whole steps.
    """

    label: Text()
    schedule: Text(choices=("eeruf", "conventional"))
    T_p: Finite(gt=0, le=100, unit="s", optional=True) = None


class CourseTime(StrictModel):
    """Duration and control step of the closed loop.

    Attributes:
        t1: duration, s (from t = 0), a whole number of control steps.
        dt: control (sensor) step, s: the ring fires, the law updates the torques (held
            over the step) and the robot is integrated in steps of ``dt``.
    """

    t1: Finite(gt=0, le=3600, unit="s") = 25.0
    dt: Finite(gt=0, le=1, unit="s") = 0.05

    @model_validator(mode="after")
    def _whole_steps(self) -> CourseTime:
        n = self.t1 / self.dt
        if abs(n - round(n)) > 1e-9 * max(n, 1.0) or round(n) < 1:
            msg = (
                f"must be a whole number (>= 1) of control steps dt = {self.dt:g} s, "
                f"got {self.t1:g}"
            )
            raise _fail_at("time", [(("t1",), msg, self.t1)])
        if round(n) > 1_000_000:
            raise _fail_at("time", [(("t1",), "must be <= 1e6 control steps dt", self.t1)])
        return self

    @property
    def t0(self) -> float:
        return 0.0

    @property
    def n_steps(self) -> int:
        return int(round(self.t1 / self.dt))

    @property
    def n_save(self) -> int:
        """Saved points: the end of every control step."""
        return self.n_steps


class CourseSolver(KindSolverSection):
    """Each control step's solve; defaults Kvaerno5, rtol 1e-5, atol 1e-7, at most 4096
    steps per control step. An adaptive solver; ``adjoint`` must be ``forward`` (each step
    is solved forward-mode, nothing is differentiated)."""

    defaults: ClassVar[dict[str, Any]] = {
        "name": "Kvaerno5",
        "rtol": 1e-5,
        "atol": 1e-7,
        "max_steps": 4096,
        "adjoint": "forward",
    }

    @model_validator(mode="after")
    def _course_solver(self) -> CourseSolver:
        bad = []
        if self.module is not None and not self.module.adaptive:
            bad.append((("name",), f"must be an adaptive solver, got {self.name}", self.name))
        if self.adjoint != "forward":
            msg = f"must be forward (each control step is solved forward-mode), got {self.adjoint}"
            bad.append((("adjoint",), msg, self.adjoint))
        if bad:
            raise _fail_at("solver", bad)
        return self


class CourseModelConfig(RobotModelConfig):
    """The robot: the keys of the ``robot`` kind's ``model`` (``plant: slip`` only: the
    course reports the wheels' slip)."""


class SonarCourseConfig(ExperimentConfig):
    """Config of the ``sonar_course`` experiment kind (see the module docstring)."""

    plot_names: ClassVar[tuple[str, ...]] = ("paths",)
    default_plots: ClassVar[tuple[str, ...]] = ("paths",)

    experiment: Literal["sonar_course"]
    model: CourseModelConfig
    ring: SonarRingConfig = Field(default_factory=SonarRingConfig)
    noise: SonarNoiseConfig = Field(default_factory=SonarNoiseConfig)
    timing: EerufTiming = Field(default_factory=EerufTiming)
    avoidance: AvoidanceConfig = Field(default_factory=AvoidanceConfig)
    course: CourseConfig = Field(default_factory=CourseConfig)
    setups: list[CourseSetup] = Field(
        default_factory=lambda: [
            CourseSetup(label="eeruf_50ms", schedule="eeruf", T_p=0.05),
            CourseSetup(label="conventional_50ms", schedule="conventional", T_p=0.05),
        ],
        min_length=1,
    )
    time: CourseTime = Field(default_factory=CourseTime)
    solver: CourseSolver = Field(default_factory=CourseSolver)

    @model_validator(mode="after")
    def _check(self) -> SonarCourseConfig:
        ring = self.ring.module
        problems = self.timing.problems(ring)
        if self.model.plant != "slip":
            msg = "must be slip: the course drives the slipping OmniRobot"
            problems.append((("model", "plant"), msg, self.model.plant))
        seen: dict[str, int] = {}
        need = None if problems else self.timing.shortest_period(ring)
        for i, s in enumerate(self.setups):
            if s.label in seen:
                msg = f"duplicate label {s.label!r} (also setups[{seen[s.label]}])"
                problems.append((("setups", i, "label"), msg, s.label))
            seen.setdefault(s.label, i)
            if need is None:
                continue
            tp = self.period(s)
            where = ("setups", i, "T_p")
            if (msg := _period_problem(tp, need)) is not None:
                problems.append((where, msg, s.T_p))
            m = tp / self.time.dt
            if s.T_p is not None and abs(m - round(m)) > 1e-9 * max(m, 1.0):
                msg = (
                    f"must be a whole number of control steps time.dt = {self.time.dt:g} s, "
                    f"got {tp:g}"
                )
                problems.append((where, msg, s.T_p))
        if problems:
            raise _fail_at("sonar_course", problems)
        return self

    def period(self, s: CourseSetup) -> float:
        """``T_p`` of a set-up, s (null: the crosstalk-free period in whole steps)."""
        if s.T_p is not None:
            return float(s.T_p)
        dt = self.time.dt
        return float(math.ceil(_conventional_period(self.ring.module) / dt - 1e-9) * dt)

    def schedule(self, s: CourseSetup) -> sonar.AbstractSchedule:
        tp = self.period(s)
        if s.schedule == "eeruf":
            return self.timing.eeruf(tp, self.ring.n_sensors)
        return self.timing.conventional(tp)


COURSE_METRICS = {
    "poles_touched": "distinct poles whose surface came within the body radius at a control "
    "step's end (collisions; resolution one control step), mean over the course seeds",
    "max_lateral_deviation_m": "max |Y - start Y| along the path, m, mean over the seeds",
    "time_to_goal_s": "first step end within course.goal_tolerance of the goal, s, mean over "
    "the seeds that reached it (null: none did; resolution time.dt)",
    "reached_goal_fraction": "fraction of the course seeds that reached the goal",
    "path_length_m": "length of the path (step ends), m, mean over the seeds",
    "min_clearance_m": "smallest distance from the body edge to a pole surface, m, over the "
    "seeds (negative: collision)",
    "accepted_erroneous_readings": "erroneous readings passed on to the law per run, mean "
    "over the seeds",
    "max_abs_slip": "largest |slip| of the three wheels over the runs (dimensionless)",
}


def _result_names() -> dict[int, str]:
    import diffrax

    return {int(item._value): name for name, item in diffrax.RESULTS._name_to_item.items()}


@dataclasses.dataclass
class _CoursePrepared:
    plants: Any  # the members' robots, stacked
    worlds: Any  # the course seeds' worlds, stacked
    world0: sonar.World
    schedules: dict[str, sonar.AbstractSchedule]


@EXPERIMENTS.register("sonar_course")
class SonarCourseExperiment(Experiment):
    """The slipping omni robot through thin poles, fed by the sonar ring (run_course).

    Members: the sweep points of ``model`` (e.g. ``model.traction.mu_peak``); each runs every
    set-up of ``setups`` on every course seed (vmapped over members and seeds, one compile
    per set-up). :class:`jaxslip.sensing.avoidance.CourseResult` has no status field: a member's
    ``ok`` is derived from its per-step diffrax result codes (``CourseResult.result``), true
    when every control step's solve of every set-up and seed returned 0 (successful);
    otherwise its ``result`` names the first failing code and ``stats.failed_steps`` counts
    them. Collisions do not make a member fail: they are results (``poles_touched``).
    """

    name: ClassVar[str] = "sonar_course"
    Config: ClassVar = SonarCourseConfig
    sweepable: ClassVar[tuple[str, ...]] = ("model",)
    plots: ClassVar[dict[str, str]] = {
        "paths": "the robot's paths through the poles, one panel per firing set-up, one line "
        "per member, first course seed",
    }

    def reserved_names(self, config: ExperimentConfig) -> set[str]:
        names = {"setup", "seed", "step", "T_p", "X", "Y", "psi", "speed", "clearance"}
        names |= {"errors", "fired", "slip", "result", "contacts"}
        return {*super().reserved_names(config), *names}

    def prepare(self, plan: Plan) -> _CoursePrepared:
        import jax

        import jaxslip

        cfg = plan.config
        try:
            plants = jaxslip.stack_models([m.config.model.module for m in plan.members])
        except ValueError as e:
            raise plan.error(
                [
                    Problem(
                        ("sweep",),
                        f"the members cannot be solved in one vmapped call ({e}): sweep only "
                        "values that keep the robot's structure",
                    )
                ]
            ) from None
        with float64_mode():
            worlds = [cfg.course.world(s) for s in cfg.course.seeds]
        stacked = jax.tree.map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *worlds)
        schedules = {s.label: cfg.schedule(s) for s in cfg.setups}
        return _CoursePrepared(plants, stacked, worlds[0], schedules)

    def run(self, plan: Plan, prepared: _CoursePrepared, reporter: Any) -> RunResult:
        with float64_mode():  # the sonar library computes in float64, as its scripts do
            return self._run(plan, prepared, reporter)

    def _run(self, plan: Plan, prepared: _CoursePrepared, reporter: Any) -> RunResult:
        import jax
        import xarray as xr

        from jaxslip.sensing.avoidance import run_course

        cfg = plan.config
        ring, noise, law = cfg.ring.module, cfg.noise.module, cfg.avoidance.module
        dt, t1 = cfg.time.dt, cfg.time.t1
        seeds = np.asarray(cfg.course.seeds)
        start = np.asarray([*cfg.course.start, 0.0], dtype=np.float64)
        solver = cfg.solver.config
        n_mem, n_seed = len(plan.members), len(cfg.course.seeds)
        traces = {}
        for label, sch in prepared.schedules.items():

            def one(plant, world, seed, sch=sch):
                return run_course(
                    jax.random.key(seed), plant, ring, sch, noise, world, law, start, dt, t1,
                    body_radius=cfg.course.body_radius, solver=solver,
                )  # fmt: skip

            f = eqx.filter_jit(
                eqx.filter_vmap(
                    eqx.filter_vmap(one, in_axes=(None, eqx.if_array(0), 0)),
                    in_axes=(eqx.if_array(0), None, None),
                )
            )
            with reporter.stage(
                f"course_{label}",
                f"{label} (T_p = {float(sch.T_p):g} s): {n_mem} member(s) x {n_seed} course "
                f"seed(s), {cfg.time.n_steps} control steps (compiles first)",
            ):
                with float64_mode():
                    r = f(prepared.plants, prepared.worlds, seeds)
                    traces[label] = jax.tree.map(np.asarray, r)

        labels = list(traces)
        stack = {k: np.stack([getattr(traces[s], k) for s in labels], axis=1)
                 for k in ("pose", "speed", "clearance", "errors", "fired", "slip", "result",
                           "contacts")}  # fmt: skip
        # (member, setup, seed, step)
        pose = stack["pose"]
        t = np.asarray(traces[labels[0]].t)[0, 0]
        goal = np.asarray(cfg.avoidance.goal)
        reached = np.hypot(pose[..., 0] - goal[0], pose[..., 1] - goal[1]) <= (
            cfg.course.goal_tolerance
        )
        t_goal = np.where(reached.any(-1), t[np.argmax(reached, axis=-1)], np.nan)
        dev = np.abs(pose[..., 1] - cfg.course.start[1]).max(-1)
        seg = np.hypot(np.diff(pose[..., 0], axis=-1), np.diff(pose[..., 1], axis=-1))
        length = seg.sum(-1) + np.hypot(pose[..., 0, 0] - cfg.course.start[0],
                                        pose[..., 0, 1] - cfg.course.start[1])  # fmt: skip
        touched = stack["contacts"][..., -1]
        acc_err = stack["errors"].sum(-1)
        codes = stack["result"].astype(np.int64)

        names = _result_names()
        data: dict[str, Any] = {}
        dims = ("member", "setup", "seed", "step")
        for i, (nm, unit) in enumerate((("X", "m"), ("Y", "m"), ("psi", "rad"))):
            data[nm] = (dims, pose[..., i], {"units": unit})
        units = {"speed": "m/s", "clearance": "m", "errors": "1", "fired": "1", "slip": "1",
                 "contacts": "1"}  # fmt: skip
        for k, u in units.items():
            data[k] = (dims, stack[k], {"units": u})
        data["result"] = (
            dims,
            codes.astype(np.int16),
            {"long_name": "diffrax result code of the step's solve (0 = ok)"},
        )
        per = {
            "poles_touched": touched,
            "max_lateral_deviation_m": dev,
            "time_to_goal_s": t_goal,
            "path_length_m": length,
            "accepted_erroneous_readings": acc_err,
        }
        for k, v in per.items():
            data[k] = (("member", "setup", "seed"), v)
        member_ok = np.all(codes == 0, axis=(1, 2, 3))
        data["status"] = (
            ("member",),
            np.where(member_ok, 0, 1).astype(np.int16),
            {"long_name": "0: every control step's solve of the member was successful"},
        )
        coords: dict[str, Any] = {
            "member": ("member", np.arange(n_mem)),
            "setup": ("setup", np.asarray(labels)),
            "seed": ("seed", np.asarray(cfg.course.seeds)),
            "step": ("step", np.arange(t.size)),
            "time": ("step", t, {"units": "s", "long_name": "control step end time"}),
            "T_p": ("setup", [float(prepared.schedules[s].T_p) for s in labels], {"units": "s"}),
        }
        for path in plan.sweep_paths:
            vals = [m.values[path] for m in plan.members]
            numeric = all(isinstance(v, int | float) and not isinstance(v, bool) for v in vals)
            arr = (
                np.asarray(vals, dtype=np.float64)
                if numeric
                else np.asarray([str(v) for v in vals])
            )
            coords[plan.coord_names[path]] = ("member", arr, {"config_path": path})
        ds = xr.Dataset(data, coords=coords)
        ds.attrs.update(name=cfg.name, experiment=self.name, vehicle_model="omni_robot")

        statuses, metrics, member_extra = [], [], []
        defs = {
            f"{s}.{k}": f"{s} (T_p = {float(prepared.schedules[s].T_p):g} s): {v}"
            for s in labels
            for k, v in COURSE_METRICS.items()
        }
        for k in range(n_mem):
            bad = codes[k][codes[k] != 0]
            ok = bool(member_ok[k])
            n_bad = int(bad.size)
            statuses.append(
                MemberStatus(
                    ok=ok,
                    result="successful" if ok else names.get(int(bad[0]), str(int(bad[0]))),
                    message="" if ok else f"{n_bad} control step solve(s) not successful",
                    stats={"failed_steps": n_bad, "steps": int(codes[k].size)},
                )
            )
            m: dict[str, float | None] = {}
            runs: dict[str, Any] = {}
            for j, s in enumerate(labels):
                tg = t_goal[k, j]
                m[f"{s}.poles_touched"] = float(touched[k, j].mean())
                m[f"{s}.max_lateral_deviation_m"] = float(dev[k, j].mean())
                m[f"{s}.time_to_goal_s"] = (
                    _finite_or_none(np.nanmean(tg)) if np.isfinite(tg).any() else None
                )
                m[f"{s}.reached_goal_fraction"] = float(np.isfinite(tg).mean())
                m[f"{s}.path_length_m"] = float(length[k, j].mean())
                m[f"{s}.min_clearance_m"] = float(stack["clearance"][k, j].min())
                m[f"{s}.accepted_erroneous_readings"] = float(acc_err[k, j].mean())
                m[f"{s}.max_abs_slip"] = float(stack["slip"][k, j].max())
                runs[s] = {
                    "T_p_s": float(prepared.schedules[s].T_p),
                    "poles_touched": touched[k, j].tolist(),
                    "max_lateral_deviation_m": dev[k, j].tolist(),
                    "time_to_goal_s": [_finite_or_none(x) for x in tg],
                    "accepted_erroneous_readings": acc_err[k, j].tolist(),
                    "min_clearance_m": stack["clearance"][k, j].min(-1).tolist(),
                }
            metrics.append(m)
            member_extra.append({"runs_per_seed": runs})
        return RunResult(
            dataset=ds,
            members=statuses,
            metrics=metrics,
            metric_definitions=defs,
            extra={
                "member_extra": member_extra,
                "time": {"t1_s": t1, "dt_s": dt, "n_steps": cfg.time.n_steps},
                "effective": {
                    "T_wind_s": float(ring.T_wind),
                    "setups_T_p_s": {s: float(prepared.schedules[s].T_p) for s in labels},
                    "conventional_crosstalk_free_T_p_s": _conventional_period(ring),
                    "poles_per_course": int(prepared.world0.circles.shape[0]),
                },
                "status_note": "ok per member: every control step's diffrax solve (all set-ups "
                "and course seeds) returned result code 0; run_course reports no other status",
            },
            context={"world0": prepared.world0},
        )

    def plot(self, name: str, plan: Plan, result: RunResult, path: Path, dpi: int) -> None:
        if name != "paths":  # pragma: no cover - names are validated in the config
            raise ValueError(f"unknown plot {name!r}")
        ds = result.dataset
        cfg = plan.config
        labels = [str(s) for s in ds["setup"].values]
        c = np.asarray(result.context["world0"].circles)
        fig = _figure(12, 2.4 * len(labels) + 1.0)
        axes = np.atleast_1d(fig.subplots(len(labels), 1, sharex=True, squeeze=False)[:, 0])
        body = cfg.course.body_radius or cfg.ring.ring_radius
        for ax, (j, s) in zip(axes, enumerate(labels), strict=True):
            ax.plot(c[:, 0], c[:, 1], "k.", ms=4, label="poles")
            for k in range(ds.sizes["member"]):
                lab = plan.label(plan.members[k]) if plan.sweep_paths else cfg.name
                touched = int(ds["poles_touched"].values[k, j, 0])
                ax.plot(ds["X"].values[k, j, 0], ds["Y"].values[k, j, 0], lw=1.2,
                        label=f"{lab} ({touched} poles touched)")  # fmt: skip
            ax.plot(*cfg.course.start, "go", ms=6)
            ax.plot(*cfg.avoidance.goal, "r*", ms=10)
            ax.axhline(cfg.course.corridor, color="0.5", lw=1.0)
            ax.axhline(-cfg.course.corridor, color="0.5", lw=1.0)
            tp = float(ds["T_p"].values[j])
            ax.set(title=f"{s} (T_p = {tp:g} s), course seed {int(ds['seed'].values[0])}; "
                   f"body radius {body:g} m", ylabel="Y [m]", aspect="equal")  # fmt: skip
            ax.legend(fontsize=7, loc="upper right")
        axes[-1].set_xlabel("X [m]")
        fig.suptitle(_title(plan, "paths through the poles"))
        fig.savefig(path, format="png", dpi=dpi)
