"""From a fit's arguments to its :class:`_Problem` (``_prepare``), and from the optimum
to its :class:`DynamicsFit` (``_finish``): unknowns, uncertainty and residuals."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from jaxslip.identification import _least_squares as _lsq
from jaxslip.identification._least_squares import _FREE, _LOG, _LOWER, _UPPER, _theta_of
from jaxslip.identification.dynamics._paths import (
    _element_names,
    _place,
    _resolve_params,
    _transform_spec,
    _unflatten,
)
from jaxslip.identification.dynamics._problem import (
    _FAILED_RESIDUAL,
    DEFAULT_CONFIG,
    _check_ts,
    _Problem,
    _resolve_data,
    _segments,
)
from jaxslip.identification.dynamics._result import DynamicsFit
from jaxslip.simulation.integrate import SolverConfig, simulate, stack_models
from jaxslip.vehicles.base import AbstractVehicleModel


def _z_of(name, theta, kinds, lo, hi, scale):
    """The unconstrained value of physical elements ``theta`` (inverse of ``_theta_of``)."""
    out = np.empty(len(kinds))
    for i, k in enumerate(kinds):
        x = float(theta[i])
        if k == _LOG:  # 0 is held exactly (exp(-inf) = 0), e.g. an effect switched off
            ok, v = x >= 0, (np.log(x / scale[i]) if x > 0 else (-np.inf if x == 0 else np.nan))
        elif k == _FREE:
            ok, v = True, x / scale[i]
        elif k == _LOWER:
            ok = x > lo[i]
            v = float(_lsq._softplus_inv((x - lo[i]) / scale[i])) if ok else np.nan
        elif k == _UPPER:
            ok = x < hi[i]
            v = float(_lsq._softplus_inv((hi[i] - x) / scale[i])) if ok else np.nan
        else:
            ok = lo[i] < x < hi[i]
            q = (x - lo[i]) / (hi[i] - lo[i])
            v = float(np.log(q) - np.log1p(-q)) if ok else np.nan
        if not (ok and (np.isfinite(v) or v == -np.inf)):
            raise ValueError(
                f"value {x} of {name} is outside the domain of its transform (a parameter "
                "started positive without bounds is fitted in log and must stay > 0; a "
                "bounded one must lie strictly inside its bounds)"
            )
        out[i] = v
    return out


def _as_runs(model, ts, data, sigma, y0):
    """Lists of per-run ``(model, ts, data, sigma, y0)``; a single run is a list of one."""
    if not isinstance(model, (list, tuple)):
        return [model], [ts], [data], [sigma], [y0]
    R = len(model)
    if R == 0:
        raise ValueError("model: give at least one run's model")
    for name, x in (("ts", ts), ("data", data)):
        if not isinstance(x, (list, tuple)) or len(x) != R:
            raise ValueError(f"{name}: with {R} runs' models give a list of {R} (one per run)")

    def per_run(name, x, single):
        if isinstance(x, (list, tuple)) and not single(x):
            if len(x) != R:
                raise ValueError(f"{name}: {len(x)} entries for {R} runs")
            return list(x)
        return [x] * R

    sig = per_run("sigma", sigma, lambda x: False)
    y0s = per_run("y0", y0, lambda x: not all(np.ndim(e) == 1 for e in x))
    return list(model), list(ts), list(data), sig, y0s


@dataclasses.dataclass
class _Prepared:
    problem: _Problem
    names: tuple[str, ...]
    start: dict[str, np.ndarray]
    z0_theta: np.ndarray
    models: list
    y0s: list
    ns: list  # samples per run
    chans: tuple[str, ...]
    sig: np.ndarray  # (R, n_max, C)
    sigma_given: bool
    method: str
    n_seg: int
    continuity_weight: float


def _prepare(model, ts, data, *, params, bounds, sigma, y0, method, n_segments,
             continuity_weight, config, typical=None) -> _Prepared:  # fmt: skip
    models, tss, datas, sigmas, y0s = _as_runs(model, ts, data, sigma, y0)
    R = len(models)
    for r, m in enumerate(models):
        if not isinstance(m, AbstractVehicleModel):
            raise TypeError(f"model{f' of run {r}' if R > 1 else ''} must be a vehicle model, "
                            f"got {type(m).__name__}")  # fmt: skip
    if method not in ("single", "multiple"):
        raise ValueError(f"method must be 'single' or 'multiple', got {method!r}")
    if method == "multiple" and R > 1:
        raise ValueError("method='multiple' takes one run; fit several runs by single shooting")
    config = DEFAULT_CONFIG if config is None else config
    if not isinstance(config, SolverConfig):
        raise TypeError("config must be a jaxslip.SolverConfig")
    names, start = _resolve_params(models[0], params)
    kinds, lo, hi, scale, z0_theta = _transform_spec(names, start, bounds)
    if typical:
        # A free parameter started at 0 gets the scale it is expected to have (so its
        # unknown is of order one, which Levenberg-Marquardt's damping assumes).
        elems = _element_names(names, start)
        scale, z0_theta = scale.copy(), z0_theta.copy()
        seen: dict[str, int] = {}
        for j, e in enumerate(elems):
            base = e.split("[")[0]
            pos = seen[base] = seen.get(base, -1) + 1
            if kinds[j] == _FREE and base in typical:
                x = z0_theta[j] * scale[j]
                scale[j] = float(np.ravel(typical[base])[pos if np.size(typical[base]) > 1 else 0])
                z0_theta[j] = x / scale[j]
    p = len(kinds)

    runs = []
    ns_ = models[0].num_states
    where = lambda r: f" (run {r})" if R > 1 else ""  # noqa: E731
    for r in range(R):
        t = _check_ts(tss[r])
        y0a = np.asarray(
            models[r].default_initial_state() if y0s[r] is None else y0s[r], dtype=np.float64
        )
        if y0a.shape != (ns_,):
            raise ValueError(
                f"y0{where(r)} must have shape ({ns_},) for states {models[r].state_names}, "
                f"got {y0a.shape}"
            )
        if not np.all(np.isfinite(y0a)):
            raise ValueError(f"y0{where(r)} contains a non-finite value")
        try:
            chans, d, sig, given, states = _resolve_data(models[r], t, datas[r], sigmas[r], y0a)
        except (ValueError, TypeError) as e:
            raise type(e)(f"{e}{where(r)}") from None
        if r and chans != runs[0][1]:
            raise ValueError(f"run {r} has channels {chans}; run 0 has {runs[0][1]}")
        if r and given != runs[0][3]:
            raise ValueError("give sigma for every channel of every run, or for none")
        runs.append((t, chans, d, given, sig, y0a, states))
    chans, sigma_given, states = runs[0][1], runs[0][3], runs[0][6]
    n_tot = sum(x[0].shape[0] for x in runs)
    if n_tot * len(chans) < p:
        raise ValueError(f"{n_tot * len(chans)} data values cannot determine {p} parameters")

    if method == "single":
        n_max = max(x[0].shape[0] for x in runs)
        S = 1
        seg_ts = np.stack([np.pad(x[0], (0, n_max - x[0].shape[0]), mode="edge") for x in runs])
        gidx = np.minimum(np.arange(n_max)[None], np.asarray([[x[0].shape[0] - 1] for x in runs]))
        mask = np.arange(n_max)[None] < np.asarray([[x[0].shape[0]] for x in runs])
        seg_ts, gidx, mask = seg_ts[:, None], gidx[:, None], mask[:, None]
        starts = np.zeros((1,), int)
    else:
        n = runs[0][0].shape[0]
        if not (isinstance(n_segments, int) and 2 <= n_segments <= n - 1):
            raise ValueError(
                f"n_segments must be an integer in [2, n - 1 = {n - 1}], got {n_segments!r}"
            )
        if not (np.isfinite(continuity_weight) and continuity_weight > 0):
            raise ValueError(f"continuity_weight must be finite and > 0, got {continuity_weight!r}")
        S, _, starts, g, mk = _segments(n, n_segments)
        seg_ts, gidx, mask = runs[0][0][g][None], g[None], mk[None]
        n_max = n
    pad = lambda a: np.pad(a, ((0, n_max - a.shape[0]), (0, 0)), mode="edge")  # noqa: E731
    d_all = np.stack([pad(x[2]) for x in runs])
    sig_all = np.stack([pad(x[4]) for x in runs])
    chan_state = tuple(states.index(c) if c in states else -1 for c in chans)
    shapes = tuple(start[nm].shape for nm in names)
    try:
        stacked = stack_models(models)
    except ValueError as e:
        raise ValueError(
            f"the runs' models must share one structure (inputs of the same kind and number of "
            f"samples; pad shorter input tables): {e}"
        ) from None

    # Reference segment states: the start-parameter simulation, measured states from data.
    if S > 1:
        t = runs[0][0]
        ref = simulate(models[0], runs[0][5], t0=t[0], t1=t[-1], ts=t, config=config)
        if ref.failures():
            raise ValueError(f"the start model's simulation failed: {ref.failures()}")
        ref_y = np.array(ref.ys)
        for j in range(len(chans)):
            if chan_state[j] >= 0:
                ref_y[:, chan_state[j]] = d_all[0, :, j]
        s_ref = ref_y[starts[1:]][None]
        s_scale = np.maximum(np.sqrt(np.mean(ref_y**2, axis=0)), 1e-6)
    else:
        s_ref = np.zeros((R, 0, ns_))
        s_scale = np.ones(ns_)

    problem = _Problem(
        model=stacked,
        names=names,
        shapes=shapes,
        kinds=kinds,
        chan_state=chan_state,
        chan_names=chans,
        config=config,
        n_free_seg=S - 1,
        free_idx=jnp.arange(p),
        z_fixed=jnp.asarray(z0_theta),
        lo=jnp.asarray(lo),
        hi=jnp.asarray(hi),
        scale=jnp.asarray(scale),
        y0=jnp.asarray(np.stack([x[5] for x in runs])),
        seg_t0=jnp.asarray(seg_ts[:, :, 0]),
        seg_t1=jnp.asarray(seg_ts[:, :, -1]),
        seg_ts=jnp.asarray(seg_ts),
        gidx=jnp.asarray(gidx),
        mask=jnp.asarray(mask),
        data=jnp.asarray(d_all),
        sigma=jnp.asarray(sig_all),
        s_ref=jnp.asarray(s_ref),
        s_scale=jnp.asarray(s_scale),
        cont_w=jnp.asarray(float(continuity_weight)),
    )
    return _Prepared(problem, names, start, np.asarray(z0_theta), models,
                     [x[5] for x in runs], [x[0].shape[0] for x in runs], chans, sig_all,
                     sigma_given, method, S, float(continuity_weight))  # fmt: skip


def _finish(prep: _Prepared, problem: _Problem, z, result, steps, r_all, jac_z, r0) -> DynamicsFit:
    """The :class:`DynamicsFit` of the elements ``problem`` frees."""
    z, r0, r_all, jac_z = (np.asarray(x) for x in (z, r0, r_all, jac_z))
    free_idx = np.asarray(problem.free_idx)
    P = np.asarray(problem.z_fixed).shape[0]
    real = free_idx < P
    F = free_idx.shape[0]
    if prep.n_seg == 1 and np.any(r0 == _FAILED_RESIDUAL):
        # A failed start gives constant residuals with a zero Jacobian: Levenberg-Marquardt
        # cannot move and would report success at the start. (Multiple shooting checks its
        # reference simulation; a failing segment there can still recover.)
        raise ValueError(
            "the start model's simulation failed (non-finite states, or the solve's "
            "max_steps ran out); start closer or change the solve (config)"
        )
    cost0 = float(0.5 * np.sum(r0**2))
    theta_full = np.asarray(problem.theta(jnp.asarray(z)))
    # Jacobian w.r.t. the physical parameters: the transforms act element by element, so
    # d r / d theta = (d r / d z) / (d theta / d z) column by column (one JVP, no solve).
    zf = problem.z_full(jnp.asarray(z))
    lo, hi, sc = problem.lo, problem.hi, problem.scale
    dtheta = np.asarray(
        jax.jvp(lambda u: _theta_of(u, problem.kinds, lo, hi, sc), (zf,), (jnp.ones(P),))[1]
    )
    cols = free_idx[real]
    with np.errstate(divide="ignore", invalid="ignore"):  # a sigmoid saturated at a bound
        jac_all = np.concatenate([jac_z[:, :F][:, real] / dtheta[cols], jac_z[:, F:]], axis=1)
    p = int(real.sum())
    gidx, mask = np.asarray(problem.gidx), np.asarray(problem.mask)
    C = len(prep.chans)
    n_data = int(mask.sum()) * C
    n_res_data = gidx.size * C
    dof = n_data - p
    if prep.sigma_given:
        sigma2 = 1.0
    else:
        sigma2 = float(np.sum(r_all[:n_res_data] ** 2) / dof) if dof > 0 else np.nan

    # Gauss-Newton covariance over all unknowns (segment states in scaled units), then the
    # parameters' block (marginal covariance).
    S, ns = prep.n_seg, problem.y0.shape[1]
    x_all = np.concatenate([theta_full[cols], np.ones((S - 1) * ns)])
    all_names = tuple(f"e{i}" for i in range(x_all.shape[0]))
    cov_all, _, _, cond, _, _ = _lsq._uncertainty(all_names, x_all, jac_all, sigma2)
    cov = cov_all[:p, :p]
    se_el = np.sqrt(np.diag(cov))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(se_el, se_el)
    se_full = np.full(P, np.nan)
    se_full[cols] = se_el

    shape_of = dict(zip(prep.names, problem.shapes, strict=True))
    vals = [np.asarray(v) for v in _unflatten(prep.names, shape_of, jnp.asarray(theta_full))]
    ses = [np.asarray(v) for v in _unflatten(prep.names, shape_of, jnp.asarray(se_full))]
    fitted = [_place(m, prep.names, [np.asarray(v, np.float64) for v in vals]) for m in prep.models]

    # Normalised and raw model - data per run and sample, from the residuals' definitions.
    R, n_max = prep.sig.shape[:2]
    rn = r_all[:n_res_data].reshape(gidx.shape + (C,))
    res = np.full((R, n_max, C), np.nan)
    for r in range(R):
        g, mk = gidx[r][mask[r]], mask[r]
        res[r, g] = rn[r][mk]
    raw = res * prep.sig
    rmse = {c: float(np.sqrt(np.nanmean(raw[..., j] ** 2))) for j, c in enumerate(prep.chans)}
    s0 = np.asarray(problem.seg_states(jnp.asarray(z)))
    cont = r_all[n_res_data:] / prep.continuity_weight
    defect = float(np.max(np.abs(cont))) if S > 1 else 0.0
    all_elems = _element_names(prep.names, prep.start)
    free_elems = tuple(all_elems[i] for i in cols)
    sub = [k for k, nm in enumerate(prep.names) if any(e.split("[")[0] == nm for e in free_elems)]

    def scalar_or_array(a):
        return float(a) if a.ndim == 0 else a

    return DynamicsFit(
        model=fitted[0],
        param_names=tuple(prep.names[k] for k in sub),
        element_names=free_elems,
        values={prep.names[k]: scalar_or_array(vals[k]) for k in sub},
        result=result,
        num_steps=int(steps),
        method=prep.method,
        n_segments=S,
        rmse=rmse,
        cost=float(0.5 * np.sum(r_all**2)),
        initial_cost=cost0,
        continuity_defect=defect,
        segment_states=s0[0] if R == 1 else s0,
        num_samples=n_data,
        dof=dof,
        sigma2=float(sigma2),
        jacobian=jac_all[:n_res_data, :p],
        covariance=cov,
        standard_errors={prep.names[k]: scalar_or_array(ses[k]) for k in sub},
        correlation=corr,
        condition_number=float(cond),
        y0=prep.y0s[0] if R == 1 else np.stack(prep.y0s),
        models=tuple(fitted),
        residuals=res,
        channels=prep.chans,
    )
