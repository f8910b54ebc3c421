"""The unsprung backhoe loader (jaxslip.vehicles.loader) and its roads (jaxslip.vehicles.roads).

References: the analytic static loads (forces and moments balance), the exact energy
balance of the Lagrangian model (conservative without damping and friction, dissipative
with them), symmetry, and finite differences. The solves share one compiled structure
(same road class, curves, solver and save grid) to keep the default tests short.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxslip
from jaxslip.tires.traction import BiParametric, MagicFormula
from jaxslip.vehicles.loader import BackhoeLoader, DieselEngine, gear_ratio_for_speed, rotation
from jaxslip.vehicles.roads import ISO8608_GD0, FlatRoad, SumOfSinesRoad, iso8608_road, smooth_road

pytestmark = pytest.mark.usefixtures("release_compiled_programs")

SPEED = 15.0 / 3.6
# An explicit solver compiles several times faster than Rodas5 and copes with these short
# rides (the stiff solvers are exercised by the experiments and the slow test).
CFG = jaxslip.SolverConfig(solver="Tsit5", rtol=1e-7, atol=1e-9, max_steps=20000)
TS = np.linspace(0.0, 0.8, 41)


def loader(road=None, **kw):
    kw.setdefault("gear_ratio", float(gear_ratio_for_speed(SPEED)))
    kw.setdefault("initial_speed", SPEED)
    return BackhoeLoader(road=road if road is not None else iso8608_road("D", 1, fade_in=1.0), **kw)


def conservative(road=None, **kw):
    """No damping, no rolling resistance, (numerically) no friction, no drive."""
    return loader(
        road,
        delta=0.0,
        f1=0.0,
        f2=0.0,
        alpha=0.0,
        traction=BiParametric(mu_max=1e-300),
        lateral=BiParametric(mu_max=1e-300),
        **kw,
    )


def symmetric(road):
    """Both tracks equal to track 0."""
    return eqx.tree_at(
        lambda r: (r.freqs, r.amps, r.phases),
        road,
        tuple(np.stack([np.asarray(a)[0]] * 2) for a in (road.freqs, road.amps, road.phases)),
    )


@eqx.filter_jit
def _equilibrium(m):
    q = m.static_equilibrium()
    y = jnp.concatenate([q, jnp.zeros(9)])
    ct = m.contact(0.0, y, drive=False)
    cm_world = q[:3] + rotation(q[3:6]) @ m.centre_of_mass()
    return q, ct["N"], ct["centres"], cm_world, m.accelerations(0.0, y, drive=False)


N_STATES = TS.shape[0]  # the state batches below have the save grid's length: one program


def random_states(model, n=N_STATES, seed=0):
    """States near a ride: equilibrium plus random perturbations (some wheels airborne)."""
    rng = np.random.default_rng(seed)
    q = np.asarray(_equilibrium(model)[0])
    y0 = np.concatenate([q, np.zeros(9)])
    y0[9], y0[16] = SPEED, SPEED / 0.6701
    dq = rng.normal(size=(n, 9)) * np.array([3, 0.02, 0.03, 0.02, 0.02, 0.02, 0.02, 1, 1])
    dqd = rng.normal(size=(n, 9)) * np.array([0.5, 0.1, 0.2, 0.2, 0.2, 0.1, 0.5, 1, 1])
    dq[:, 0] += 4.0  # on the rough part of the road
    return y0 + np.concatenate([dq, dqd], axis=1)


def powers(model, ys, ts=None):
    """Per state (at times ``ts``, s; default 0): dE/dt along the vector field (W), the
    model's outputs (``N1``..``N4`` the normal forces, N) and the energy E (J). One compiled
    program for every test below (the models share one structure, the batches one length).
    """
    ys = np.asarray(ys, np.float64)
    ts = np.zeros(ys.shape[0]) if ts is None else np.asarray(ts, np.float64)
    return _powers(model, jnp.asarray(ys), jnp.asarray(ts))


@eqx.filter_jit
def _powers(model, ys, ts):
    def one(t, y):
        E, p = jax.jvp(model.energy, (y,), (model.vector_field(t, y, None),))
        return p, model.outputs(t, y), E

    return jax.vmap(one)(ts, ys)


def normal_forces(out):
    return np.stack([np.asarray(out[f"N{i}"]) for i in range(1, 5)], axis=-1)


# ------------------------------------------------------------------ static equilibrium


@pytest.mark.parametrize("payload", [0.0, 2000.0])
def test_static_equilibrium_loads(payload):
    with jaxslip.float64_mode():
        m = loader(payload_mass=payload)  # the road is level under the machine at x = 0
        q, N, centres, cm_world, acc = (np.asarray(a) for a in _equilibrium(m))
        nominal = np.asarray(m.static_wheel_loads())
    mg = (9420.0 + payload) * 9.80665
    np.testing.assert_allclose(N.sum(), mg, rtol=1e-10)
    # The lever rule on the wheel centres' world positions (the equilibrium's geometry).
    x_front, x_rear = centres[0, 0], centres[1, 0]
    front, rear = N[0] + N[2], N[1] + N[3]
    np.testing.assert_allclose(front, mg * (cm_world[0] - x_rear) / (x_front - x_rear), rtol=1e-9)
    np.testing.assert_allclose(rear, mg * (x_front - cm_world[0]) / (x_front - x_rear), rtol=1e-9)
    # The lever rule on the paper's L1, L2 (level body): off by the small static pitch.
    np.testing.assert_allclose(N, nominal, rtol=2e-2)
    np.testing.assert_allclose(N[0], N[2], rtol=1e-10)  # left = right
    assert abs(float(q[4])) < np.deg2rad(1.5)
    np.testing.assert_allclose(acc, 0.0, atol=1e-9)


def test_bucket_loads_the_front_axle():
    empty, full = BackhoeLoader(), BackhoeLoader(payload_mass=2000.0)
    ne, nf = np.asarray(empty.static_wheel_loads()), np.asarray(full.static_wheel_loads())
    assert nf[0] > ne[0] and nf[1] < ne[1]


def test_mass_matrix_at_level():
    with jaxslip.float64_mode():
        m = BackhoeLoader()
        M = np.asarray(eqx.filter_jit(lambda mm: mm.mass_matrix(jnp.zeros(9)))(m))
    np.testing.assert_allclose(M, M.T, atol=1e-12)
    assert np.all(np.linalg.eigvalsh(M) > 0)
    np.testing.assert_allclose(np.diag(M)[:3], 9420.0)
    np.testing.assert_allclose(M[3, 3], 2273.0 + 12.3)  # roll: body + rocker
    np.testing.assert_allclose(M[4, 4], 3370.0)
    np.testing.assert_allclose(M[5, 5], 10427.0)
    np.testing.assert_allclose([M[6, 6], M[3, 6]], 12.3)  # rocker about its pin
    np.testing.assert_allclose([M[7, 7], M[8, 8]], [20 * 40.0, 2 * 40.0])  # eq. (11)-(12)


def test_mass_matrix_is_the_hessian_of_the_kinetic_energy():
    # The closed-form M(q) against AD of T(q, qdot) at tilted states (the equations of
    # motion's other terms are checked by energy conservation below).
    with jaxslip.float64_mode():
        m = BackhoeLoader(payload_mass=800.0)
        qs = jnp.asarray(np.random.default_rng(4).normal(size=(3, 9)) * 0.3)

        @jax.jit
        def both(q):
            ad = jax.hessian(m.kinetic_energy, argnums=1)(q, jnp.zeros(9))
            return m.mass_matrix(q), ad

        for q in qs:
            M, ad = (np.asarray(a) for a in both(q))
            np.testing.assert_allclose(M, ad, rtol=1e-12, atol=1e-9)


def test_wheel_jacobians_match_finite_differences():
    with jaxslip.float64_mode():
        m = BackhoeLoader()
        q = jnp.asarray([0.3, -0.1, 0.95, 0.05, -0.03, 0.2, 0.04, 1.0, 0.5])
        J = np.asarray(m.wheel_jacobians(q))
        h = 1e-6
        fd = np.stack(
            [
                (np.asarray(m.wheel_centres(q.at[k].add(h)))
                 - np.asarray(m.wheel_centres(q.at[k].add(-h)))) / (2 * h)
                for k in range(9)
            ],
            axis=-1,
        )  # fmt: skip
    np.testing.assert_allclose(J, fd, atol=1e-8)
    assert np.all(J[:, :, 7:] == 0)  # the drive train does not move the wheel centres
    assert np.all(J[[1, 3], :, 6] == 0)  # the rocker carries only the front wheels


# ------------------------------------------------------------------ energy


def test_conservative_without_damping_and_friction():
    # With a payload and a ballast: their point masses' terms of the equations of motion
    # (Coriolis ones included) are in the power balance too.
    with jaxslip.float64_mode():
        m = conservative(payload_mass=2000.0, ballast_mass=300.0)
        p, out, _ = powers(m, random_states(m))
    # Scale: the normal forces times 1 m/s.
    np.testing.assert_allclose(p, 0.0, atol=1e-9 * normal_forces(out).sum(axis=1).max())


@pytest.mark.parametrize(
    "lateral", ["biparametric", pytest.param("magic_formula", marks=pytest.mark.slow)]
)
def test_dissipative_with_damping_and_friction(lateral):
    """No drive torque: tire damping, rolling resistance and slip only take energy out."""
    curve = BiParametric(mu_max=0.6, s_kr=0.3) if lateral == "biparametric" else MagicFormula()
    with jaxslip.float64_mode():
        m = loader(alpha=0.0, lateral=curve)
        p = np.asarray(powers(m, random_states(m, seed=3))[0])
    assert np.all(p <= 1e-9), p
    assert np.any(p < -1.0)


# ------------------------------------------------------------------ solves (one structure)


@pytest.fixture(scope="module")
def rides():
    """Three short rides sharing one compiled solve: conservative (class D), symmetric
    road (class E), lift-off (class F)."""
    models = {
        "conservative": conservative(),
        "symmetric": loader(symmetric(iso8608_road("E", 2, fade_in=1.0))),
        "liftoff": loader(iso8608_road("F", 4, fade_in=1.0)),
    }
    out = {}
    for name, m in models.items():
        before = jaxslip.simulation.integrate.TRACE_COUNTS["simulate"]
        sol = jaxslip.simulate(m, ts=TS, t1=float(TS[-1]), config=CFG)
        out[name] = (m, sol, jaxslip.simulation.integrate.TRACE_COUNTS["simulate"] - before)
    return out


def test_energy_constant_along_a_conservative_ride(rides):
    m, sol, _ = rides["conservative"]
    assert bool(sol.ok)
    with jaxslip.float64_mode():
        E = np.asarray(powers(m, sol.ys, sol.ts)[2])
        x = np.asarray(sol.ys[:, 0])
    assert x[-1] > 3.2  # it rolled onto the rough road
    np.testing.assert_allclose(E, E[0], rtol=2e-6)


def test_symmetric_road_gives_no_roll(rides):
    m, sol, _ = rides["symmetric"]
    assert bool(sol.ok)
    ys = np.asarray(sol.ys)
    z = ys[:, 2]
    assert np.ptp(z) > 1e-3  # it did ride over bumps
    for name in ("y", "roll", "yaw", "psi1", "dtheta"):
        i = m.state_names.index(name)
        assert np.max(np.abs(ys[:, i])) < 1e-9, name


def test_liftoff_and_landing_stay_finite(rides):
    m, sol, traces = rides["liftoff"]
    assert bool(sol.ok)
    assert traces == 0  # same structure as the first ride: no recompilation
    with jaxslip.float64_mode():
        out = powers(m, sol.ys, sol.ts)[1]
    N = normal_forces(out).T
    assert np.all(np.isfinite(np.asarray(sol.ys)))
    assert np.min(N) < 1.0  # a wheel left the ground ...
    off = N < 1.0
    assert np.any(off[:, :-1] & ~off[:, 1:])  # ... and landed again
    assert np.max(np.abs(np.asarray(sol.ys)[:, 3:6])) < 0.3  # body angles stay moderate
    assert np.all(np.asarray(out["drive_torque"]) > 0)  # the engine drives


# ------------------------------------------------------------------ gradients


def test_gradients_match_finite_differences():
    """d(seat vertical and pitch accelerations)/d(c2, delta, ballast) against central FD."""
    with jaxslip.float64_mode():
        base = loader()
        y = jnp.asarray(random_states(base, n=1, seed=7)[0])

        def f(p):
            m = eqx.tree_at(lambda a: (a.c2, a.delta, a.ballast_mass), base, (p[0], p[1], p[2]))
            az, ay = m.seat_kinematics(y, m.vector_field(0.0, y, None))
            return jnp.stack([az, ay])

        # The Jacobian and the six displaced points in one compiled program.
        p0 = jnp.asarray([1.383e6, 0.2, 300.0])
        steps = np.asarray([1e2, 1e-5, 1e-2])
        pts = p0 + np.concatenate([np.diag(steps), -np.diag(steps)])
        J, vals = jax.jit(lambda p, q: (jax.jacfwd(f)(p), jax.vmap(f)(q)))(p0, pts)
        J, vals = np.asarray(J), np.asarray(vals)
        fd = ((vals[:3] - vals[3:]) / (2 * steps[:, None])).T
    np.testing.assert_allclose(J, fd, rtol=1e-5, atol=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("adjoint", ["forward", "recursive_checkpoint"])
def test_ride_gradient_matches_finite_differences(adjoint):
    """d(mean rear pressure^2 over a 0.5 s ride)/d c2 through the solver, against FD.

    Reverse mode keeps every step (``checkpoints=max_steps``): the suite compiles with
    ``--xla_backend_optimization_level=0`` (conftest), under which the reverse pass's
    recomputed steps do not repeat the forward pass bit for bit, and with diffrax's default
    checkpoints this gradient comes out 2.4 % off (-3.3066e-8 against -3.2300e-8); with
    XLA's default options it agrees with forward mode to 3e-9 (relative) either way."""
    import dataclasses

    ts = np.linspace(0.0, 0.5, 26)
    base = loader(iso8608_road("E", 5, fade_in=0.5, start=1.5))
    cfg = dataclasses.replace(CFG, adjoint=adjoint)
    if adjoint == "recursive_checkpoint":
        cfg = dataclasses.replace(cfg, checkpoints=cfg.max_steps)

    def loss(c2):
        m = eqx.tree_at(lambda a: a.c2, base, c2)
        sol = jaxslip.simulate(m, ts=ts, t1=0.5, config=cfg)
        out = m.evaluate_outputs(sol.ts, sol.ys)
        return jnp.mean(out["p2"] ** 2)

    with jaxslip.float64_mode():
        d = jax.jacfwd if adjoint == "forward" else jax.grad
        g = float(d(loss)(jnp.asarray(1.383e6)))
        h = 1e3
        fd = (float(loss(jnp.asarray(1.383e6 + h))) - float(loss(jnp.asarray(1.383e6 - h)))) / (
            2 * h
        )
    np.testing.assert_allclose(g, fd, rtol=1e-3)


