"""Measured runs: a CSV file of one run, read into a :class:`~jaxslip.MeasuredRun`.

The measured-data format (the same for :func:`jaxslip.fit_dynamics`,
:func:`jaxslip.diagnose` and their CLI kinds): one CSV file per run (see
:mod:`jaxslip.io.tables` for the rules of the file itself) with

* a **time column**, s, strictly increasing; the run starts at its first sample;
* **channel columns**: each a state of the vehicle (single wheel: ``x``, ``v``, ``theta``,
  ``thetadot``; robot: ``V1``, ``psidot``, ``thetadot1``, ...) or a derived output
  (``slip``, ``mu``, ``slip1``, ``traction1``, ...), in the quantity's unit;
* optional **sigma columns**: a channel's per-sample noise standard deviation (its unit,
  > 0), or one noise level per channel given beside the file;
* optional **input columns**: the vehicle's input signals (single wheel: ``torque``;
  robot: ``torques.0``, ``torques.1``, ``torques.2``, N m), each placed in the model as a
  :class:`~jaxslip.Sampled` signal through the column's samples.

:func:`read_run` does it all for one file. Its steps are functions of their own
(:func:`read_columns`, :func:`place_inputs`, :func:`initial_state`, :func:`noise_levels`),
so that a caller that checks a whole config (the CLI) reports every problem at once: a
problem with the file is a located :class:`~jaxslip.io.DataFileError` (``key`` names the
argument at fault), a problem with the arguments against the model is a
:class:`RunFormatError` that lists every problem, each with the argument path at fault.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from jaxslip._fields import path_text
from jaxslip.identification.diagnosis import MeasuredRun
from jaxslip.io.tables import CsvText, DataFileError, Table, load_csv
from jaxslip.vehicles.inputs import AbstractSignal, Sampled
from jaxslip.vehicles.omni_robot import OmniRobot
from jaxslip.vehicles.single_wheel import SingleWheel

__all__ = [
    "INTERPOLATIONS",
    "RunColumns",
    "RunFormatError",
    "RunProblem",
    "channel_problems",
    "initial_state",
    "input_targets",
    "node_at",
    "noise_levels",
    "path_text",
    "place_inputs",
    "read_columns",
    "read_run",
]

INTERPOLATIONS = ("linear", "cubic")
"""Interpolations of an input column (:class:`~jaxslip.Sampled` ``method``)."""

_WHEEL_ANGLES = ("theta1", "theta2", "theta3")  # robot states only with wheel_angles=True

Key = tuple[str | int, ...]


@dataclasses.dataclass(frozen=True)
class RunProblem:
    """One problem of a run's arguments against its model.

    Attributes:
        key: the argument at fault and the path below it (``("inputs", "torques.3")``,
            ``("initial_state", "v")``, ``("channels", "slip9")``).
        message: what is wrong and what is allowed.
        value: the offending value (``None`` where there is none).
    """

    key: Key
    message: str
    value: Any = None


class RunFormatError(ValueError):
    """The arguments of a run do not fit its model; :attr:`problems` lists every one."""

    def __init__(self, problems: Sequence[RunProblem]):
        self.problems = list(problems)
        lines = [f"{'.'.join(map(str, p.key))}: {p.message}" for p in self.problems]
        super().__init__("; ".join(lines) if len(lines) == 1 else "\n  " + "\n  ".join(lines))


def _vehicle_label(model: Any) -> str:
    if isinstance(model, SingleWheel):
        return "the single wheel"
    if isinstance(model, OmniRobot):
        return "the omni robot"
    return type(model).__name__


# ---------------------------------------------------------------------------------------
# Paths into a model


def node_at(module: Any, path: str) -> Any:
    """The node of ``module`` at a dotted path (``torques.0``)."""
    node = module
    for p in path.split("."):
        node = node[int(p)] if p.isdigit() else getattr(node, p)
    return node


def input_targets(model: Any) -> list[str]:
    """Dotted paths of a model's input signals: what an input column may be placed at."""
    import jax.tree_util as jtu

    is_signal = lambda x: isinstance(x, AbstractSignal)  # noqa: E731
    flat = jtu.tree_flatten_with_path(model, is_leaf=is_signal)[0]
    return [path_text(path) for path, leaf in flat if is_signal(leaf)]


