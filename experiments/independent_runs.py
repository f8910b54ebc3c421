"""Measured runs for the diagnosis benchmark, generated independently of jaxslip.

Nothing here imports jaxslip: the vehicles, the hidden effects and the sensors are written
again from the papers (Balakrishna & Ghosal, "Modeling of slip for wheeled mobile robots",
IEEE T-RA 1995) in NumPy, in other formulas than :mod:`jaxslip.vehicles.effects` uses where the
physics allows it, and integrated by SciPy (LSODA, rtol 1e-9, atol 1e-11). A diagnosis
that names the right effect on these runs is not just recognising its own generator.

Integration. Every torque that reaches a wheel is, before the wheel's own states act on it,
a piecewise-linear function of time: the command is logged at 100 Hz and interpolated
linearly between samples (as ``jaxslip.Sampled(method="linear")`` does), and the hard
actuator nonlinearities of the cases below (clip, deadband, slew-rate limit) map a
piecewise-linear signal to a piecewise-linear signal whose new corners are computed exactly
(:func:`pl_clip`, :func:`pl_deadband`, :func:`pl_rate_limit`). The ODE is then solved segment
by segment between consecutive corners (never longer than one sample, 10 ms), so no step
straddles a kink of the input, and the edges of an adhesion patch are corners too. The one
state-dependent hard nonlinearity, dry friction with a true sign (case
``coulomb_hard``), is integrated as a hybrid system: sliding with the friction torque of a
fixed sign until the wheel rate crosses zero (a terminal event), then either stuck
(``thetadot = 0`` while the net torque on the wheel stays within ``+-T_c``, another event)
or sliding the other way. The traction curve's kinks (at the peak slip) are state-dependent
and left to LSODA's error control: against the same runs at rtol 1e-11 the solve's error is
a few 1e-6 of the noise (measured for the plain, clipped, rate-limited, deadband, patch and
stick-slip cases), and jaxslip's own SingleWheel (Kvaerno5, rtol 1e-9) agrees with the
no-effect runs to 2e-6 of the noise, its OmniRobot with the robot's to 4e-7.

Single wheel (eq. (1)-(4), (23) of the paper; M = 2 kg, r = 0.3 m, J = M r^2 / 2 =
0.09 kg m^2, N = M g = 19.6 N, g = 9.80665 m/s^2, on a test rig: N does not depend on the
wheel's own acceleration unless a case says so)::

    M dv/dt = F - R_body                 F = mu(lambda) N   (traction, N)
    J dw/dt = tau_axle - r F - T_wheel   (w = thetadot, rad/s; tau_axle in N m)
    lambda  = (w - v / r) / sqrt(d^2 + eps^2),  d = max(|v / r|, |w|, |w - v / r|)

with eps = 1e-3 rad/s (``slip_eps`` of the baseline model), and eq. (23) written piecewise
on |lambda| (mu_peak 0.8, lambda_peak 0.15, mu(1) = 0.66 mu_peak, odd in lambda)::

    mu = mu_peak |lambda| / lambda_peak                                     |lambda| <= lambda_peak
    mu = mu_peak (1 - 0.34 (|lambda| - lambda_peak) / (1 - lambda_peak))    beyond

Measured: ``v`` (m/s) and ``thetadot`` (rad/s) at 100 Hz. Torque command (N m, changes at
every sample, faded in from 0 over the first 2 % of the run, which starts at rest): per
period (a quarter of the run) a trapezoid of height 0.3-0.45 r mu_peak N (ramps over 20 % of
the period), a pulse of 1.4-1.7 r mu_peak N on top of it for 3 % of the period (the
trapezoid plus the pulse, about 2 r mu_peak N = 9-10 N m, spins the wheel past the traction
peak, |lambda| up to 0.4-0.7: rolling, only M r^2 / (J + M r^2) = 2/3 of the axle torque
reaches the ground), the sign reversed every period (braking and reversing), a chirp of
0.1 r mu_peak N sweeping from about 0.1 to 1 Hz and a small random walk; heights, chirp and
the first sign are drawn per run (seeded). r mu_peak N = 4.7 N m.

The hidden effects of the wheel (what a case switches on, at the strength given, also in
:data:`WHEEL_CASES`' notes; R is a force on the body (N), T a torque on the wheel (N m);
``sgn_s(x) = x / sqrt(x^2 + s^2)`` is the smooth sign used here, where jaxslip uses
``tanh(x / s)``). Each is several times the noise at the default size (2000 samples): the
largest |clean - clean without it| over run 0 is 3.3-25 sigma, its RMS 0.9-10 sigma.

* ``rolling_resistance``: a body force R = c_rr N sgn_s(v), s = 0.01 m/s; c_rr = 0.008.
* ``rolling_moment``: rolling resistance as a moment on the wheel (Pacejka's My),
  T = f N r sgn_s(w), s = 0.01 rad/s; f = 0.008. At the rig's constant load it is the same
  torque as a Coulomb drivetrain friction with T_c = f N r, so either name is right.
* ``coulomb_hard``: dry drivetrain friction with a true sign and sticking (exact
  stick-slip): T = T_c sign(w) while the wheel turns; at w = 0 the wheel sticks while
  |tau_axle - r F| <= T_c (at the start, until the faded-in command exceeds T_c);
  T_c = 0.05 N m. ``coulomb_smooth``: T = T_c sgn_s(w), s = 0.05 rad/s, T_c = 0.05 N m.
* ``viscous_bearing``: T = b w, b = 0.0025 N m s/rad.
* ``stribeck``: T = (T_c + (T_s - T_c) exp(-(w / w_s)^2)) sgn_s(w), s = 0.01 rad/s: the
  friction falls from its break-away value T_s to T_c above w_s; T_c = 0.04 N m,
  T_s = 0.12 N m, w_s = 1 rad/s.
* ``quadratic_drag``: R = c_d v |v|, c_d = 0.006 N s^2/m^2.
* ``ground_slope``: the path rises by ``angle`` = 0.006 rad: R = M g sin(angle) and
  N = M g cos(angle).
* ``body_damping``: R = c v, c = 0.05 N s/m (wheel in grass): the library's ``linear_drag``;
  while the wheel rolls it is a viscous bearing's torque with b = c r^2, so the bearing
  named alone is a wrong name, named with the drag as its alternative a correct one.
* ``actuator_lag``: the axle torque tau_m follows the command, dtau_m/dt = (tau - tau_m) / T,
  T = 0.08 s.
* ``rate_limit``: the drive's hard slew limit |dtau_axle/dt| <= R_max = 80 N m/s: the axle
  torque tracks the command while the command's slope is within R_max and otherwise ramps
  towards it at R_max (exact, :func:`pl_rate_limit`; the library's is a smooth first-order
  loop).
* ``torque_clip``: tau_axle = clip(tau, -tau_max, tau_max), tau_max = 6.5 N m (a current
  limit).
* ``torque_saturation``: tau_axle = tau / sqrt(1 + (tau / tau_max)^2), tau_max = 8 N m, a
  smooth saturation of another shape than jaxslip's tanh (the same limit +-tau_max, 7 %
  lower at tau = tau_max).
* ``deadband``: tau_axle = sign(tau) max(|tau| - d, 0), d = 0.15 N m (a driver that passes
  nothing below d; not in the library).
* ``radius_error``: the effective rolling radius is r (1 + delta), delta = -0.05 (in the
  slip's ground rate v / r and in the traction's lever arm; J and the model's r unchanged).
* ``load_transfer``: N = N0 + k M a with a = dv/dt, k = 0.4; with F = mu N and the
  resistances R = R0 + R1 N, N = (N0 - k R0) / (1 - k (mu - R1)) at each instant.
* ``peak_shift``: eq. (23) with lambda_peak 0.3 (mu_peak and mu(1) / mu_peak unchanged):
  the modelled peak slip (0.15) is wrong; the library's effect stretches the whole curve.
* ``adhesion_patch``: mu x 0.5 for 0.3 of a period of the first run only (over its second
  pulse): a wet patch, hard edges (a local effect: the library's local change of adhesion
  is fitted, not screened; counted as out of the library).
* ``inertia_error``: the wheel's true J is 1.2 M r^2 / 2 (the model's J is fixed at
  M r^2 / 2, and no library effect changes it; not in the library).
* ``sensor_bias_v`` (+0.3 m/s) / ``sensor_bias_thetadot`` (+1.0 rad/s): the channel reads
  x + bias. ``sensor_scale_thetadot``: thetadot reads x (1 + 0.05).
  ``sensor_delay_thetadot``: thetadot reads x(t - 30 ms), three samples late (a latency;
  not in the library).
* ``lag+moment`` (T = 0.08 s and f = 0.008) and ``drag+bias`` (c_d = 0.006 and v bias
  +0.3 m/s): two effects at once.

The omni robot (eq. (5)-(11) of the paper, derived here again in the world frame: L =
0.5 m, r = 0.1 m, M_p = 50 kg, I_p = 5 kg m^2, I_w = 2 kg m^2 per wheel, loads M_p g / 3,
mu_peak 0.5, lambda_peak 0.15, eps = 0.01 rad/s). Wheel i sits at angle a_i = 0, 120, 240
deg on a circle of radius L about the centre of mass and drives along the body-frame unit
vector d_i = (-sin a_i, cos a_i) (its rollers turn freely across it). With (X, Y, psi) the
pose and (V1, V2) = Rot(psi)^T (dX/dt, dY/dt) the body-frame velocity::

    u_i      = d_i . (V1, V2) + L psidot                 (contact speed along d_i, m/s)
    lambda_i = slip of eq. (1) between w_i and u_i / r
    F_i      = mu(lambda_i) N_i - R_i                    (force along d_i at wheel i, N)
    M_p d2(X, Y)/dt2 = Rot(psi) sum_i F_i d_i + (gravity on a slope)
    I_p dpsidot/dt   = L sum_i F_i                       (d_i is perpendicular to the arm)
    I_w dw_i/dt      = tau_i - r mu(lambda_i) N_i - T_i

which is eq. (10)-(11) (``[M] Vdot + psidot [Q] V = r [R]^T F``) written without the
rotating frame. Measured: ``V1``, ``V2`` (m/s), ``psidot``, ``thetadot1..3`` (rad/s). Each
wheel's torque is its own profile of the wheel's kind (a trapezoid of 0.5-0.8 r mu_peak N_i
per period of a third of the run, phase-shifted per wheel, with a pulse of 5-6 r mu_peak N_i
for 8 % of a period, reversals, a chirp and a random walk, faded in over 2 % of the run; the
2 kg m^2 wheels pass on only a small part of their torque while rolling), which spins the
wheels past the traction peak (|lambda| up to 1: a wheel turning against its contact's
motion). Robot effects (largest |clean - clean without it| 9-28 sigma, RMS 2.4-5.6 sigma):
``viscous_bearing`` (T_i = b w_i, b = 0.03 N m s/rad), ``ground_slope`` (the ground rises
by 0.02 rad along world X: a force (-M_p g sin(angle), 0) = 9.8 N in the world frame,
loads M_p g cos(angle) / 3), ``rolling_resistance`` (R_i = c_rr N_i sgn_s(u_i), s =
0.01 m/s, along each wheel's drive direction, c_rr = 0.02), ``actuator_lag`` (per wheel,
T = 0.1 s) and ``uneven_loads`` (static loads N = (0.25, 0.33, 0.42) M_p g with the centre
of mass kept at the centre, e.g. sprung wheels with unequal preloads on an uneven floor;
the library's robot has no load parameters to fit: not in the library).

Noise (per channel ``sigma``, what a user would state from a sensor sheet: 1 % of the
channel's typical range over the default runs, :data:`WHEEL_SIGMA`, :data:`ROBOT_SIGMA`):

* ``white``: independent Gaussian noise of sd sigma (every effect case, ``none:<seed>``).
* ``ar1``: coloured noise e_k = phi e_(k-1) + sqrt(1 - phi^2) sigma n_k, phi = 0.6 (a
  sensor's internal filter), marginal sd sigma as stated (``none_ar1:<seed>``).
* ``quantised``: ``thetadot`` from an encoder, the central difference of the wheel angle
  quantised to q = sigma dt sqrt(24) rad (about 430 counts per revolution; the difference's
  quantisation error then has sd sigma), and ``v`` read with a resolution q_v = sigma
  sqrt(12) (a uniform rounding error of sd sigma); nothing else (``none_quant:<seed>``).
* ``relative``: Gaussian noise whose sd grows with the signal, sigma_k = sigma (0.5 +
  |y_k| / max|y|), given per sample (``none_relative:<seed>``).

Each case returns ``n_runs`` runs (the last one meant to be held out), all starting from
rest. The truth of each run (effects and their values, the clean channels, the axle torque
and the largest slip) is in its ``truth`` entry, for scoring and tests, not for the
diagnosis.

    python experiments/independent_runs.py              # every case: size and misfit
    python experiments/independent_runs.py --list
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import zlib
from typing import Any

import numpy as np
from scipy.integrate import ode, solve_ivp

FS = 100.0  # Hz, the logging rate
DT = 1.0 / FS
G = 9.80665  # m/s^2
RTOL, ATOL = 1e-9, 1e-11
METHOD = "LSODA"

# The single wheel (Balakrishna & Ghosal, Sec. VI; J and N are not given there).
W_MASS, W_RADIUS = 2.0, 0.3  # kg, m
W_INERTIA = 0.5 * W_MASS * W_RADIUS**2  # kg m^2, a uniform disc
W_LOAD = W_MASS * G  # N
W_EPS = 1e-3  # rad/s, the slip's regularisation at standstill
MU_PEAK, LAMBDA_PEAK, FULL_SLIP = 0.8, 0.15, 0.66
W_PEAK_TORQUE = W_RADIUS * MU_PEAK * W_LOAD  # N m, 4.7: what the ground can take

# The omni robot (the paper's WMR; the loads are not given there: an equal split).
R_L, R_RADIUS = 0.5, 0.1  # m
R_MASS, R_INERTIA, R_WHEEL_INERTIA = 50.0, 5.0, 2.0  # kg, kg m^2, kg m^2
R_EPS = 0.01  # rad/s
R_MU_PEAK = 0.5
R_ANGLES = np.deg2rad([0.0, 120.0, 240.0])
R_DIRS = np.stack([-np.sin(R_ANGLES), np.cos(R_ANGLES)], axis=1)  # (3, 2) drive directions
_DIRS = [tuple(map(float, d)) for d in R_DIRS]
R_PEAK_TORQUE = R_RADIUS * R_MU_PEAK * R_MASS * G / 3  # N m, 8.2 per wheel

# Noise sd per channel: 1 % of the typical range (max - min) of the channel over the default
# runs (2000 samples, no effect), rounded: a sensor sheet's figure, the same in every case.
WHEEL_SIGMA = {"v": 0.09, "thetadot": 0.3}
ROBOT_SIGMA = {
    "V1": 0.024,
    "V2": 0.024,
    "psidot": 0.04,
    "thetadot1": 0.26,
    "thetadot2": 0.26,
    "thetadot3": 0.26,
}
WHEEL_CHANNELS = ("v", "thetadot")
ROBOT_CHANNELS = ("V1", "V2", "psidot", "thetadot1", "thetadot2", "thetadot3")
AR1_PHI = 0.6


# ------------------------------------------------------------------ shared physics


def sgn_s(x, s):
    """Smooth sign ``x / sqrt(x^2 + s^2)`` (1), ``s`` in the units of ``x``."""
    return x / np.sqrt(x * x + s * s)


def mu_eq23(lam, mu_peak=MU_PEAK, lambda_peak=LAMBDA_PEAK, full_slip=FULL_SLIP):
    """Eq. (23), piece by piece: linear to the peak, then linear down to ``full_slip``
    mu_peak at |lambda| = 1 (dimensionless; odd in ``lambda``)."""
    a = np.abs(lam)
    rising = mu_peak * a / lambda_peak
    falling = mu_peak * (1.0 - (1.0 - full_slip) * (a - lambda_peak) / (1.0 - lambda_peak))
    return np.sign(lam) * np.where(a <= lambda_peak, rising, falling)


def _mu1(lam, mu_peak, lambda_peak):
    """:func:`mu_eq23` of one slip (a float: the ODE's right-hand side is scalar code)."""
    a = abs(lam)
    if a <= lambda_peak:
        m = mu_peak * a / lambda_peak
    else:
        m = mu_peak * (1.0 - (1.0 - FULL_SLIP) * (a - lambda_peak) / (1.0 - lambda_peak))
    return m if lam >= 0.0 else -m


def _slip1(ground_rate, w, eps):
    """:func:`slip` of one wheel (floats)."""
    y = max(abs(ground_rate), abs(w), abs(w - ground_rate))
    return (w - ground_rate) / math.sqrt(y * y + eps * eps)


def slip(ground_rate, w, eps):
    """Eq. (1): ``(w - w*) / y`` with ``y = max(|w*|, |w|, |w - w*|)`` regularised as
    ``sqrt(y^2 + eps^2)`` (rad/s in, dimensionless out; mirrored for reverse motion)."""
    y = np.maximum(np.maximum(np.abs(ground_rate), np.abs(w)), np.abs(w - ground_rate))
    return (w - ground_rate) / np.sqrt(y * y + eps * eps)


# ------------------------------------------------------------------ exact piecewise-linear maps


def _pl_levels(T, Y, levels):
    """Insert the times where the piecewise-linear ``(T, Y)`` crosses each of ``levels``
    (exact: linear inside a segment), so that a map with kinks at those levels is exact."""
    outT, outY = [T[0]], [Y[0]]
    for j in range(len(T) - 1):
        a, b = Y[j], Y[j + 1]
        cross = []
        for lev in levels:
            if (a - lev) * (b - lev) < 0.0:
                cross.append(T[j] + (lev - a) / (b - a) * (T[j + 1] - T[j]))
        for tc in sorted(cross):
            outT.append(tc)
            outY.append(a + (b - a) * (tc - T[j]) / (T[j + 1] - T[j]))
        outT.append(T[j + 1])
        outY.append(b)
    return np.asarray(outT), np.asarray(outY)


def pl_clip(T, Y, limit):
    """``clip(u, -limit, limit)`` of a piecewise-linear signal, exactly (N m in, N m out)."""
    T2, Y2 = _pl_levels(T, Y, (-limit, limit))
    return T2, np.clip(Y2, -limit, limit)


def pl_deadband(T, Y, width):
    """``sign(u) max(|u| - width, 0)`` of a piecewise-linear signal, exactly."""
    T2, Y2 = _pl_levels(T, Y, (-width, width))
    return T2, np.sign(Y2) * np.maximum(np.abs(Y2) - width, 0.0)


def pl_rate_limit(T, Y, rate):
    """A slew-rate limiter on a piecewise-linear command, exactly: the output tracks the
    command while the command's slope is within ``+-rate`` and otherwise ramps towards it
    at ``rate`` (units of Y per s), catching up where the lines meet. Starts on the
    command."""
    outT, outY = [T[0]], [Y[0]]
    y = Y[0]
    for j in range(len(T) - 1):
        t, tb = T[j], T[j + 1]
        s = (Y[j + 1] - Y[j]) / (tb - t)
        u = Y[j]
        while tb - t > 1e-13:
            e = u - y
            tol = 1e-12 * (1.0 + abs(u))
            if abs(e) <= tol and abs(s) <= rate:  # tracking to the segment's end
                t, u, y = tb, Y[j + 1], Y[j + 1]
                break
            direction = math.copysign(1.0, s) if abs(e) <= tol else math.copysign(1.0, e)
            closing = s - rate * direction  # de/dt while slewing
            if abs(e) > tol and e * closing < 0.0 and t - e / closing < tb - 1e-13:
                h = -e / closing  # the ramp meets the command inside the segment
                t, u = t + h, u + s * h
                y = u
                outT.append(t)
                outY.append(y)
                continue
            h = tb - t
            t, u, y = tb, u + s * h, y + rate * direction * h
        outT.append(tb)
        outY.append(y)
    return np.asarray(outT), np.asarray(outY)


def _pl_insert(T, Y, times):
    """Add corners at ``times`` (inside the span) without changing the signal."""
    extra = [t for t in times if T[0] < t < T[-1] and not np.any(np.isclose(T, t, atol=1e-12))]
    if not extra:
        return T, Y
    T2 = np.sort(np.concatenate([T, extra]))
    if Y.ndim == 1:
        return T2, np.interp(T2, T, Y)
    return T2, np.stack([np.interp(T2, T, y) for y in Y])


# ------------------------------------------------------------------ the single wheel


@dataclasses.dataclass(frozen=True)
class WheelPhysics:
    """What differs from the paper's wheel in one run (absent at the defaults).

    Units: c_rr, f, k, delta, scale (1); T_c, T_s, d, tau_max (N m); b (N m s/rad);
    w_s (rad/s); c_d (N s^2/m^2); c_lin (N s/m); angle (rad); lag (s); rate (N m/s);
    bias_v (m/s); bias_w (rad/s); patch (factor, t_on s, t_off s); delay_w (samples of the
    thetadot sensor's latency); inertia_factor (1: true J / the model's M r^2 / 2)."""

    c_rr: float = 0.0
    f: float = 0.0
    coulomb: float = 0.0
    coulomb_hard: bool = False
    coulomb_ws: float = 0.05
    b: float = 0.0
    stribeck: tuple[float, float, float] | None = None  # (T_c, T_s, w_s)
    c_d: float = 0.0
    c_lin: float = 0.0
    angle: float = 0.0
    lag: float = 0.0
    rate: float | None = None
    clip: float | None = None
    tau_max: float | None = None
    deadband: float | None = None
    delta: float = 0.0
    k: float = 0.0
    lambda_peak: float = LAMBDA_PEAK
    patch: tuple[float, float, float] | None = None
    bias_v: float = 0.0
    bias_w: float = 0.0
    scale_w: float = 0.0
    delay_w: int = 0
    inertia_factor: float = 1.0


def wheel_forces(ph: WheelPhysics):
    """The wheel's equations under ``ph``: a function ``forces(y, tau_in, adhesion, mode, dn)``
    of the state ``y = (v, theta, w, tau_m)`` (m/s, rad, rad/s, N m), the axle command after
    the piecewise-linear maps ``tau_in`` (N m), the factor on mu, the sign of the hard
    Coulomb friction ``mode`` (+-1, 0 stuck; None: no hard friction) and the rig's change of
    the normal load ``dn`` (N, added to the static load), returning the state
    derivative, the axle torque, ``r F`` and the wheel-side friction torque (N m). Scalar
    code with the case's constants bound once: it runs some 10^5 times per run."""
    r = W_RADIUS * (1.0 + ph.delta)
    inertia = W_INERTIA * ph.inertia_factor
    mu_peak, lp = MU_PEAK, ph.lambda_peak
    fall = mu_peak * (1.0 - FULL_SLIP) / (1.0 - lp)
    eps2 = W_EPS * W_EPS
    grade = W_MASS * G * math.sin(ph.angle)
    n0 = W_LOAD * math.cos(ph.angle)
    c_d, c_lin, c_rr, k, b, f = ph.c_d, ph.c_lin, ph.c_rr, ph.k, ph.b, ph.f
    tau_max, lag = ph.tau_max, ph.lag
    coulomb = ph.coulomb
    smooth_coulomb = coulomb if not ph.coulomb_hard else 0.0
    ws2 = ph.coulomb_ws**2
    stribeck = ph.stribeck

    def forces(y, tau_in, adhesion, mode, dn=0.0):
        v, _, w, tau_m = y
        n_static = n0 + dn
        wg = v / r
        d = max(abs(wg), abs(w), abs(w - wg))
        lam = (w - wg) / math.sqrt(d * d + eps2)  # eq. (1)
        a = abs(lam)
        mu = mu_peak * a / lp if a <= lp else mu_peak - fall * (a - lp)  # eq. (23)
        mu = adhesion * (mu if lam >= 0.0 else -mu)
        # Body resistances R = R0 + R1 N (N): drag, damping and gravity; rolling resistance.
        r0 = c_d * v * abs(v) + c_lin * v + grade
        r1 = c_rr * v / math.sqrt(v * v + 1e-4)  # sgn_s(v, 0.01 m/s)
        # N = N0 + k M a and M a = mu N - R0 - R1 N, both linear in N: solved for N.
        N = (n_static - k * r0) / (1.0 - k * (mu - r1)) if k else n_static
        F = mu * N
        dv = (F - r0 - r1 * N) / W_MASS
        tau = tau_in if tau_max is None else tau_in / math.sqrt(1.0 + (tau_in / tau_max) ** 2)
        if lag > 0.0:
            dtau_m, axle = (tau - tau_m) / lag, tau_m
        else:
            dtau_m, axle = 0.0, tau
        friction = b * w + f * N * r * w / math.sqrt(w * w + 1e-4)  # sgn_s(w, 0.01 rad/s)
        if smooth_coulomb:
            friction += smooth_coulomb * w / math.sqrt(w * w + ws2)
        if stribeck is not None:
            tc, ts_, w_s = stribeck
            friction += (tc + (ts_ - tc) * math.exp(-((w / w_s) ** 2))) * sgn_s(w, 0.01)
        if mode:
            friction += coulomb * mode
        dw = 0.0 if mode == 0 else (axle - F * r - friction) / inertia  # 0: stuck
        return [dv, w, dw, dtau_m], axle, F * r, friction

    return forces


def _solve(f, y, a, b, events=None):
    """One segment with events (solve_ivp's LSODA), for the hybrid friction."""
    sol = solve_ivp(
        f, (a, b), y, method=METHOD, rtol=RTOL, atol=ATOL, max_step=b - a, events=events
    )
    if sol.status < 0:
        raise RuntimeError(f"generator failed at t = {a:.4f} s: {sol.message}")
    return sol


class _Segments:
    """LSODA restarted at every corner of the input (``scipy.integrate.ode``: the same
    solver as ``solve_ivp(method="LSODA")`` without its per-call set-up, which costs more
    than the 10 ms segment's steps). ``rhs(t, y, seg)`` gets this segment's constants."""

    def __init__(self, rhs):
        self.seg = None
        self.ode = ode(lambda t, y: rhs(t, y, self.seg)).set_integrator(
            "lsoda", rtol=RTOL, atol=ATOL, max_step=DT, nsteps=100_000
        )

    def advance(self, y, a, b, seg):
        self.seg = seg
        self.ode.set_initial_value(y, a)
        out = self.ode.integrate(b)
        if not self.ode.successful():
            raise RuntimeError(f"generator failed at t = {a:.4f} s")
        return np.array(out)  # a copy: the rows kept must not share the solver's buffer


def _advance_wheel(y, a, b, tau, ph, forces, adhesion, hyb, dn=lambda t: 0.0):
    """Integrate the wheel over one segment ``[a, b]`` with the linear axle command
    ``tau(t)`` and the linear load change ``dn(t)`` (N); ``hyb`` carries the hard-Coulomb
    mode across segments (and the smooth cases' stepper)."""
    if not ph.coulomb_hard:
        return hyb["stepper"].advance(y, a, b, (tau, adhesion, dn))
    t, stalls = a, 0
    while b - t > 1e-13:
        mode = hyb["mode"]
        if mode == 0:
            y = y.copy()
            y[2] = 0.0
            _, axle, rF, fr = forces(y, tau(t), adhesion, 0, dn(t))
            if abs(axle - rF - fr) > ph.coulomb:  # already past break-away: it slides
                mode = hyb["mode"] = int(math.copysign(1.0, axle - rF - fr))
        if mode == 0:

            def ev(s, z):
                _, axle, rF, fr = forces(z, tau(s), adhesion, 0, dn(s))
                return abs(axle - rF - fr) - ph.coulomb  # breaks away where it reaches T_c

            ev.direction = 1.0
        else:

            def ev(s, z, mode=mode):
                return z[2] * mode  # the wheel stops (and may reverse or stick)

            ev.direction = -1.0
        ev.terminal = True

        def f(s, z, mode=mode):
            return forces(z, tau(s), adhesion, mode, dn(s))[0]

        sol = _solve(f, y, t, b, events=[ev])
        if sol.status != 1:
            return sol.y[:, -1]
        te, y = float(sol.t_events[0][0]), sol.y_events[0][0].copy()
        stalls = stalls + 1 if te - t < 1e-10 else 0
        t = te
        y[2] = 0.0
        _, axle, rF, fr = forces(y, tau(t), adhesion, 0, dn(t))
        net = axle - rF - fr
        hyb["mode"] = 0 if abs(net) <= ph.coulomb else int(math.copysign(1.0, net))
        if stalls > 3:  # at the break-away threshold: let it slide a microsecond
            hyb["mode"] = int(math.copysign(1.0, net)) if net else 1
            h = min(1e-6, b - t)
            y = _solve(
                lambda s, z, m=hyb["mode"]: forces(z, tau(s), adhesion, m, dn(s))[0], y, t, t + h
            ).y[:, -1]
            t, stalls = t + h, 0
    return y


def _applied_pl(ts, tau_cmd, ph: WheelPhysics):
    """The axle torque before the wheel's states act on it, as exact corners ``(T, Y)``."""
    T, Y = np.asarray(ts, float), np.asarray(tau_cmd, float)
    if ph.deadband is not None:
        T, Y = pl_deadband(T, Y, ph.deadband)
    if ph.clip is not None:
        T, Y = pl_clip(T, Y, ph.clip)
    if ph.rate is not None:
        T, Y = pl_rate_limit(T, Y, ph.rate)
    if ph.patch is not None:
        T, Y = _pl_insert(T, Y, ph.patch[1:])
    return T, Y


def simulate_wheel(ts, tau_cmd, ph: WheelPhysics, load=None):
    """Solve the wheel from rest under the command ``tau_cmd`` (N m at ``ts``, s) and, if
    given, the rig's change of the normal load ``load`` (N at ``ts``, linear between them).

    Returns ``{"v", "theta", "thetadot", "tau_m", "axle_torque", "slip"}`` at ``ts`` (m/s,
    rad, rad/s, N m, N m, 1)."""
    T, Y = _applied_pl(ts, tau_cmd, ph)
    idx = np.searchsorted(T, ts)
    assert np.allclose(T[idx], ts, rtol=0, atol=1e-12)
    is_out = np.zeros(len(T), bool)
    is_out[idx] = True
    y = np.zeros(4)
    y[3] = Y[0] if ph.tau_max is None else Y[0] / math.sqrt(1 + (Y[0] / ph.tau_max) ** 2)
    forces = wheel_forces(ph)
    stepper = _Segments(lambda t, z, seg: forces(z, seg[0](t), seg[1], None, seg[2](t))[0])
    L = np.zeros(len(T)) if load is None else np.interp(T, ts, np.asarray(load, float))
    hyb = {"mode": 0, "stepper": stepper}
    rows = [y]
    for j in range(len(T) - 1):
        a, b = T[j], T[j + 1]
        if b - a > 1e-13:
            s = (Y[j + 1] - Y[j]) / (b - a)

            def tau(t, y0=Y[j], s=s, a=a):
                return y0 + s * (t - a)

            sl = (L[j + 1] - L[j]) / (b - a)

            def dn(t, n0=L[j], sl=sl, a=a):
                return n0 + sl * (t - a)

            adhesion = 1.0
            if ph.patch is not None and ph.patch[1] <= 0.5 * (a + b) <= ph.patch[2]:
                adhesion = ph.patch[0]
            y = _advance_wheel(y, a, b, tau, ph, forces, adhesion, hyb, dn)
        if is_out[j + 1]:
            rows.append(y)
    S = np.asarray(rows)
    out = {"v": S[:, 0], "theta": S[:, 1], "thetadot": S[:, 2], "tau_m": S[:, 3]}
    axle = np.interp(ts, T, Y)
    if ph.tau_max is not None:
        axle = axle / np.sqrt(1 + (axle / ph.tau_max) ** 2)
    out["axle_torque"] = S[:, 3] if ph.lag > 0 else axle
    out["slip"] = slip(S[:, 0] / (W_RADIUS * (1 + ph.delta)), S[:, 2], W_EPS)
    return out


def wheel_torque(n: int, rng: np.random.Generator, pulses: bool = True) -> np.ndarray:
    """A drive torque command (N m) at ``n`` samples that changes at every sample (see the
    module docstring); without ``pulses``, gentle: the wheel never passes the traction
    peak (the same random draws)."""
    t = np.arange(n) / FS
    T = t[-1] if n > 1 else 1.0
    peak = W_PEAK_TORQUE
    period = T / 4
    phase = (t % period) / period
    height = rng.uniform(0.3, 0.45) * peak
    trap = np.clip(np.minimum(phase / 0.2, (0.9 - phase) / 0.2), 0.0, 1.0) * height
    first = rng.choice([-1.0, 1.0])
    sign = np.where((t // period) % 2 == 0, first, -first)  # reversals
    kick = np.where((phase > 0.45) & (phase < 0.48), rng.uniform(1.4, 1.7) * peak, 0.0)
    kick = kick if pulses else 0.0 * kick
    f0, f1 = rng.uniform(0.08, 0.12), rng.uniform(0.3, 0.5)
    chirp = 0.1 * peak * np.sin(2 * np.pi * (f0 + f1 * t / T) * t + rng.uniform(0, 2 * np.pi))
    walk = np.cumsum(rng.normal(0.0, 0.01 * peak, n)) / np.sqrt(n)
    start = np.clip(t / (0.02 * T), 0.0, 1.0)  # from rest and zero command, as a log starts
    return start * (sign * (trap + kick) + chirp + walk)


# ------------------------------------------------------------------ the omni robot


@dataclasses.dataclass(frozen=True)
class RobotPhysics:
    """What differs from the paper's robot in one run (absent at the defaults): b
    (N m s/rad), angle (rad, the ground rising along world X), c_rr (1), lag (s), loads
    (fractions of M_p g per wheel)."""

    b: float = 0.0
    angle: float = 0.0
    c_rr: float = 0.0
    lag: float = 0.0
    loads: tuple[float, float, float] = (1 / 3, 1 / 3, 1 / 3)


def _robot_rhs(t, y, tau, ph: RobotPhysics, loads):
    """``y = (X, Y, psi, dX, dY, psidot, w1..3, tau_m1..3)``, world-frame rates (scalar code:
    the right-hand side runs some 10^5 times per run)."""
    psi, xd, yd, pd = y[2], y[3], y[4], y[5]
    c, s = math.cos(psi), math.sin(psi)
    v1, v2 = c * xd + s * yd, -s * xd + c * yd  # body-frame velocity, m/s
    fb1 = fb2 = moment = 0.0
    out = [xd, yd, pd, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    for i in range(3):
        d1, d2 = _DIRS[i]
        u = d1 * v1 + d2 * v2 + R_L * pd  # contact speed along the drive direction, m/s
        w = y[6 + i]
        traction = _mu1(_slip1(u / R_RADIUS, w, R_EPS), R_MU_PEAK, LAMBDA_PEAK) * loads[i]
        push = traction - ph.c_rr * loads[i] * u / math.sqrt(u * u + 1e-4)  # sgn_s(u, 0.01)
        fb1 += push * d1
        fb2 += push * d2
        moment += R_L * push
        if ph.lag > 0:
            axle = y[9 + i]
            out[9 + i] = (tau[i] - axle) / ph.lag
        else:
            axle = tau[i]
        out[6 + i] = (axle - R_RADIUS * traction - ph.b * w) / R_WHEEL_INERTIA
    out[3] = (c * fb1 - s * fb2 - R_MASS * G * math.sin(ph.angle)) / R_MASS
    out[4] = (s * fb1 + c * fb2) / R_MASS
    out[5] = moment / R_INERTIA
    return out


def simulate_robot(ts, taus, ph: RobotPhysics):
    """Solve the robot from rest under the wheel torque commands ``taus`` (N m, shape
    ``(3, n)`` at ``ts``). Returns the measured channels (clean) and ``slip1..3``."""
    taus = np.asarray(taus, float)
    loads = [float(x) * R_MASS * G * math.cos(ph.angle) for x in ph.loads]
    y = np.zeros(12)
    y[9:12] = taus[:, 0]

    def rhs(t, z, seg):
        t0, s, a = seg
        return _robot_rhs(t, z, [t0[i] + s[i] * (t - a) for i in range(3)], ph, loads)

    stepper = _Segments(rhs)
    rows = [y]
    for j in range(len(ts) - 1):
        a, b = ts[j], ts[j + 1]
        s = ((taus[:, j + 1] - taus[:, j]) / (b - a)).tolist()
        t0 = taus[:, j].tolist()
        y = stepper.advance(y, a, b, (t0, s, a))
        rows.append(y)
    S = np.asarray(rows)
    c, s_ = np.cos(S[:, 2]), np.sin(S[:, 2])
    V1 = c * S[:, 3] + s_ * S[:, 4]
    V2 = -s_ * S[:, 3] + c * S[:, 4]
    out = {"V1": V1, "V2": V2, "psidot": S[:, 5]}
    u = np.stack([V1, V2], axis=1) @ R_DIRS.T + R_L * S[:, 5:6]
    for i in range(3):
        out[f"thetadot{i + 1}"] = S[:, 6 + i]
        out[f"slip{i + 1}"] = slip(u[:, i] / R_RADIUS, S[:, 6 + i], R_EPS)
    out["axle_torque"] = S[:, 9:12].T if ph.lag > 0 else taus
    return out


def robot_torques(n: int, rng: np.random.Generator) -> np.ndarray:
    """Three wheel torque commands (N m, shape ``(3, n)``), each changing at every sample."""
    t = np.arange(n) / FS
    T = t[-1] if n > 1 else 1.0
    peak = R_PEAK_TORQUE
    period = T / 3
    out = []
    for i in range(3):
        shift = (i / 3 + rng.uniform(-0.05, 0.05)) * period
        phase = ((t + shift) % period) / period
        height = rng.uniform(0.5, 0.8) * peak
        trap = np.clip(np.minimum(phase / 0.15, (0.85 - phase) / 0.15), 0.0, 1.0) * height
        first = rng.choice([-1.0, 1.0])
        sign = np.where(((t + shift) // period) % 2 == 0, first, -first)
        pulses = np.where((phase > 0.4) & (phase < 0.48), rng.uniform(5.0, 6.0) * peak, 0.0)
        f0, f1 = rng.uniform(0.08, 0.15), rng.uniform(0.2, 0.4)
        chirp = 0.2 * peak * np.sin(2 * np.pi * (f0 + f1 * t / T) * t + rng.uniform(0, 6.28))
        walk = np.cumsum(rng.normal(0.0, 0.02 * peak, n)) / np.sqrt(n)
        start = np.clip(t / (0.02 * T), 0.0, 1.0)
        out.append(start * (sign * (trap + pulses) + chirp + walk))
    return np.asarray(out)


# ------------------------------------------------------------------ sensors


def _noisy(clean: dict, sigma0: dict, kind: str, rng, theta=None):
    """The measured channels and their sigma under the noise model ``kind``."""
    data, sigma = {}, {}
    for c, x in clean.items():
        s0 = sigma0[c]
        if kind == "white":
            data[c], sigma[c] = x + rng.normal(0.0, s0, x.shape), s0
        elif kind == "ar1":
            e = np.empty_like(x)
            e[0] = rng.normal(0.0, s0)
            innov = rng.normal(0.0, s0 * math.sqrt(1 - AR1_PHI**2), x.shape)
            for k in range(1, len(x)):
                e[k] = AR1_PHI * e[k - 1] + innov[k]
            data[c], sigma[c] = x + e, s0
        elif kind == "relative":
            sk = s0 * (0.5 + np.abs(x) / max(np.max(np.abs(x)), 1e-12))
            data[c], sigma[c] = x + rng.normal(0.0, 1.0, x.shape) * sk, sk
        elif kind == "quantised":
            if c == "thetadot":
                q = s0 * DT * math.sqrt(24.0)  # rad per encoder count
                off = rng.uniform(0.0, q)  # where the encoder's zero falls
                ang = q * np.floor((theta + off) / q)
                rate = np.gradient(ang, DT)  # central differences, one-sided at the ends
                data[c] = rate
            else:
                qv = s0 * math.sqrt(12.0)
                data[c] = qv * np.round(x / qv)
            sigma[c] = s0
        else:
            raise ValueError(f"unknown noise model {kind!r}")
    return data, sigma


# ------------------------------------------------------------------ the cases

_PERIOD = 0.25  # of the run: the wheel's torque period


def _wheel(hidden, note, in_library=True, require=None, noise="white", seed=0, **physics):
    return {
        "hidden": list(hidden),
        "in_library": in_library,
        "note": note,
        "require": [
            list(g) for g in (require if require is not None else [hidden] if hidden else [])
        ],
        "noise": noise,
        "seed": seed,
        "physics": physics,
    }


_FRICTION = ["coulomb_drivetrain_friction", "rolling_resistance_moment"]
WHEEL_CASES: dict[str, dict[str, Any]] = {
    "rolling_resistance": _wheel(["rolling_resistance"], "c_rr = 0.008: R = 0.16 N", c_rr=0.008),
    "rolling_moment": _wheel(
        _FRICTION,
        "f = 0.008: T = f N r = 0.047 N m (at a constant load the "
        "same torque as Coulomb friction: either name)",
        f=0.008,
    ),
    "coulomb_hard": _wheel(
        _FRICTION, "T_c = 0.05 N m with a true sign and sticking", coulomb=0.05, coulomb_hard=True
    ),
    "coulomb_smooth": _wheel(_FRICTION, "T_c = 0.05 N m, sgn_s at 0.05 rad/s", coulomb=0.05),
    "viscous_bearing": _wheel(
        ["viscous_bearing_friction"], "b = 0.0025 N m s/rad (0.075 N m at 30 rad/s)", b=0.0025
    ),
    "stribeck": _wheel(
        ["stribeck_friction"],
        "T_c = 0.04, T_s = 0.12 N m, w_s = 1 rad/s, no viscous part",
        stribeck=(0.04, 0.12, 1.0),
    ),
    "quadratic_drag": _wheel(
        ["quadratic_drag"], "c_d = 0.006 N s^2/m^2 (0.15 N at 5 m/s)", c_d=0.006
    ),
    "ground_slope": _wheel(
        ["ground_slope"], "angle = 0.006 rad (0.34 deg): M g sin = 0.12 N", angle=0.006
    ),
    "body_damping": _wheel(
        ["linear_drag"],
        "c = 0.05 N s/m: R = c v (while rolling, a bearing's b = c r^2 = 0.0045 N m s)",
        c_lin=0.05,
    ),
    "actuator_lag": _wheel(["actuator_lag"], "T = 0.08 s", lag=0.08),
    "rate_limit": _wheel(
        ["actuator_rate_limit"],
        "hard slew limit 80 N m/s (the pulses' edges, 700+ N m/s, ramp over 0.1 s)",
        rate=80.0,
    ),
    "torque_clip": _wheel(
        ["torque_limit"], "hard clip at 6.5 N m (the pulses reach 8.5-10.5 N m)", clip=6.5
    ),
    "torque_saturation": _wheel(
        ["torque_saturation"],
        "tau / sqrt(1 + (tau / 8 N m)^2): -3 % at 2 N m, 9.5 -> 6.1 N m",
        tau_max=8.0,
    ),
    "deadband": _wheel(
        [], "drive deadband d = 0.15 N m (not in the library)", in_library=False, deadband=0.15
    ),
    "radius_error": _wheel(["radius_error"], "delta = -0.05 (a deflected tyre)", delta=-0.05),
    "load_transfer": _wheel(["load_transfer"], "k = 0.4 (N +-30 % in the pulses)", k=0.4),
    "peak_shift": _wheel(["peak_slip_shift"], "lambda_peak 0.3 instead of 0.15", lambda_peak=0.3),
    "adhesion_patch": _wheel(
        [],
        "mu x 0.5 for 0.3 of a period over run 0's second pulse (a "
        "local effect: expected status local_effect)",
        in_library=False,
        patch=0.5,
    ),
    "sensor_delay_thetadot": _wheel(
        [], "thetadot read 30 ms late (3 samples; not in the library)", in_library=False, delay_w=3
    ),
    "inertia_error": _wheel(
        [],
        "J = 1.2 M r^2 / 2 where the model has M r^2 / 2 (no effect or free parameter changes J)",
        in_library=False,
        inertia_factor=1.2,
    ),
    "sensor_bias_v": _wheel(
        ["sensor_bias"], "v reads +0.3 m/s", require=[["sensor_bias:v"]], bias_v=0.3
    ),
    "sensor_bias_thetadot": _wheel(
        ["sensor_bias"], "thetadot reads +1.0 rad/s", require=[["sensor_bias:thetadot"]], bias_w=1.0
    ),
    "sensor_scale_thetadot": _wheel(
        ["sensor_scale"], "thetadot reads x 1.05", require=[["sensor_scale:thetadot"]], scale_w=0.05
    ),
    "lag+moment": _wheel(
        ["actuator_lag", *_FRICTION],
        "T = 0.08 s and f = 0.008",
        require=[["actuator_lag"], _FRICTION],
        lag=0.08,
        f=0.008,
    ),
    "drag+bias": _wheel(
        ["quadratic_drag", "sensor_bias"],
        "c_d = 0.006 and v bias +0.3 m/s",
        require=[["quadratic_drag"], ["sensor_bias:v"]],
        c_d=0.006,
        bias_v=0.3,
    ),
}
for _s in range(6):
    WHEEL_CASES[f"none:{_s}"] = _wheel([], f"no effect, white noise, seed {_s}", seed=_s)
for _s in range(2):
    WHEEL_CASES[f"none_ar1:{_s}"] = _wheel(
        [], f"no effect, AR(1) noise phi = {AR1_PHI}", noise="ar1", seed=_s
    )
    WHEEL_CASES[f"none_quant:{_s}"] = _wheel(
        [], "no effect, quantised encoder and speed", noise="quantised", seed=_s
    )
WHEEL_CASES["none_relative:0"] = _wheel(
    [], "no effect, noise sd 0.5-1.5 sigma with |y|", noise="relative"
)


def _robot(hidden, note, in_library=True, noise="white", seed=0, **physics):
    return {
        "hidden": list(hidden),
        "in_library": in_library,
        "note": note,
        "require": [list(hidden)] if hidden else [],
        "noise": noise,
        "seed": seed,
        "physics": physics,
    }


ROBOT_CASES: dict[str, dict[str, Any]] = {
    "none:0": _robot([], "no effect, white noise, seed 0"),
    "none:1": _robot([], "no effect, white noise, seed 1", seed=1),
    "viscous_bearing": _robot(
        ["viscous_bearing_friction"], "b = 0.03 N m s/rad on each wheel", b=0.03
    ),
    "ground_slope": _robot(["ground_slope"], "angle = 0.02 rad along world X (9.8 N)", angle=0.02),
    "rolling_resistance": _robot(
        ["rolling_resistance"], "c_rr = 0.02 per wheel (3.3 N)", c_rr=0.02
    ),
    "actuator_lag": _robot(["actuator_lag"], "T = 0.1 s on each wheel", lag=0.1),
    "uneven_loads": _robot(
        [],
        "N = (0.25, 0.33, 0.42) M g (not in the library)",
        in_library=False,
        loads=(0.25, 0.33, 0.42),
    ),
}


def _seed(*parts) -> int:
    return zlib.crc32(repr(parts).encode())


def _physics(spec: dict, k: int, n: int) -> WheelPhysics:
    kw = dict(spec["physics"])
    if "patch" in kw:
        factor = kw.pop("patch")
        T = (n - 1) / FS
        on = (1 + 0.3) * _PERIOD * T  # the second period's pulse sits at 0.45-0.48 of it
        kw["patch"] = (factor, on, on + 0.3 * _PERIOD * T) if k == 0 else None
    return WheelPhysics(**kw)


def wheel_case(case: str, n_samples: int = 2000, n_runs: int = 4, seed: int = 0) -> list[dict]:
    """The runs of one single-wheel case of :data:`WHEEL_CASES` (see the module docstring).

    Each run: ``{"name", "ts" (s), "torque" (N m, the command), "data": {"v" (m/s),
    "thetadot" (rad/s)}, "sigma": {channel: float or (n,) array}, "truth": {...}}``. The
    torques depend on ``seed``, the case's own seed and the run, not on the effect, so a
    case and ``none:0`` share their torques (and noise draws) run by run."""
    spec = {**WHEEL_CASES, **LOOP_CASES}[case]
    runs = []
    for k in range(n_runs):
        base = (seed, spec["seed"], k)
        rng = np.random.default_rng(_seed("torque", *base))
        tau = wheel_torque(n_samples, rng, pulses=not spec.get("gentle", False))
        runs.append(wheel_run(case, tau, k=k, seed=seed))
    return runs


def wheel_run(
    case: str,
    tau: np.ndarray,
    k: int = 0,
    seed: int = 0,
    name: str | None = None,
    load: np.ndarray | None = None,
):
    """One run of ``case`` under the torque command ``tau`` (N m at 100 Hz, from rest) and
    the rig's load change ``load`` (N at the same samples; none by default): the case's
    physics of run ``k`` (an adhesion patch is in run 0 only) and its noise, drawn as
    :func:`wheel_case` draws run ``k``'s (same seeds). A designed run is measured so."""
    spec = {**WHEEL_CASES, **LOOP_CASES}[case]
    n_samples = len(tau)
    ts = np.arange(n_samples) / FS
    base = (seed, spec["seed"], k)
    ph = _physics(spec, k, n_samples)
    sol = simulate_wheel(ts, np.asarray(tau, dtype=np.float64), ph, load=load)
    w = sol["thetadot"]
    if ph.delay_w:  # the sensor's latency, whole samples: w at rest before the start
        w = np.concatenate([np.full(ph.delay_w, w[0]), w[: -ph.delay_w]])
    clean = {"v": sol["v"] + ph.bias_v, "thetadot": w * (1 + ph.scale_w) + ph.bias_w}
    rng = np.random.default_rng(_seed("noise", *base))
    data, sigma = _noisy(clean, WHEEL_SIGMA, spec["noise"], rng, theta=sol["theta"])
    truth = _truth(case, spec, ph, MU_PEAK, ph.lambda_peak, W_EPS, clean, sol)
    truth["max_slip"] = float(np.max(np.abs(sol["slip"])))
    run = _run(k, ts, tau, data, sigma, truth)
    if load is not None:
        run["load_change"] = np.asarray(load, dtype=np.float64)
    if name is not None:
        run["name"] = name
    return run


def _truth(case, spec, ph, mu_peak, lambda_peak, slip_eps, clean, sol) -> dict[str, Any]:
    """What a run was made from: the case, the curve, the physics that differs from the
    defaults, the noise, the clean channels and the torque at the axle."""
    return {
        "case": case,
        "note": spec["note"],
        "mu_peak": mu_peak,
        "lambda_peak": lambda_peak,
        "slip_eps": slip_eps,
        "physics": {
            f.name: getattr(ph, f.name)
            for f in dataclasses.fields(ph)
            if getattr(ph, f.name) != f.default
        },
        "noise": spec["noise"],
        "clean": clean,
        "axle_torque": sol["axle_torque"],
    }


def _run(k, ts, torque, data, sigma, truth) -> dict[str, Any]:
    return {"name": f"run{k}", "ts": ts, "torque": torque, "data": data, "sigma": sigma,
            "truth": truth}  # fmt: skip


def robot_case(case: str, n_samples: int = 2000, n_runs: int = 4, seed: int = 0) -> list[dict]:
    """The runs of one omni-robot case of :data:`ROBOT_CASES`: as :func:`wheel_case`, with
    ``torque`` of shape ``(3, n)`` and channels ``V1``, ``V2`` (m/s), ``psidot``,
    ``thetadot1..3`` (rad/s)."""
    spec = ROBOT_CASES[case]
    ph = RobotPhysics(**spec["physics"])
    ts = np.arange(n_samples) / FS
    runs = []
    for k in range(n_runs):
        base = (seed, spec["seed"], k)
        taus = robot_torques(n_samples, np.random.default_rng(_seed("robot torque", *base)))
        sol = simulate_robot(ts, taus, ph)
        clean = {c: sol[c] for c in ROBOT_CHANNELS}
        rng = np.random.default_rng(_seed("robot noise", *base))
        data, sigma = _noisy(clean, ROBOT_SIGMA, spec["noise"], rng)
        truth = _truth(case, spec, ph, R_MU_PEAK, LAMBDA_PEAK, R_EPS, clean, sol)
        truth["max_slip"] = [float(np.max(np.abs(sol[f"slip{i}"]))) for i in (1, 2, 3)]
        runs.append(_run(k, ts, taus, data, sigma, truth))
    return runs


# Cases of the design benchmark (experiments/design_loop.py), not of the diagnosis's: runs
# too gentle to tell the physics apart (the wheel never passes the traction peak), where a
# friction torque on the wheel and a force on the body look alike.
LOOP_CASES: dict[str, dict[str, Any]] = {
    "rolling_resistance_gentle": {
        **_wheel(
            ["rolling_resistance"], "c_rr = 0.008: R = 0.16 N; gentle runs (no pulses)", c_rr=0.008
        ),
        "gentle": True,
    },
    "coulomb_gentle": {
        **_wheel(_FRICTION, "T_c = 0.05 N m (smooth sign); gentle runs (no pulses)", coulomb=0.05),
        "gentle": True,
    },
}


def cases(vehicle: str) -> dict[str, dict[str, Any]]:
    return WHEEL_CASES if vehicle == "wheel" else ROBOT_CASES


def make_case(vehicle: str, case: str, n_samples: int = 2000, n_runs: int = 4, seed: int = 0):
    make = wheel_case if vehicle == "wheel" else robot_case
    return make(case, n_samples, n_runs, seed)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicle", choices=["wheel", "robot"], default="wheel")
    ap.add_argument("--cases", nargs="*")
    ap.add_argument("--samples", type=int, default=2000)
    ap.add_argument("--runs", type=int, default=4)
    ap.add_argument("--list", action="store_true")
    args = ap.parse_args()
    table = cases(args.vehicle)
    if args.list:
        for c, spec in table.items():
            print(f"{c:24s} {', '.join(spec['hidden']) or '-':48s} {spec['note']}")
        return
    ref = make_case(args.vehicle, "none:0", args.samples, args.runs)
    for c in args.cases or list(table):
        runs = make_case(args.vehicle, c, args.samples, args.runs)
        dev = []
        for r, r0 in zip(runs, ref, strict=True):
            for ch, x in r["truth"]["clean"].items():
                z = (x - r0["truth"]["clean"][ch]) / np.asarray(r["sigma"][ch])
                dev.append((ch, float(np.max(np.abs(z))), float(np.sqrt(np.mean(z * z)))))
        worst = max(dev, key=lambda d: d[1])
        slips = [r["truth"]["max_slip"] for r in runs]
        print(
            f"{c:24s} largest |clean - none:0| {worst[1]:7.1f} sigma ({worst[0]}), "
            f"RMS {worst[2]:6.2f}; max |slip| {np.max(slips):.2f}"
        )


if __name__ == "__main__":
    main()