# ------------------------------------------------------------------ parts and bad input


def test_engine_curve_family():
    with jaxslip.float64_mode():
        e = DieselEngine()
        w = jnp.linspace(80.0, 260.0, 50)
        T1, T6 = np.asarray(e(w, 1.0)), np.asarray(e(w, 0.6))
        np.testing.assert_allclose(float(e(e.peak_speed, 1.0)), 350.0)
        np.testing.assert_allclose(
            float(e(e.rated_speed * 0.99, 1.0)), e.full_load(e.rated_speed * 0.99)
        )
        assert float(e(e.high_idle * 1.01, 1.0)) == 0.0
        assert float(e(0.6 * e.high_idle * 1.01, 0.6)) == 0.0
        assert np.all(T6 <= T1 + 1e-12)
        assert float(e(200.0, 0.0)) == 0.0


def test_bad_parameters_are_named():
    with pytest.raises(ValueError, match="alpha"):
        BackhoeLoader(alpha=1.5)
    with pytest.raises(ValueError, match="c2"):
        BackhoeLoader(c2=-1.0)
    with pytest.raises(TypeError, match="stiffness"):
        BackhoeLoader(stiffness=1.0)
    with pytest.raises(ValueError, match="road_class"):
        iso8608_road("Z")
    with pytest.raises(ValueError, match="high_idle"):
        DieselEngine(high_idle=200.0)