# ---------------------------------------------------------------------------------------
# The columns of one file


@dataclasses.dataclass(frozen=True)
class RunColumns:
    """The columns of one run's file, read and checked.

    Attributes:
        table: the numeric columns read (:class:`~jaxslip.io.Table`).
        time_column: the time column's name.
        channels: channel -> column, in file order where they were not named.
        auto_channels: whether the channels were every column besides the others.
        sigma_columns: channel -> column of its per-sample noise standard deviation.
        inputs: input target -> (column, the argument path that named it), lists expanded
            (``torques: [a, b, c]`` -> ``torques.0``, ``torques.1``, ``torques.2``).
    """

    table: Table
    time_column: str
    channels: dict[str, str]
    auto_channels: bool
    sigma_columns: dict[str, str]
    inputs: dict[str, tuple[str, Key]]

    @property
    def times(self) -> np.ndarray:
        """Sample times, s, shape ``(n,)``."""
        return self.table[self.time_column]

    def series(self) -> dict[str, np.ndarray]:
        """Channel -> measured values, shape ``(n,)`` each."""
        return {ch: self.table[col] for ch, col in self.channels.items()}

    def sigma_series(self) -> dict[str, np.ndarray]:
        """Channel -> per-sample noise standard deviation from its sigma column."""
        return {ch: self.table[col] for ch, col in self.sigma_columns.items()}

    def input_signals(self, interpolation: str = "linear") -> dict[str, Sampled]:
        """Input target -> the :class:`~jaxslip.Sampled` signal through its column."""
        return {
            target: Sampled(times=self.times, values=self.table[col], method=interpolation)
            for target, (col, _) in self.inputs.items()
        }


def _expand_inputs(
    inputs: Mapping[str, str | Sequence[str]], path: Path
) -> dict[str, tuple[str, Key]]:
    out: dict[str, tuple[str, Key]] = {}
    for k, c in inputs.items():
        items = (
            [(k, c, ("inputs", k))]
            if isinstance(c, str)
            else [(f"{k}.{i}", x, ("inputs", k, i)) for i, x in enumerate(c)]
        )
        for target, col, key in items:
            if target in out:
                raise DataFileError(
                    f"input target {target!r} is given twice (also as "
                    f"{'.'.join(str(x) for x in out[target][1])})",
                    path=path,
                    key=key,
                )
            out[target] = (col, key)
    return out


