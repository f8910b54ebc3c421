"""``jaxslip validate`` / ``jaxslip run`` of the backhoe-loader kinds: the shipped configs
validate, bad input is located, and tiny versions run end to end."""

import contextlib
import io
import json
import textwrap
from pathlib import Path

import pytest
import xarray as xr

from jaxslip.cli import main
from jaxslip.io.store import SUMMARY, TRAJECTORIES

pytestmark = pytest.mark.usefixtures("release_compiled_programs")

CONFIGS = Path(__file__).parent.parent / "configs"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

# Tiny and coarse: an explicit solver (cheap to compile), a short ride, few sinusoids. The
# ride and the sweep both solve 4 members on the same grid, so they share one compilation.
# The road is level to x = 1.5 m and fully rough from 1.7 m: the last quarter of a 1 s
# ride at 15 km/h is rough (the figures are reduced over the rough part).
COMMON = """\
road: {road_class: E, seeds: [0], num_waves: 8, fade_in: 0.2, start: 1.5}
time: {t0: 0.0, t1: 1.0, n_save: 7}
solver: {name: Tsit5, rtol: 1e-5, atol: 1e-7, max_steps: 20000}
"""
RIDE = (
    """\
name: tiny_ride
experiment: loader_ride
ride: {speed_kmh: 15.0, payloads_kg: [0.0, 2000.0]}
output: {plots: [fig5, fig6, fig7], dpi: 30}
"""
    + COMMON
)
SWEEP = (
    """\
name: tiny_sweep
experiment: loader_speed_sweep
ride: {speeds_kmh: [15.0, 20.0], payloads_kg: [0.0]}
output: {plots: [liftoff, speed_loss], dpi: 30}
"""
    + COMMON
)
# The optimisation averages over the rough part of the ride only: the road is level up to
# x = 1.5 m and fades in over 0.2 m, so the last third of a 1 s ride at 15 km/h is rough
# (the rear axle starts 1.15 m behind the machine's centre, which starts at x = 0).
OPTIMISE = """\
name: tiny_opt
experiment: loader_optimise
optimise:
  parameters: {c2: {lower: 5.0e5, upper: 2.5e6}}
  steps: 2
  gradient: forward
  speed_kmh: 15.0
output: {plots: [history, before_after], dpi: 30}
road: {road_class: E, seeds: [0], num_waves: 8, fade_in: 0.2, start: 1.5}
time: {t0: 0.0, t1: 1.0, n_save: 13}
solver: {name: Tsit5, rtol: 1e-5, atol: 1e-7, max_steps: 20000}
"""


def run(tmp_path, text, *extra):
    path = tmp_path / "config.yaml"
    path.write_text(textwrap.dedent(text))
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = main([*extra, str(path)] if extra[:1] == ("validate",) else
                    ["run", str(path), "--out", str(tmp_path / "out"), "--quiet"])  # fmt: skip
    return code, err.getvalue()


@pytest.mark.parametrize("name", ["loader_ride", "loader_speed_sweep", "loader_optimise"])
def test_shipped_configs_validate(name):
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(["validate", str(CONFIGS / f"{name}.yaml")])
    assert code == 0, err.getvalue()


@pytest.mark.parametrize(
    "change, where",
    [
        (("speed_kmh: 15.0", "speed_kmh: -3"), "speed_kmh"),
        (("road_class: E", "road_class: Q"), "road_class"),
        (("payloads_kg: [0.0, 2000.0]", "payloads_kg: [0.0, abc]"), "payloads_kg"),
    ],
)
def test_bad_ride_input_is_located(tmp_path, change, where):
    code, err = run(tmp_path, RIDE.replace(*change), "validate")
    assert code != 0
    assert where in err


def test_bad_optimise_parameter(tmp_path):
    text = OPTIMISE.replace("c2: {lower: 5.0e5, upper: 2.5e6}", "tire: {lower: 1, upper: 2}")
    code, err = run(tmp_path, text, "validate")
    assert code != 0 and "tire" in err and "allowed" in err
    text = OPTIMISE.replace("lower: 5.0e5, upper: 2.5e6", "lower: 3.0e6, upper: 2.5e6")
    code, err = run(tmp_path, text, "validate")
    assert code != 0 and "lower" in err


def test_ride_too_short_for_its_figures_is_refused(tmp_path):
    code, err = run(tmp_path, SWEEP.replace("speeds_kmh: [15.0, 20.0]", "speeds_kmh: [5.0]"),
                    "validate")  # fmt: skip
    assert code != 0 and "time.t1" in err and "at 5 km/h" in err


def test_ride_too_short_for_the_optimisation_is_refused(tmp_path):
    # The objective averages over the rough road; a ride that ends before it would give
    # 0/0 (it did: a NaN objective at the first evaluation). Refused before any solve.
    code, err = run(tmp_path, OPTIMISE.replace("t1: 1.0", "t1: 0.5"), "validate")
    assert code != 0 and "time.t1" in err and "too short" in err and "at least" in err
    code, err = run(tmp_path, OPTIMISE.replace("start: 1.5", "start: 3.0"), "validate")
    assert code != 0 and "time.t1" in err
    code, err = run(tmp_path, OPTIMISE.replace("start: 1.5", "start: 0.0"), "validate")
    assert code != 0 and "road.start" in err


@pytest.mark.slow
@pytest.mark.parametrize("text, plots", [(RIDE, ["fig5", "fig6", "fig7"]),
                                         (SWEEP, ["liftoff", "speed_loss"])])  # fmt: skip
def test_tiny_rides_run(tmp_path, text, plots):
    code, err = run(tmp_path, text)
    assert code == 0, err
    out = tmp_path / "out"
    summary = json.loads((out / SUMMARY).read_text())
    ds = xr.open_zarr(out / TRAJECTORIES)
    assert dict(ds.sizes) == {"ride": 4, "time": 7}
    assert {"p1", "p2", "p3", "p4", "forward_speed", "seat_acc_z"} <= set(ds.data_vars)
    assert ds["forward_speed"].attrs["units"] == "m/s" and ds["p2"].attrs["units"] == "1"
    for p in plots:
        assert (out / f"{p}.png").read_bytes()[:8] == PNG_MAGIC
    assert json.dumps(summary)  # serialisable
    assert all(r["rough_samples"] > 0 for r in summary["rides"])  # reached the rough road
    text_summary = (out / SUMMARY).read_text()
    assert "liftoff_rear" in text_summary and "speed_loss_pct" in text_summary


@pytest.mark.slow
def test_tiny_optimise_runs(tmp_path):
    code, err = run(tmp_path, OPTIMISE)
    assert code == 0, err
    out = tmp_path / "out"
    text = (out / SUMMARY).read_text()
    assert "initial_params" in text and "loss_history" in text
    assert (out / "history.png").read_bytes()[:8] == PNG_MAGIC
    # One line per evaluation, written as it went (kept if a run stops).
    lines = [json.loads(x) for x in (out / "history.jsonl").read_text().splitlines()]
    loss = json.loads(text)["loss_history"]
    assert [x["evaluation"] for x in lines] == list(range(1, len(loss) + 1))
    assert [x["loss"] for x in lines] == pytest.approx(loss)