def test_registered():
    assert jaxslip.VEHICLE_MODELS["backhoe_loader"] is BackhoeLoader
    assert len(BackhoeLoader.state_names) == 18


def test_iso8608_road():
    a, b = iso8608_road("C", 11), iso8608_road("C", 11)
    np.testing.assert_array_equal(a.amps, b.amps)
    np.testing.assert_array_equal(a.phases, b.phases)
    assert not np.array_equal(iso8608_road("C", 12).phases, a.phases)
    # Variance of the sum of sines: sum A^2 / 2 = integral of G_d over the band.
    n = np.geomspace(0.011, 2.83, 20001)
    gd = ISO8608_GD0["C"] * (n / 0.1) ** -2.0
    var = np.sum(0.5 * (gd[1:] + gd[:-1]) * np.diff(n))
    np.testing.assert_allclose(np.sum(np.asarray(a.amps) ** 2) / 2, 2 * var, rtol=0.25)
    with jaxslip.float64_mode():
        x = jnp.linspace(20.0, 2000.0, 40000)
        hr, hl = np.asarray(a.height(x, 0)), np.asarray(a.height(x, 1))
        h, s = a.height_and_slope(jnp.asarray([30.0]), 1)
        fd = (
            a.height(jnp.asarray([30.0 + 1e-6]), 1) - a.height(jnp.asarray([30.0 - 1e-6]), 1)
        ) / 2e-6
    np.testing.assert_allclose(np.var(hr), var, rtol=0.5)  # one realisation, long waves
    assert abs(np.corrcoef(hr, hl)[0, 1]) < 0.2  # uncorrelated tracks
    np.testing.assert_allclose(np.asarray(s), np.asarray(fd), rtol=1e-6)
    # Level before the start and zero for the smooth road.
    with jaxslip.float64_mode():
        assert float(a.height(jnp.asarray(1.0), 0)) == 0.0
        assert float(jnp.max(jnp.abs(smooth_road().height(x, 0)))) == 0.0
        assert float(FlatRoad().height(jnp.asarray(3.0), 1)) == 0.0
    assert isinstance(a, SumOfSinesRoad)
