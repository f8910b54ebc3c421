"""Float64 policy (``jaxslip._precision``): jaxslip computes in float64 without flipping JAX's
process-wide default.

The conftest enables ``jax_enable_x64`` in this process, so the policy is checked in a fresh
subprocess where x64 is off, and its numbers are compared with an in-process float64 solve.
"""

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import jaxslip

SCRIPT = textwrap.dedent(
    """
    import json
    import jax
    import jax.numpy as jnp
    import numpy as np

    out = {"x64_before_import": bool(jax.config.jax_enable_x64)}
    import jaxslip

    out["default_after_import"] = str(jnp.ones(1).dtype)
    out["x64_after_import"] = bool(jax.config.jax_enable_x64)

    curve = jaxslip.PiecewiseLinear(mu_peak=0.3)
    model = jaxslip.SingleWheel(
        curve=curve,
        torque=jaxslip.Trapezoid(peak=1.5, t_start=0.5, t_rise=1.0, t_hold=2.0, t_fall=1.0),
        mass=2.0,
    )
    leaves = jax.tree.leaves(model)
    out["leaf_types"] = sorted({type(x).__name__ for x in leaves})
    out["leaf_dtypes"] = sorted({str(x.dtype) for x in leaves})
    out["mu_peak_exact"] = float(curve.mu_peak) == 0.3  # float32 would be 0.30000001192...
    out["stacked_dtype"] = str(jaxslip.stack_models([model, model]).curve.mu_peak.dtype)

    sol = jaxslip.simulate(model, t1=3.0, n_save=5)
    out["ys_dtype"] = str(sol.ys.dtype)
    out["ts_dtype"] = str(sol.ts.dtype)
    out["failures"] = sol.failures()
    out["ys"] = np.asarray(sol.ys).tolist()

    # A user's transformations in the default float32 mode, through simulate (an explicit
    # solver: small programs): grad and jit are refused with what to do, an eager vmap runs,
    # and grad under float64_mode matches central differences of float64 solves.
    cfg = jaxslip.SolverConfig("Tsit5", rtol=1e-10, atol=1e-12)

    def final_v(mu):
        m = jaxslip.SingleWheel(curve=jaxslip.PiecewiseLinear(mu_peak=mu), torque=model.torque,
                                mass=2.0)
        return jaxslip.simulate(m, t1=3.0, n_save=5, config=cfg).ys[-1, 1]

    for name, call in (("grad", lambda: jax.grad(final_v)(0.3)),
                       ("jit", lambda: jax.jit(final_v)(0.3))):
        try:
            call()
            out[f"{name}_error"] = None
        except Exception as e:  # the failure, as the user would see it
            out[f"{name}_error"] = f"{type(e).__name__}: {e}"[:800]
    out["vmap"] = np.asarray(jax.vmap(final_v)(jnp.array([0.3, 0.4]))).tolist()
    with jaxslip.float64_mode():
        out["grad"] = float(jax.grad(final_v)(0.3))
    h = 1e-5
    out["grad_fd"] = (float(final_v(0.3 + h)) - float(final_v(0.3 - h))) / (2 * h)
    out["final_v"] = [float(final_v(0.3)), float(final_v(0.4))]

    out["default_after_simulate"] = str(jnp.ones(1).dtype)
    out["x64_after_simulate"] = bool(jax.config.jax_enable_x64)
    out["python_float_after"] = str(jnp.asarray(0.1).dtype)
    with jaxslip.float64_mode():
        out["inside_float64_mode"] = str(jnp.ones(1).dtype)
    out["after_float64_mode"] = str(jnp.ones(1).dtype)
    print("RESULT" + json.dumps(out))
    """
)


_PROCESS: subprocess.Popen | None = None


def start_float32_process() -> subprocess.Popen:
    """Start the x64-off subprocess (once). The conftest calls this right after collection,
    so that it runs on the second core while the other tests run."""
    global _PROCESS
    if _PROCESS is None:
        env = {k: v for k, v in os.environ.items() if k != "JAX_ENABLE_X64"}
        env["JAX_PLATFORMS"] = "cpu"
        _PROCESS = subprocess.Popen(
            [sys.executable, "-c", SCRIPT],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
    return _PROCESS


@pytest.fixture(scope="module")
def float32_process():
    proc = start_float32_process()
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr[-3000:]
    line = next(x for x in stdout.splitlines() if x.startswith("RESULT"))
    return json.loads(line[len("RESULT") :])


def test_import_keeps_float32_default(float32_process):
    out = float32_process
    assert out["x64_before_import"] is False
    assert out["x64_after_import"] is False
    assert out["default_after_import"] == "float32"


def test_simulate_returns_float64_and_restores_the_default(float32_process):
    out = float32_process
    assert out["failures"] == []
    assert out["ys_dtype"] == "float64"
    assert out["ts_dtype"] == "float64"
    assert out["default_after_simulate"] == "float32"
    assert out["x64_after_simulate"] is False
    assert out["python_float_after"] == "float32"
    assert out["inside_float64_mode"] == "float64"
    assert out["after_float64_mode"] == "float32"


def test_parameters_are_stored_as_float64(float32_process):
    out = float32_process
    assert out["leaf_types"] == ["ndarray"]
    assert out["leaf_dtypes"] == ["float64"]
    assert out["mu_peak_exact"] is True
    assert out["stacked_dtype"] == "float64"


def test_float32_process_matches_float64_solve(float32_process):
    """Not just the dtype: the numbers are a float64 solve's (float32 would differ ~1e-7)."""
    model = jaxslip.SingleWheel(
        curve=jaxslip.PiecewiseLinear(mu_peak=0.3),
        torque=jaxslip.Trapezoid(peak=1.5, t_start=0.5, t_rise=1.0, t_hold=2.0, t_fall=1.0),
        mass=2.0,
    )
    ref = np.asarray(jaxslip.simulate(model, t1=3.0, n_save=5).ys)
    np.testing.assert_allclose(np.array(float32_process["ys"]), ref, rtol=1e-12, atol=1e-14)
    assert np.abs(ref).max() > 1.0


def test_a_users_transformations_in_float32_mode(float32_process):
    """jax.grad / jax.jit traced in float32 of a function calling simulate: one clear
    message that names the fix (not a dtype error deep in the solver); an eager vmap runs;
    the fix (float64_mode) gives the finite-difference gradient."""
    out = float32_process
    for name in ("grad", "jit"):
        msg = out[f"{name}_error"]
        assert msg is not None and msg.startswith("TypeError: jaxslip.simulate was called"), msg
        assert "jaxslip.float64_mode()" in msg and "jax_enable_x64" in msg
    # float32 inputs (mu 0.3 as 0.30000001): a float64 solve of them, 1e-9 from 0.3 exactly
    np.testing.assert_allclose(out["vmap"], out["final_v"], rtol=1e-7)
    assert out["grad"] == pytest.approx(out["grad_fd"], rel=1e-6) and abs(out["grad"]) > 1e-2