def read_columns(
    text: CsvText,
    *,
    time_column: str = "time",
    channels: Mapping[str, str] | None = None,
    sigma_columns: Mapping[str, str] | None = None,
    inputs: Mapping[str, str | Sequence[str]] | None = None,
    min_rows: int = 3,
) -> RunColumns:
    """Read and check the columns of one run (see the module docstring).

    Arguments:
        text: the file, from :func:`~jaxslip.io.load_csv`.
        time_column: the column of sample times, s.
        channels: channel -> column; ``None``: every column besides the time, sigma and
            input columns, each named as a channel.
        sigma_columns: channel -> column of its noise standard deviation (> 0).
        inputs: input target -> column, or a list of columns for ``TARGET.0``, ...
        min_rows: the fewest samples accepted.

    Raises:
        DataFileError: at the first problem; ``key`` is the argument at fault
            (``"time_column"``, ``"channels"``, ``"sigma_columns"``, ``("inputs", "torque")``,
            or ``"file"``).
    """
    sigma_columns = dict(sigma_columns or {})
    expanded = _expand_inputs(dict(inputs or {}), text.path)
    input_cols = {c for c, _ in expanded.values()}
    sigma_cols = set(sigma_columns.values())
    auto = channels is None
    if auto:
        chans = {
            h: h
            for h in text.header
            if h != time_column and h not in sigma_cols and h not in input_cols
        }
        text.index_of(time_column, "time_column")
        if not chans:
            raise DataFileError(
                f"{text.path}: no channel columns besides the time column {time_column!r}"
                + (" and the input columns" if input_cols else "")
                + f"; {text.columns_text()}",
                path=text.path,
            )
    else:
        chans = dict(channels)
        if not chans:
            raise DataFileError("name at least one channel", path=text.path, key="channels")
    for ch in sigma_columns:
        if ch not in chans:
            raise DataFileError(
                f"a sigma column for {ch!r}, which is not a data channel (channels: "
                f"{', '.join(chans)})",
                path=text.path,
                key="sigma_columns",
            )
    keys: dict[str, str | Key] = {time_column: "time_column"}
    keys.update({c: "sigma_columns" for c in sigma_columns.values()})
    keys.update({} if auto else {c: "channels" for c in chans.values()})
    keys.update({c: key for c, key in expanded.values()})
    cols = [time_column, *chans.values(), *sigma_columns.values()]
    cols += [c for c, _ in expanded.values()]
    table = text.numeric(cols, time_column=time_column, min_rows=min_rows, keys=keys)
    for col in sigma_columns.values():
        table.check_positive(col, "a noise standard deviation", key="sigma_columns")
    return RunColumns(table, time_column, chans, auto, sigma_columns, expanded)


# ---------------------------------------------------------------------------------------
# The run against its model


def place_inputs(model: Any, signals: Mapping[str, AbstractSignal], keys=None) -> Any:
    """``model`` with each signal placed at its input target (``torque``, ``torques.1``).

    Arguments:
        model: a vehicle model.
        signals: input target -> signal (:meth:`RunColumns.input_signals`).
        keys: input target -> argument path named in a problem (default ``("inputs", target)``).

    Raises:
        RunFormatError: for every target the model has no input signal at (the allowed
            targets named).
    """
    import equinox as eqx

    keys = dict(keys or {})
    targets = input_targets(model)
    problems = []
    for target, signal in signals.items():
        if target not in targets:
            stems = sorted({t.rsplit(".", 1)[0] for t in targets if "." in t})
            hint = "".join(f" (or {s}: [COLUMN, ...])" for s in stems)
            problems.append(
                RunProblem(
                    keys.get(target, ("inputs", target)),
                    f"unknown input target {target!r} of {_vehicle_label(model)}; allowed: "
                    f"{', '.join(targets)}{hint}",
                    target,
                )
            )
        else:
            model = eqx.tree_at(lambda m, t=target: node_at(m, t), model, signal)
    if problems:
        raise RunFormatError(problems)
    return model


def channel_problems(model: Any, channels: Sequence[str], *, auto: bool = False, path=None):
    """A :class:`RunProblem` for every channel that is neither a state nor an output."""
    states = tuple(model.state_names)
    outputs = model.output_names()
    what = _vehicle_label(model)
    out = []
    for ch in channels:
        if ch not in states and ch not in outputs:
            key = ("file",) if auto else ("channels", ch)
            col = f"column {ch!r} of {path}" if auto else f"channel {ch!r}"
            out.append(
                RunProblem(
                    key,
                    f"{col} is not a channel of {what}: states {', '.join(states)}; outputs "
                    f"{', '.join(outputs)}"
                    + (" (name the channel columns with data.channels)" if auto else ""),
                    ch,
                )
            )
    return out


