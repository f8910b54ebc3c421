"""Sweep executors: a process pool gives the same dataset as the in-process default."""

import jax.numpy as jnp
import numpy as np
import pytest

import jaxslip as js
from jaxslip.simulation.executors import InProcessExecutor, ProcessExecutor


def build(p):
    """Module-level (picklable) builder: a short closed-loop circle run."""
    model = js.ClosedLoop(
        js.OmniRobot(curve=js.PiecewiseLinear(mu_peak=p["mu_peak"]), wheel_angles=False),
        js.ModelBased(kp=p["kp"], kv=2.0 * jnp.sqrt(p["kp"])),
        js.Circle(radius=2.0, period=20.0),
    )
    return model, model.initial_state("rest")


def metrics(model, sol):
    return js.control.metrics.tracking_metrics(model, sol)


def test_process_executor_rejects_bad_worker_count():
    with pytest.raises(ValueError, match="workers"):
        ProcessExecutor(0)


@pytest.mark.slow
def test_process_executor_matches_in_process(tmp_path):
    grid = {"mu_peak": [0.1, 0.5], "kp": [1.0, 2.0, 3.0]}
    kw = dict(metrics=metrics, t1=2.0, n_save=21, chunk_size=2, progress=False,
              config=js.SolverConfig("Rodas5", linear_solver="inverse"))  # fmt: skip
    a = js.sweep(build, grid, executor=InProcessExecutor(), **kw)
    b = js.sweep(build, grid, executor=ProcessExecutor(2), store=tmp_path / "s.zarr", **kw)
    assert b.complete
    for name in ("max_radial_error_m", "rms_tracking_error_m", "peak_abs_slip", "status"):
        np.testing.assert_allclose(b.dataset[name].values, a.dataset[name].values, rtol=1e-12)


def test_a_shipped_task_is_its_solver_on_its_pieces():
    import pytest

    from jaxslip.simulation.executors import AbstractShippedTask

    class Squares(AbstractShippedTask):
        def __init__(self):
            self.solver = lambda piece: (piece * piece, 0.0)

        def piece(self, i):
            return i + 1

    assert dict(InProcessExecutor().map(Squares(), range(3))) == {
        0: (1, 0.0),
        1: (4, 0.0),
        2: (9, 0.0),
    }

    class NoPiece(AbstractShippedTask):
        solver = None

    with pytest.raises(TypeError, match="abstract"):
        NoPiece()
