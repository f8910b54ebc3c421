"""jaxslip.plot: figures of library results, every axis with its quantity and unit."""

import numpy as np
import pytest
from matplotlib.figure import Figure

import jaxslip
from jaxslip.plot import trajectories


@pytest.fixture(scope="module")
def batch():
    with jaxslip.float64_mode():
        models = jaxslip.stack_models(
            [
                jaxslip.SingleWheel(
                    curve=jaxslip.PiecewiseLinear(mu_peak=m), torque=jaxslip.Constant(3.0)
                )
                for m in (0.3, 0.8)
            ]
        )
        return models, jaxslip.simulate_batch(models, t1=1.0, n_save=21)


def test_states_draws_every_state_and_output_with_units(batch, tmp_path):
    models, sol = batch
    fig = trajectories.states(sol, models, member_labels=["mu 0.3", "mu 0.8"])
    assert isinstance(fig, Figure)
    drawn = [ax for ax in fig.axes if ax.lines]
    names = [*sol.state_names, *models.output_units()]
    assert len(drawn) == len(sol.to_xarray(models).data_vars) - 2  # not status, num_steps
    labels = {ax.get_ylabel() for ax in drawn}
    assert {"v (m/s)", "thetadot (rad/s)", "slip (1)"} <= labels, labels
    assert all(ax.get_xlabel() == "t (s)" for ax in drawn)
    assert [line.get_label() for line in drawn[0].lines] == ["mu 0.3", "mu 0.8"]
    np.testing.assert_allclose(drawn[1].lines[1].get_ydata(), np.asarray(sol.ys)[1, :, 1])
    fig.savefig(tmp_path / "states.png", dpi=40)
    assert (tmp_path / "states.png").read_bytes()[:4] == b"\x89PNG"
    assert set(names) >= {"x", "v", "slip"}


def test_states_names_what_it_can_draw(batch):
    models, sol = batch
    fig = trajectories.states(sol, models, names=["slip"])
    assert [ax.get_ylabel() for ax in fig.axes if ax.lines] == ["slip (1)"]
    with pytest.raises(ValueError, match=r"no quantity \['omega'\] in the solution; allowed: x, v"):
        trajectories.states(sol, models, names=["omega"])


def _wheel(p):
    model = jaxslip.SingleWheel(
        curve=jaxslip.PiecewiseLinear(mu_peak=p["mu_peak"]), torque=jaxslip.Constant(p["torque"])
    )
    return model, model.default_initial_state()


def _final_speed(model, sol):
    return {"final_v": sol.ys[-1, 1]}


def test_heatmap_of_a_sweep_has_the_grid_on_its_axes_and_the_metric_on_its_colorbar():
    from jaxslip.plot import sweeps

    grid = {"mu_peak": [0.3, 0.6, 0.9], "torque": [1.0, 4.0]}
    with jaxslip.float64_mode():
        res = jaxslip.sweep(_wheel, grid, metrics=_final_speed, t1=0.5, n_save=5,
                            progress=False)  # fmt: skip
    fig = sweeps.heatmap(res, "final_v", units={"torque": "N m", "final_v": "m/s"})
    ax, cbar = fig.axes
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("mu_peak", "torque (N m)")
    assert cbar.get_ylabel() == "final_v (m/s)"
    z = ax.collections[0].get_array().reshape(2, 3)  # (torque, mu_peak)
    np.testing.assert_allclose(z.T.ravel(), res.dataset["final_v"].values)
    with pytest.raises(ValueError, match="no metric 'speed' in the sweep; allowed: final_v"):
        sweeps.heatmap(res, "speed")
