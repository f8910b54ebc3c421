"""The sections both sonar kinds share (``sonar_rates``, ``sonar_course``; timing
quantities carry the paper's names)::

    ring:   {n_sensors: 24, ring_radius: 0.6, beam_width_deg: 25.0, max_range: 3.0,
             T_wind: null, speed_of_sound: 343.0, echo_threshold: 0.02,
             reference_diameter: 0.1, heading_offset_deg: 0.0, walls: specular}
    noise:  {noise_rate: 0.5, foreign_period: 0.1, foreign_exposure: 0.1, jitter: 2.0e-5,
             error_tolerance: 5.0e-4}
    timing: {T_delta: 1.0e-3, T_wait_a: null, T_wait_b: null, wait_step_factor: 1.5,
             wait_levels: 12, stride: 7}          # sonar_rates adds T_p: [periods, s]

Every section is validated into the library's objects (``SonarRing``, ``NoiseModel``,
``AvoidanceLaw``, ``OmniRobot``) once, during validation, outside any jit.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np
from pydantic import Field, model_validator

from jaxslip.cli.config import ExperimentConfig, SolverSection, SweepConfig, TimeConfig
from jaxslip.cli.fields import Finite, Integer, StrictModel, Text, _fail_at
from jaxslip.cli.specs import ModuleSpec
from jaxslip.sensing import sonar

__all__ = ["EerufTiming", "SonarNoiseConfig", "SonarRingConfig"]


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