def initial_state(
    model: Any,
    given: Mapping[str, float] | None = None,
    *,
    from_data: bool = False,
    first_samples: Mapping[str, float] | None = None,
) -> np.ndarray:
    """The initial state vector, in ``model.state_names`` order.

    Arguments:
        model: the vehicle model.
        given: state name -> value (the state's unit); states left out are 0 (rest).
        from_data: the states that are data channels start at their first sample.
        first_samples: channel -> its first measured sample (for ``from_data``).

    Raises:
        RunFormatError: a name that is no state; a state both given and taken from the
            data; ``from_data`` with no channel that is a state.
    """
    what = _vehicle_label(model)
    states = tuple(model.state_names)
    measured = {s: float(v) for s, v in (first_samples or {}).items() if s in states}
    y0 = np.zeros(len(states))
    problems = []
    for name, x in (given or {}).items():
        if name not in states:
            extra = ""
            if name in _WHEEL_ANGLES and isinstance(model, OmniRobot):
                extra = " (the wheel angles are dropped: wheel_angles is false)"
            problems.append(
                RunProblem(
                    ("initial_state", name),
                    f"{name!r} is not a state of {what}{extra}; states: {', '.join(states)}",
                    x,
                )
            )
        elif from_data and name in measured:
            problems.append(
                RunProblem(
                    ("initial_state", name),
                    f"{name} is a data channel, which from_data starts at its first "
                    f"sample ({measured[name]:g}); remove it here, or from_data",
                    x,
                )
            )
        else:
            y0[states.index(name)] = x
    if from_data:
        if not measured:
            problems.append(
                RunProblem(
                    ("initial_state", "from_data"),
                    f"no data channel is a state of {what} (states: {', '.join(states)})",
                    True,
                )
            )
        for name, x in measured.items():
            y0[states.index(name)] = x
    if problems:
        raise RunFormatError(problems)
    return y0


def noise_levels(
    channels: Sequence[str],
    sigma: float | Mapping[str, float] | None = None,
    sigma_series: Mapping[str, np.ndarray] | None = None,
) -> dict[str, Any] | float | None:
    """The ``sigma`` argument of :func:`jaxslip.fit_dynamics` from a run's noise levels.

    Arguments:
        channels: the run's channels.
        sigma: a noise level for every channel, or channel -> level (channel units).
        sigma_series: channel -> per-sample level from its sigma column.

    Returns:
        ``None`` (no level given: the fit estimates it), one number for every channel, or
        channel -> level (scalar or per-sample).

    Raises:
        RunFormatError: a channel given a level twice (in ``sigma`` and as a column), or a
            level for a name that is no channel.
    """
    cols = dict(sigma_series or {})
    problems = []
    if isinstance(sigma, Mapping):
        for ch in sigma:
            if ch not in channels:
                problems.append(
                    RunProblem(
                        ("sigma", ch),
                        f"{ch!r} is not a data channel; channels: {', '.join(channels)}",
                    )
                )
            elif ch in cols:
                problems.append(
                    RunProblem(
                        ("sigma", ch),
                        f"{ch!r} has a sigma column too (data.sigma_columns); give one of the two",
                    )
                )
    if problems:
        raise RunFormatError(problems)
    if sigma is None and not cols:
        return None
    if not isinstance(sigma, Mapping) and sigma is not None and not cols:
        return float(sigma)
    out: dict[str, Any] = dict(cols)
    if isinstance(sigma, Mapping):
        out.update({ch: float(v) for ch, v in sigma.items()})
    elif sigma is not None:
        out.update({ch: float(sigma) for ch in channels if ch not in cols})
    return out


