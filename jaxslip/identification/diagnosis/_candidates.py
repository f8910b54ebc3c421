"""The candidate effects of a diagnosis: which, at what start, when absent, and their labels."""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from jaxslip.vehicles import effects as fx
from jaxslip.vehicles.inputs import Sampled
from jaxslip.vehicles.omni_robot import OmniRobot


def candidate_effects(model, channels: Sequence[str]) -> list[fx.AbstractEffect]:
    """Every library effect applicable to ``model``, at the values a candidate fit starts
    from: neutral where the effect has one (then the candidate starts at the baseline),
    else the multiple of the largest command in the effect's ``command_scaled`` (0.8 for
    torque saturation and limit) or 20 ms (actuator lag; the rate limit also at 10 times
    the largest command per second, its bandwidth floored at half the commands' sample
    interval); sensor effects once per measured
    channel; masses set to the model's."""
    robot = isinstance(model, OmniRobot)
    out = []
    for name in fx.EFFECTS.names():
        cls = fx.EFFECTS[name]
        if not cls.screened or (robot and cls is fx.LoadTransfer):
            continue  # a local effect, or not modelled for the robot
        kw = {"mass": model.mass} if "mass" in cls.parameters else {}
        kw.update(cls.neutral)
        for p, (start, _) in cls.command_scaled.items():
            kw[p] = start * _max_command(model)
        if cls is fx.ActuatorLag:
            kw["T"] = 0.02
        if cls is fx.ActuatorRateLimit:  # absent at T_f = 0 (its neutral); starts limiting
            kw.update(T_f=0.02, R=10.0 * _max_command(model), T_min=0.5 * _command_interval(model))
        if cls.kind == "sensor":
            out += [cls(channel=c, **cls.neutral) for c in channels]
        else:
            out.append(cls(**kw))
    return out


def candidate_label(e: fx.AbstractEffect) -> str:
    """A candidate's name in rankings: the effect id, with the channel for a sensor effect
    (``"sensor_bias:v"``)."""
    eid = fx.effect_id(e)
    return f"{eid}:{e.channel}" if e.kind == "sensor" else eid


def _max_command(model) -> float:
    ts = np.linspace(0.0, 1.0, 2)
    if isinstance(model, OmniRobot):
        sigs = model.torques
    else:
        sigs = [model.torque]
    peak = 0.0
    for s in sigs:
        t = np.asarray(getattr(s, "times", ts))
        t = np.linspace(float(t.min()), float(t.max()) + 1.0, 2001)
        peak = max(peak, float(np.max(np.abs(np.asarray(jax.vmap(s)(jnp.asarray(t)))))))
    return max(peak, 1e-6)


def _command_interval(model) -> float:
    """The median sample interval of the sampled commands, s (10 ms if none is sampled)."""
    sigs = model.torques if isinstance(model, OmniRobot) else [model.torque]
    dts = [np.median(np.diff(np.asarray(s.times))) for s in sigs if isinstance(s, Sampled)]
    return float(min(dts)) if dts else 0.01


def _absent(e: fx.AbstractEffect, max_command: float) -> dict[str, float]:
    """Values at which ``e`` is absent (or indistinguishable from absent)."""
    if type(e).command_scaled:
        return {p: absent * max_command for p, (_, absent) in type(e).command_scaled.items()}
    if isinstance(e, fx.ActuatorLag):
        return {"T": 0.0}  # exactly no lag (and no stiff mode)
    return {p: type(e).neutral[p] for p in type(e).fitted_parameters()}


def _typical(e: fx.AbstractEffect, model, data) -> dict[str, float]:
    """Expected magnitude of each parameter started at 0 (conditions the fit)."""
    tau = _max_command(model)
    g = fx.STANDARD_GRAVITY
    m = float(np.asarray(model.mass))
    speed = max(float(np.max(np.abs(np.asarray(data.get(c, [1.0]))))) for c in data)
    if isinstance(e, fx.AbstractSensorEffect):
        rms = float(np.sqrt(np.mean(np.asarray(data[e.channel]) ** 2))) if e.channel in data else 1
        return {"bias": 0.01 * max(rms, 1e-6), "scale_error": 0.01}
    return {
        "c_rr": 0.01,
        "f": 0.01,
        "b": 0.01 * tau / max(speed, 1e-3),
        "T_c": 0.01 * tau,
        "T_s": 0.01 * tau,
        "delta": 0.01,
        "k": 0.1,
        "c_d": 0.01 * m * g / max(speed, 1e-3) ** 2,
        "c_v": 0.01 * m * g / max(speed, 1e-3),
        "angle": 0.01,
    }


def _generalises(general: str, special: str) -> bool:
    """Whether the candidate labelled ``general`` holds ``special`` as a special case
    (:attr:`jaxslip.vehicles.effects.AbstractEffect.special_cases`; labels are effect ids, a sensor
    effect's with ``:channel``)."""
    cls = fx.EFFECTS[general.split(":")[0]]
    return special.split(":")[0] in cls.special_cases