def read_run(
    path: str | Path,
    model: SingleWheel | OmniRobot,
    *,
    time_column: str = "time",
    channels: Mapping[str, str] | None = None,
    sigma_columns: Mapping[str, str] | None = None,
    sigma: float | Mapping[str, float] | None = None,
    inputs: Mapping[str, str | Sequence[str]] | None = None,
    input_interpolation: str = "linear",
    initial: Mapping[str, float] | str | None = "from_data",
    name: str | None = None,
    role: str = "train",
) -> MeasuredRun:
    """Read one measured run from a CSV file (see the module docstring for the format).

    Arguments:
        path: the CSV file.
        model: the baseline vehicle (a :class:`~jaxslip.SingleWheel` or an open-loop
            :class:`~jaxslip.OmniRobot`); its input signals named in ``inputs`` are
            replaced by the file's columns.
        time_column, channels, sigma_columns, inputs: the columns (:func:`read_columns`).
        sigma: noise standard deviation of the channels without a sigma column: one number,
            or channel -> number (channel units). Every channel needs one.
        input_interpolation: ``"linear"`` (exact for piecewise-linear inputs sampled at
            their corners) or ``"cubic"`` (C1 Hermite).
        initial: the initial state: ``"from_data"`` (the states that are channels start at
            their first sample, the others at 0), ``None`` (every state 0: at rest), a
            mapping state -> value (the others 0), or ``{"from_data": True, STATE: VALUE,
            ...}`` for both.
        name: the run's name in reports (default: the file's stem).
        role: ``"train"`` or ``"validate"`` (held out).

    Returns:
        A :class:`~jaxslip.MeasuredRun` that :func:`jaxslip.diagnose` takes (its ``model``,
        ``ts``, ``data``, ``sigma`` and ``y0`` are also what :func:`jaxslip.fit_dynamics`
        takes).

    Raises:
        DataFileError: a problem with the file, located (file, line, row, column) and with
            ``key`` naming the argument at fault.
        RunFormatError: the arguments do not fit the model (every problem listed).
        ValueError: ``input_interpolation`` or ``initial`` not allowed.
    """
    if input_interpolation not in INTERPOLATIONS:
        raise ValueError(
            f"input_interpolation must be one of {', '.join(INTERPOLATIONS)}, got "
            f"{input_interpolation!r}"
        )
    if not isinstance(model, (SingleWheel, OmniRobot)):
        raise TypeError(f"model must be a SingleWheel or an OmniRobot, got {type(model).__name__}")
    if initial is None or initial == "from_data":
        given, from_data = {}, initial == "from_data"
    elif isinstance(initial, Mapping):
        given = {k: v for k, v in initial.items() if k != "from_data"}
        from_data = bool(initial.get("from_data", False))
    else:
        raise ValueError(
            f"initial must be 'from_data', a mapping of state names to values, or None, got "
            f"{initial!r}"
        )
    text = load_csv(path)
    cols = read_columns(
        text,
        time_column=time_column,
        channels=channels,
        sigma_columns=sigma_columns,
        inputs=inputs,
    )
    problems: list[RunProblem] = []
    try:
        model = place_inputs(
            model,
            cols.input_signals(input_interpolation),
            {t: k for t, (_, k) in cols.inputs.items()},
        )
    except RunFormatError as e:
        problems += e.problems
    problems += channel_problems(model, list(cols.channels), auto=cols.auto_channels, path=path)
    series = cols.series()
    y0 = None
    try:
        y0 = initial_state(
            model,
            given,
            from_data=from_data,
            first_samples={k: v[0] for k, v in series.items()},
        )
    except RunFormatError as e:
        problems += e.problems
    try:
        levels = noise_levels(list(cols.channels), sigma, cols.sigma_series())
    except RunFormatError as e:
        problems += e.problems
        levels = None
    if not problems:
        per = levels if isinstance(levels, dict) else {}
        if levels is not None and not isinstance(levels, dict):
            per = {ch: levels for ch in cols.channels}
        missing = [ch for ch in cols.channels if ch not in per]
        if missing:
            problems.append(
                RunProblem(
                    ("sigma",),
                    f"no noise level for channels {missing}: give sigma_columns or sigma",
                )
            )
    if problems:
        raise RunFormatError(problems)
    return MeasuredRun(
        name or Path(path).stem,
        model,
        cols.times,
        series,
        per,
        y0,
        role,
    )
