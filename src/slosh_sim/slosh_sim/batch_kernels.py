"""Compiled kernels of the vectorised batch simulation (``batch_vector``), one call per step of
all runs: the per-run arithmetic of the scalar cores, written as loops over the runs and
compiled with numba, so a step costs one call instead of dozens of small numpy operations.

Every kernel does the scalar core's operations in the scalar core's order (the command shaper
of ``hexapod_driver.command_shaper``, the multimodal fluid of ``fluid_multimodal``, the drive of
``slosh_sim.drive``), so the runs equal ``batch.simulate`` up to round-off. Compiled code is
cached beside this file; the first use after an install compiles (seconds).
"""
import math

import numpy as np
from numba import njit

from hexapod_driver.command_shaper import (LIMIT_ACCELERATION, LIMIT_JERK, LIMIT_STROKE,
                                           LIMIT_VELOCITY, _REST_VELOCITY)

__all__ = ['shaper_step', 'violations', 'multimodal_init', 'multimodal_block', 'linear_block',
           'pendulum_block', 'drive_block', 'rig_block', 'control_period', 'lu_factor',
           'lu_solve']

_JIT = dict(cache=True, nogil=True, error_model='numpy')


# --- command shaper (MODE_RUN) ----------------------------------------------------------------

@njit(**_JIT)
def _step_violation(x, v, a, x1, v1, stroke, vmax):
    if abs(v1) > vmax:
        return LIMIT_VELOCITY
    if abs(x1) > stroke:
        return LIMIT_STROKE
    if a != 0.0 and ((v > 0.0 and 0.0 > v1) or (v < 0.0 and 0.0 < v1)):
        if abs(x - v * v / (2.0 * a)) > stroke:
            return LIMIT_STROKE
    return 0


@njit(**_JIT)
def _brake(v, a_prev, dt, d, a_lim):
    r = -v / dt
    q = abs(r) / d
    if q > 0.0:
        n = math.ceil((math.sqrt(8.0 * q + 1.0) - 1.0) / 2.0) - 1
        if n < 0:
            n = 0
        a_star = math.copysign((abs(r) + d * n * (n + 1) / 2.0) / (n + 1), r)
    else:
        a_star = 0.0
    low = max(-a_lim, a_prev - d)
    high = min(a_lim, a_prev + d)
    if low > high:
        low = high = max(-a_lim, min(a_lim, a_prev))
    return min(max(a_star, low), high)


@njit(**_JIT)
def _violation(x, v, a, stroke, vmax, dt, d, a_lim, max_steps):
    x1, v1 = x + v * dt + 0.5 * a * dt * dt, v + a * dt
    bad = _step_violation(x, v, a, x1, v1, stroke, vmax)
    if bad:
        return bad
    x, v = x1, v1
    for _ in range(max_steps):
        if abs(v) <= _REST_VELOCITY and abs(a) <= d:
            return 0 if abs(x) + abs(v) * dt <= stroke else LIMIT_STROKE
        r = -v / dt
        q = abs(r) / d
        n = math.ceil((math.sqrt(8.0 * q + 1.0) - 1.0) / 2.0) - 1
        if n < 0:
            n = 0
        a_star = math.copysign((abs(r) + d * n * (n + 1) / 2.0) / (n + 1), r)
        low = a - d if a - d > -a_lim else -a_lim
        high = a + d if a + d < a_lim else a_lim
        if low <= a_star <= high:
            m = abs(a_star)
            travel = (n + 1) * v * dt + math.copysign(
                dt * dt * (m * (n + 1) ** 2 / 2.0 - d * n * (n + 1) * (2 * n + 1) / 12.0),
                a_star)
            return 0 if abs(x + travel) <= stroke else LIMIT_STROKE
        a = low if a_star < low else high
        x1, v1 = x + v * dt + 0.5 * a * dt * dt, v + a * dt
        bad = _step_violation(x, v, a, x1, v1, stroke, vmax)
        if bad:
            return bad
        x, v = x1, v1
    return LIMIT_STROKE


@njit(**_JIT)
def shaper_step(x, v, a, requested, par, max_steps, live, counts):
    """``CommandShaper.step`` in MODE_RUN for every run: arrays ``x, v, a`` (the shaper state,
    updated in place) and ``requested``; ``par`` = (dt, stroke, velocity, acceleration,
    max_delta, margin); ``counts`` (runs x 4): the limit counters (acceleration, jerk, velocity,
    stroke), incremented in place for the ``live`` runs. Returns 1 if a state left the
    envelope (never expected)."""
    dt, p_stroke, vmax, a_lim, d, margin = par[0], par[1], par[2], par[3], par[4], par[5]
    stroke = p_stroke - margin
    stroke_relaxed = p_stroke - 0.5 * margin
    escaped = 0
    for i in range(x.shape[0]):
        xi, vi, ai = x[i], v[i], a[i]
        limits = 0
        target = requested[i]
        if abs(target) > a_lim:
            target = math.copysign(a_lim, target)
            limits |= LIMIT_ACCELERATION
        low = max(-a_lim, ai - d)
        high = min(a_lim, ai + d)
        if low > high:
            low = high = max(-a_lim, min(a_lim, ai))
        if target < low or target > high:
            target = min(max(target, low), high)
            limits |= LIMIT_JERK
        bad = _violation(xi, vi, target, stroke, vmax, dt, d, a_lim, max_steps)
        if bad:
            limits |= bad
            safe = _brake(vi, ai, dt, d, a_lim)
            if _violation(xi, vi, safe, stroke_relaxed, vmax, dt, d, a_lim, max_steps):
                applied = safe
            else:
                lo, hi = safe, target
                for _ in range(30):
                    mid = 0.5 * (lo + hi)
                    if _violation(xi, vi, mid, stroke, vmax, dt, d, a_lim, max_steps):
                        hi = mid
                    else:
                        lo = mid
                    if abs(hi - lo) <= 1e-4 * d:
                        break
                applied = lo
        else:
            applied = target
        x1 = xi + vi * dt + 0.5 * applied * dt * dt
        v1 = vi + applied * dt
        if not (abs(x1) <= p_stroke and abs(v1) <= vmax):
            escaped = 1
        x[i], v[i], a[i] = x1, v1, applied
        if not live[i]:
            continue
        if limits & LIMIT_ACCELERATION:
            counts[i, 0] += 1
        if limits & LIMIT_JERK:
            counts[i, 1] += 1
        if limits & LIMIT_VELOCITY:
            counts[i, 2] += 1
        if limits & LIMIT_STROKE:
            counts[i, 3] += 1
    return escaped


# --- small dense LU (partial pivoting, LAPACK getrf's row interchanges) -----------------------

@njit(**_JIT)
def lu_factor(a, piv):
    """In place: ``a`` (n x n) becomes L (unit lower, below the diagonal) and U; ``piv[k]`` the
    row swapped with k at step k. A LAPACK call per run and step costs more than the 7 x 7
    elimination itself."""
    n = a.shape[0]
    for k in range(n):
        p = k
        big = abs(a[k, k])
        for i in range(k + 1, n):
            if abs(a[i, k]) > big:
                big = abs(a[i, k])
                p = i
        piv[k] = p
        if p != k:
            for j in range(n):
                t = a[k, j]
                a[k, j] = a[p, j]
                a[p, j] = t
        inv = 1.0 / a[k, k]
        for i in range(k + 1, n):
            a[i, k] *= inv
            f = a[i, k]
            for j in range(k + 1, n):
                a[i, j] -= f * a[k, j]


@njit(**_JIT)
def lu_solve(lu, piv, b, trans):
    """Solve A x = b (trans 0) or A^T x = b (trans 1) with the factors of :func:`lu_factor`;
    ``b`` is overwritten with x."""
    n = lu.shape[0]
    if trans == 0:
        for k in range(n):
            p = piv[k]
            if p != k:
                t = b[k]
                b[k] = b[p]
                b[p] = t
        for i in range(n):
            s = b[i]
            for j in range(i):
                s -= lu[i, j] * b[j]
            b[i] = s
        for i in range(n - 1, -1, -1):
            s = b[i]
            for j in range(i + 1, n):
                s -= lu[i, j] * b[j]
            b[i] = s / lu[i, i]
    else:
        for i in range(n):
            s = b[i]
            for j in range(i):
                s -= lu[j, i] * b[j]
            b[i] = s / lu[i, i]
        for i in range(n - 1, -1, -1):
            s = b[i]
            for j in range(i + 1, n):
                s -= lu[j, i] * b[j]
            b[i] = s
        for k in range(n - 1, -1, -1):
            p = piv[k]
            if p != k:
                t = b[k]
                b[k] = b[p]
                b[p] = t


# --- multimodal fluid (AB2) -------------------------------------------------------------------

@njit(**_JIT)
def _sparse_rows(ri, ci, val, x, out):
    """out[r, :] = sum over entries (r, c, v) of v x[c, :], entries ordered by r then c; the
    inner loop runs over the runs (contiguous)."""
    out[:] = 0.0
    nl = x.shape[1]
    for e in range(ri.shape[0]):
        r, c, v = ri[e], ci[e], val[e]
        for q in range(nl):
            out[r, q] += v * x[c, q]


@njit(**_JIT)
def _mm_core(y, idx, co, mlam, gN, damp, nm, ar, d):
    """``fluid_multimodal._core`` of the runs ``idx`` at their states ``y[idx]``: ``ar`` = A R,
    ``d`` (runs x 2 x 2nm) = [y' at a = 0; dy'/da]. ``co``: the coefficient products
    (``multimodal_coefficients``) as sparse entries over the products of distinct pairs."""
    mri, mci, mv, qri, qci, qv, nlin, nt = co
    nl = idx.shape[0]
    npair = nm * (nm + 1) // 2
    z = np.empty((nm + npair + 1, nl))
    y1 = np.empty((npair, nl))
    for q in range(nl):
        yp = y[idx[q]]
        e = 0
        for i in range(nm):
            z[i, q] = yp[i]
            for j in range(i, nm):
                z[nm + e, q] = yp[i] * yp[j]
                y1[e, q] = yp[nm + i] * yp[nm + j]
                e += 1
        z[nm + npair, q] = 1.0
    lin = np.empty((nlin, nl))
    t = np.empty((nt, nl))
    _sparse_rows(mri, mci, mv, z, lin)
    _sparse_rows(qri, qci, qv, y1, t)
    nn = nm * nm
    jm = np.empty((nm, nm))
    piv = np.empty(nm, dtype=np.int64)
    b = np.empty(nm)
    c = np.empty(nm)
    for q in range(nl):
        p = idx[q]
        yp = y[p]
        for i in range(nm):
            s = 0.0
            for j in range(nm):
                jm[i, j] = lin[i * nm + j, q]
                s += lin[nn + i * nm + j, q] * yp[nm + j]
            ar[p, i] = s
            qq = t[i, q]
            for j in range(nm):
                qq += yp[j] * t[nm + j * nm + i, q]
            b[i] = qq - gN[p, i] * yp[i]
            c[i] = mlam[i]
        lu_factor(jm, piv)
        dp = d[p]
        for i in range(nm):
            dp[0, i] = ar[p, i]
        lu_solve(jm, piv, dp[0, :nm], 0)
        lu_solve(jm, piv, b, 1)
        lu_solve(jm, piv, c, 1)
        for i in range(nm):
            dp[0, nm + i] = b[i] - damp[p, i] * yp[nm + i]
            dp[1, i] = 0.0
            dp[1, nm + i] = c[i]


@njit(**_JIT)
def _mm_momenta(y, d, LN, G01, m_liquid, depth, nm, mom):
    """Momenta (p_x, p_z, H_y, m x_C, m z_C) of one run into ``mom`` (5)."""
    px = 0.0
    pz = 0.0
    mx = 0.0
    mz = 0.0
    for i in range(nm):
        bd = d[0, i]
        be = y[i]
        px += bd * LN[0, i]
        pz += (be * bd) * LN[1, i]
        mx += be * LN[0, i]
        mz += (be * be) * LN[1, i]
    g0 = 0.0
    for i in range(nm):
        g0 += y[nm + i] * G01[i, 0]
    h = 0.0
    for j in range(nm):
        gj = 0.0
        for i in range(nm):
            gj += y[nm + i] * G01[i, 1 + j]
        h += gj * y[j]
    mom[0] = px
    mom[1] = pz
    mom[2] = g0 + h
    mom[3] = mx
    mom[4] = 0.5 * m_liquid * depth + 0.5 * mz


@njit(**_JIT)
def multimodal_init(y, co, mlam, gN, damp, LN, G01, m_liquid, depth, nm, ar, d, mom):
    """The derivative cache and momenta of every run at its state."""
    idx = np.arange(y.shape[0])
    _mm_core(y, idx, co, mlam, gN, damp, nm, ar, d)
    for p in range(y.shape[0]):
        _mm_momenta(y[p], d[p], LN, G01, m_liquid, depth, nm, mom[p])


@njit(**_JIT)
def multimodal_block(acc, live, runs, dt, y, d, d_prev, started, co, mlam, gN, damp, LN, G01,
                     m_liquid, depth, g, k_ref, nm, ar, mom, part, out):
    """Steps of ``fluid_multimodal`` (variable-step AB2 at a fixed step dt, the explicit
    midpoint as its starter) for the live runs, in place (state ``y``, derivative caches ``d``,
    ``d_prev``, momenta ``mom`` (runs x 5)); ``acc`` (steps x runs) the held accelerations.
    ``started``: AB2 has its previous derivative (runs). ``out`` (5 x steps x runs): Fx, Fz, My
    (step means from the momenta), the energy amplitude and that of the modes ``part`` (nm: 1
    for a mode the metric counts, else 0); ``runs``: the group's runs among all (the columns of
    ``acc``, ``live``, ``out``). Returns the index of a run whose state became non-finite,
    else -1."""
    m2 = 2 * nm
    mine = live[runs]
    idx = np.flatnonzero(mine)
    first = np.flatnonzero(mine & ~started)
    ym = np.empty_like(y)
    dm = np.empty_like(d)
    arm = np.empty_like(ar)
    mom_prev = np.empty(5)
    inv = 1.0 / dt
    for k in range(acc.shape[0]):
        if k == 0 and first.shape[0] > 0:   # the starter step: midpoint (one more evaluation)
            for p in first:
                a = acc[k, runs[p]]
                for i in range(m2):
                    ym[p, i] = y[p, i] + (0.5 * dt) * (d[p, 0, i] + a * d[p, 1, i])
            _mm_core(ym, first, co, mlam, gN, damp, nm, arm, dm)
        for p in idx:
            a = acc[k, runs[p]]
            yp, dp, dq = y[p], d[p], d_prev[p]
            if started[p]:
                # h0 = dt: c = 1/2, w = 3 dt / 2
                c = 0.5 * dt / dt
                w = dt * (1.0 + c)
                for i in range(m2):
                    yp[i] = (yp[i] + (w * dp[0, i] + (a * w) * dp[1, i])
                             - ((dt * c) * dq[0, i] + (a * (dt * c)) * dq[1, i]))
            else:
                for i in range(m2):
                    yp[i] = yp[i] + dt * (dm[p, 0, i] + a * dm[p, 1, i])
                started[p] = True
            dq[:] = dp
            for i in range(m2):
                if not math.isfinite(yp[i]):
                    return p
        _mm_core(y, idx, co, mlam, gN, damp, nm, ar, d)
        for p in idx:
            rp = runs[p]
            yp = y[p]
            mom_prev[:] = mom[p]
            _mm_momenta(yp, d[p], LN, G01, m_liquid, depth, nm, mom[p])
            mo = mom[p]
            a = acc[k, runs[p]]
            out[0, k, rp] = -m_liquid * a - (mo[0] - mom_prev[0]) * inv
            out[1, k, rp] = -m_liquid * g - (mo[1] - mom_prev[1]) * inv
            out[2, k, rp] = (0.5 * (g * (mom_prev[3] + mo[3]) - a * (mom_prev[4] + mo[4]))
                            - (mo[2] - mom_prev[2]) * inv)
            e = 0.0
            e_part = 0.0
            for i in range(nm):
                e_i = yp[nm + i] * ar[p, i] + gN[p, i] * (yp[i] * yp[i])
                e += e_i
                e_part += part[i] * e_i
            out[3, k, rp] = math.sqrt(max(e / k_ref[p], 0.0))
            out[4, k, rp] = math.sqrt(max(e_part / k_ref[p], 0.0))
    return -1


# --- linear modes (exact ZOH) and pendulum (RK4) ----------------------------------------------

@njit(**_JIT)
def linear_block(acc, live, runs, phi, par, m_rigid, h_rigid, m_liquid, g, k1, dd, vv, n_part,
                 out):
    """Steps of ``fluid.LinearModes`` (per mode the exact ZOH ``phi`` = a00 a01 b0 a10 a11 b1,
    ``par`` = mass k c height; runs x modes x .) for the live runs, state ``dd``, ``vv`` (runs x
    modes) in place. ``out`` as :func:`multimodal_block`, the partial amplitude that of the
    first ``n_part`` modes; ``runs``: the group's runs among all (the columns of ``acc``,
    ``live``, ``out``)."""
    nmod = dd.shape[1]
    for p in range(dd.shape[0]):
        rp = runs[p]
        if not live[rp]:
            continue
        for k in range(acc.shape[0]):
            a = acc[k, rp]
            for i in range(nmod):
                f = phi[p, i]
                d, v = dd[p, i], vv[p, i]
                dd[p, i] = f[0] * d + f[1] * v + f[2] * a
                vv[p, i] = f[3] * d + f[4] * v + f[5] * a
            fx = -m_rigid[p] * a
            my = -m_rigid[p] * h_rigid[p] * a
            e = 0.0
            e_part = 0.0
            for i in range(nmod):
                mass, kk, c, height = par[p, i, 0], par[p, i, 1], par[p, i, 2], par[p, i, 3]
                spring = kk * dd[p, i] + c * vv[p, i]
                fx = fx + spring
                my = my + (height * spring + g[p] * mass * dd[p, i])
                e_i = mass * vv[p, i] ** 2 + kk * dd[p, i] ** 2
                e = e + e_i
                if i < n_part:
                    e_part = e_part + e_i
            out[0, k, rp] = fx
            out[1, k, rp] = -m_liquid[p] * g[p]
            out[2, k, rp] = my
            out[3, k, rp] = math.sqrt(e / k1[p])
            out[4, k, rp] = math.sqrt(e_part / k1[p])


@njit(**_JIT)
def _tdd(th, om, acc, gv, length, damping):
    return -(gv * math.sin(th) + acc * math.cos(th)) / length - damping * om


@njit(**_JIT)
def pendulum_block(acc, live, runs, h, par, theta, omega, out):
    """RK4 steps of ``fluid.Pendulum`` for the live runs, state ``theta``, ``omega`` in place;
    ``par`` (runs x 8) = g, m, length, height, damping, m_rigid, h_rigid, k1. ``out``, ``runs``
    as :func:`linear_block`."""
    for p in range(theta.shape[0]):
        rp = runs[p]
        if not live[rp]:
            continue
        gv, mass, ln, height, damping = par[p, 0], par[p, 1], par[p, 2], par[p, 3], par[p, 4]
        m_rigid, h_rigid, k1 = par[p, 5], par[p, 6], par[p, 7]
        for k in range(acc.shape[0]):
            a = acc[k, rp]
            th, om = theta[p], omega[p]
            k1t, k1w = om, _tdd(th, om, a, gv, ln, damping)
            k2t = om + 0.5 * h * k1w
            k2w = _tdd(th + 0.5 * h * k1t, om + 0.5 * h * k1w, a, gv, ln, damping)
            k3t = om + 0.5 * h * k2w
            k3w = _tdd(th + 0.5 * h * k2t, om + 0.5 * h * k2w, a, gv, ln, damping)
            k4t = om + h * k3w
            k4w = _tdd(th + h * k3t, om + h * k3w, a, gv, ln, damping)
            th = th + h / 6.0 * (k1t + 2 * k2t + 2 * k3t + k4t)
            om = om + h / 6.0 * (k1w + 2 * k2w + 2 * k3w + k4w)
            theta[p], omega[p] = th, om
            s, c = math.sin(th), math.cos(th)
            al = _tdd(th, om, a, gv, ln, damping)
            x = ln * s
            z = height + ln * (1.0 - c)
            ax = a + ln * (al * c - om * om * s)
            az = ln * (al * s + om * om * c)
            fx_s = -mass * ax
            fz_s = -mass * (gv + az)
            out[0, k, rp] = -m_rigid * a + fx_s
            out[1, k, rp] = -m_rigid * gv + fz_s
            out[2, k, rp] = -m_rigid * h_rigid * a + (z * fx_s - x * fz_s)
            e = 0.5 * mass * (ln * om) ** 2 + mass * gv * ln * (1.0 - c)
            out[3, k, rp] = math.sqrt(2.0 * e / k1)
            out[4, k, rp] = out[3, k, rp]


@njit(**_JIT)
def violations(x, v, a, stroke, vmax, dt, d, a_lim, max_steps, out):
    """``CommandShaper.violation`` of every state (x, v, a) into ``out``."""
    for i in range(x.shape[0]):
        out[i] = _violation(x[i], v[i], a[i], stroke, vmax, dt, d, a_lim, max_steps)


# --- drive and rig ----------------------------------------------------------------------------

@njit(**_JIT)
def drive_block(step0, dt, live, phi, w, lim, delay, sp_time, spx, spv, spa, count, active, t0,
                sp, ref, state, xs, acs):
    """Steps ``step0 .. step0 + steps - 1`` of ``slosh_sim.drive.HexapodDrive`` for the live
    runs (``xs``, ``acs``: steps x runs, the position and acceleration after each step).
    Setpoints: ring ``sp_time`` (arrival, common), ``spx/spv/spa`` (ring x runs), ``count``
    received; per run ``active`` index, its start ``t0`` and values ``sp`` (runs x 3), the
    reference filter ``ref`` and the state ``state`` (runs x 3: x, v, a), all in place.
    ``phi`` = p00 p03 p04 p05 p11 p14 p15 p22 p25 (the filter's transition), ``lim`` = stroke,
    velocity, acceleration."""
    ring = sp_time.shape[0]
    stroke, vlim, alim = lim[0], lim[1], lim[2]
    for i in range(state.shape[0]):
        if not live[i]:
            continue
        x, v = state[i, 0], state[i, 1]
        for k in range(xs.shape[0]):
            t = (step0 + k) * dt
            nxt = active[i] + 1
            if nxt < count:
                j = nxt % ring
                eff = sp_time[j] + delay[i]
                if eff <= t + 1e-9:
                    active[i] = nxt
                    t0[i] = eff
                    sp[i, 0], sp[i, 1], sp[i, 2] = spx[j, i], spv[j, i], spa[j, i]
            s = t - t0[i] if t > t0[i] else 0.0
            xa, va, aa = sp[i, 0], sp[i, 1], sp[i, 2]
            x_in = xa + va * s + 0.5 * aa * s * s
            v_in = va + aa * s
            a_in = aa
            x_f, v_f, a_f = ref[i, 0], ref[i, 1], ref[i, 2]
            r0 = phi[0] * x_f + phi[1] * x_in + phi[2] * v_in + phi[3] * a_in
            r1 = phi[4] * v_f + phi[5] * v_in + phi[6] * a_in
            r2 = phi[7] * a_f + phi[8] * a_in
            ref[i, 0], ref[i, 1], ref[i, 2] = r0, r1, r2
            a_ff = (r1 - v_f) / dt
            error = x_f - x
            v_corr = min(0.5 * w * abs(error), math.sqrt(alim * abs(error)))
            a = a_ff + 2.0 * w * (v_f + math.copysign(v_corr, error) - v)
            # the drive's limits (HexapodDrive._move)
            if abs(a) > alim:
                a = math.copysign(alim, a)
            v_new = v + a * dt
            if abs(v_new) > vlim:
                av = (math.copysign(vlim, v_new) - v) / dt
                a = max(-alim, min(alim, av))
                v_new = v + a * dt
            direction = math.copysign(1.0, v_new)
            remaining = stroke - direction * (x + v * dt + 0.5 * a * dt * dt)
            if (v_new != 0.0 and v_new * v_new / (2.0 * alim) >= remaining
                    and direction * a > -alim):
                a = -direction * alim
                v_new = v + a * dt
            x_new = x + v * dt + 0.5 * a * dt * dt
            if abs(x_new) > stroke:
                x_new = math.copysign(stroke, x_new)
                a = (0.0 - v) / dt
                v_new = 0.0
            x, v = x_new, v_new
            xs[k, i] = x
            acs[k, i] = a
        state[i, 0], state[i, 1], state[i, 2] = x, v, acs[xs.shape[0] - 1, i]


@njit(**_JIT)
def rig_block(step0, live, xs, acs, fl, m_struct, g, h_struct, h_bottom, cx3, off_x, noise,
              partial, engaged, threshold, max_steps, tare_n, st, ist, done, cell_sum,
              amp_last, hm_last, timed_out):
    """The rig side of steps ``step0 + 1 .. step0 + steps`` for the live runs: loads at the cells
    (the Fx channel of the calibrated wrench: ``cx3`` = its gains on Fx, Fz, My, ``off_x`` the
    offsets, ``noise`` (steps x runs, or 0 x runs) its noise), their block sum ``cell_sum``, the
    force tare, and the run's figures: ``st`` (runs x 8 float: max stroke, peak acceleration,
    amplitude above 10 %, the amplitude after it, final amplitude, the final amplitude of the
    modes the metric leaves out, tare sum, tare value), ``ist`` (runs x 2 int: last step above
    10 %, final step). ``fl`` (5 x steps x runs): the fluid's loads and amplitudes
    (:func:`linear_block`); ``partial``: the metric is the partial amplitude (``fl[4]``), not
    the energy one. A run that
    times out before the last step is done; ``timed_out`` flags those at the last step."""
    steps = xs.shape[0]
    noisy = noise.shape[0] > 0
    for i in range(live.shape[0]):
        if not live[i]:
            continue
        acc_sum = 0.0
        for k in range(steps):
            step = step0 + k + 1
            acc = acs[k, i]
            fx_l, fz_l, my_l = fl[0, k, i], fl[1, k, i], fl[2, k, i]
            fx = m_struct[i] * acc - fx_l
            fz = m_struct[i] * g[i] - fz_l
            my = m_struct[i] * h_struct * acc - (my_l + h_bottom * fx_l)
            cx = cx3[0] * fx + cx3[1] * fz + cx3[2] * my + off_x[i]
            if noisy:
                cx = cx + noise[k, i]
            if partial:
                amp_all, amp = fl[3, k, i], fl[4, k, i]
                hm = math.sqrt(max(amp_all * amp_all - amp * amp, 0.0))
            else:
                amp = fl[3, k, i]
                hm = math.nan
            st[i, 0] = max(st[i, 0], abs(xs[k, i]))
            st[i, 1] = max(st[i, 1], abs(acc))
            if engaged[i]:
                if amp >= threshold[i]:
                    ist[i, 0] = step
                    st[i, 2] = amp
                elif ist[i, 0] == step - 1:
                    st[i, 3] = amp
            st[i, 4] = amp
            if partial:
                st[i, 5] = hm
            ist[i, 1] = step
            if step <= tare_n:
                st[i, 6] = st[i, 6] + cx
                if step == tare_n:
                    st[i, 7] = st[i, 6] / tare_n
            acc_sum = cx if k == 0 else acc_sum + cx
            amp_last[i] = amp
            hm_last[i] = hm
            if step >= max_steps[i]:
                if k < steps - 1:
                    done[i] = True
                    break
                timed_out[i] = True
        cell_sum[i] = acc_sum


# --- one control period: estimator, engage logic, controller, bridge ---------------------------

@njit(**_JIT)
def control_period(fp, ip, live, force_x, amp, hm, stroke_cmd, exc_scale, arm_time,
                   est_ad, est_bd, est_lag, est_c, hist, x_est,
                   logic_c, fbuf, flags, ftimes, sched_buf,
                   ctl_a, ctl_b, ctl_c, c_pinv, xk, ramp_phase, split,
                   shaper_x, shaper_v, shaper_a, shaper_par, max_brake_steps, counts,
                   st, ist, violations, stroke_out):
    """One control period of every run after its block of rig steps, in the graph's order:
    the estimator (its ZOH pieces over the applied-acceleration history ``hist``, runs x
    history, newest last), the engage logic (arm, then immediately or at the next force
    maximum: ``logic_c`` = value, slope and curvature weights over the window ``fbuf``), the
    controller (amplitude schedule, cold start or tracking with its ramp and the split engage's
    second ramp: ``split`` runs x 2, samples since the engage and its phase; output limit), the
    bridge (controller + stroke loop + excitation through the command shaper) and the stroke
    loop's next command (``stroke_out``, when due). ``fp`` / ``ip``: the period's scalars (see
    ``batch_vector.simulate_many``); ``flags`` (runs x 5: armed, logic armed, rising, engaged,
    fired now), ``ftimes`` (runs x 6: armed time, previous sign, engage time, amplitude at
    engage, its higher-mode part, end time). Returns 1 if a shaper state left the envelope."""
    t, m_r, dt_logic, timeout, min_force, rise_thr = fp[0], fp[1], fp[2], fp[3], fp[4], fp[5]
    sched_f, dd, dt_ctl, ramp_s, out_limit, exc = fp[6], fp[7], fp[8], fp[9], fp[10], fp[11]
    sw, sz, slim, centre, control_s = fp[12], fp[13], fp[14], fp[15], fp[16]
    lim_x, lim_v, lim_a = fp[17], fp[18], fp[19]
    immediate, window_full, sched_i, track, stroke_due, step = ip[0], ip[1], ip[2], ip[3], \
        ip[4], ip[5]
    split_steps = ip[6]
    n = live.shape[0]
    nk = xk.shape[1]
    ne = x_est.shape[1]
    hl = hist.shape[1]
    win = fbuf.shape[1]
    sw_len = sched_buf.shape[1]
    xe_new = np.empty(ne)
    xk_new = np.empty(nk)
    requested = np.empty(n)
    for i in range(n):
        # --- estimator ---
        for j in range(hl - 1):
            hist[i, j] = hist[i, j + 1]
        hist[i, hl - 1] = shaper_a[i]
        for pc in range(est_ad.shape[0]):
            u = hist[i, hl - 1 - est_lag[pc]]
            for r in range(ne):
                s = 0.0
                for c in range(ne):
                    s += est_ad[pc, r, c] * x_est[i, c]
                xe_new[r] = s + est_bd[pc, r] * u
            for r in range(ne):
                x_est[i, r] = xe_new[r]
        a_model = 0.0
        for r in range(ne):
            a_model += est_c[r] * x_est[i, r]
        slosh = m_r * a_model - force_x[i]
        # --- engage logic ---
        if not flags[i, 0] and t >= arm_time[i] and live[i]:
            flags[i, 0] = True
            flags[i, 1] = True
            ftimes[i, 0] = 0.0
            flags[i, 2] = False
        for j in range(win - 1):
            fbuf[i, j] = fbuf[i, j + 1]
        fbuf[i, win - 1] = slosh
        fire = False
        if flags[i, 1] and live[i]:
            if immediate:
                fire = True
            else:
                ftimes[i, 0] = ftimes[i, 0] + dt_logic
                tout = timeout > 0 and ftimes[i, 0] >= timeout - 1e-12
                fire = tout
                if window_full and not tout:
                    value = 0.0
                    slope = 0.0
                    curv = 0.0
                    for j in range(win):
                        value += fbuf[i, j] * logic_c[0, j]
                        slope += fbuf[i, j] * logic_c[1, j]
                        curv += fbuf[i, j] * logic_c[2, j]
                    sign = math.copysign(1.0, value) if value != 0 else 0.0
                    if sign != ftimes[i, 1]:
                        flags[i, 2] = False
                    ftimes[i, 1] = sign
                    rate = sign * slope
                    cvv = sign * curv
                    big = abs(value) >= min_force
                    to_vertex = rate / -cvv if cvv < 0 else math.inf
                    hit = flags[i, 2] and big and (rate <= 0.0 or to_vertex <= 0.5 * dt_logic)
                    fire = fire or hit
                    if not hit and rate > rise_thr and big:
                        flags[i, 2] = True
            if fire:
                flags[i, 1] = False
        flags[i, 4] = fire
        if fire:
            flags[i, 3] = True
            ftimes[i, 2] = t
            ftimes[i, 3] = amp[i]
            ftimes[i, 4] = hm[i]
            ist[i, 0] = step
            st[i, 2] = amp[i]
            ftimes[i, 5] = t + control_s
        engaged = flags[i, 3]
        # --- controller (cold start: x = pinv(C) (0 - D u) with the first input) ---
        if math.isfinite(sched_f):
            sched_buf[i, sched_i] = abs(slosh)
            peak = sched_buf[i, 0]
            for j in range(1, sw_len):
                peak = max(peak, sched_buf[i, j])
            slosh = slosh * (min(1.0, sched_f / peak) if peak > 0 else 1.0)
        if nk > 0 and not track and fire:
            for r in range(nk):
                xk[i, r] = c_pinv[r] * (0.0 - dd * slosh)
        y = 0.0
        for r in range(nk):
            y += xk[i, r] * ctl_c[r]
        y = y + dd * slosh if nk > 0 else dd * slosh
        if ramp_s > 0.0:                # gain ramp: a tracking start, or a cold one with a ramp
            ramp_phase[i] = min(1.0, ramp_phase[i] + dt_ctl / ramp_s) if engaged else 0.0
            gain = 0.5 - 0.5 * math.cos(math.pi * ramp_phase[i])
            if split_steps > 0:         # half at once, half D later (linear_controller)
                if engaged:
                    split[i, 0] += 1.0
                    if split[i, 0] > split_steps:
                        split[i, 1] = min(1.0, split[i, 1] + dt_ctl / ramp_s)
                else:
                    split[i, 0] = 0.0
                    split[i, 1] = 0.0
                gain = gain * (0.5 + 0.5 * (0.5 - 0.5 * math.cos(math.pi * split[i, 1])))
            y = y * gain
        out = y if engaged else 0.0
        if abs(out) > out_limit:
            out = math.copysign(out_limit, out)
        if nk > 0 and (engaged or track):
            for r in range(nk):
                s = 0.0
                for c in range(nk):
                    s += xk[i, c] * ctl_a[r, c]
                xk_new[r] = s + slosh * ctl_b[r]
            for r in range(nk):
                xk[i, r] = xk_new[r]
        # --- bridge: the sum of the sources ---
        req = 0.0 + out + stroke_cmd[i]
        if not math.isnan(exc):
            req = req + exc_scale[i] * exc
        requested[i] = req
    escaped = shaper_step(shaper_x, shaper_v, shaper_a, requested, shaper_par, max_brake_steps,
                          live, counts)
    for i in range(n):
        xo, vo, ao = shaper_x[i], shaper_v[i], shaper_a[i]
        if stroke_due:
            cmd = -(sw * sw * (xo - centre) + 2.0 * sz * sw * vo)
            stroke_out[i] = max(-slim, min(slim, cmd))
        if live[i] and (abs(xo) > lim_x * (1 + 1e-9) or abs(vo) > lim_v * (1 + 1e-9)
                        or abs(ao) > lim_a * (1 + 1e-9)):
            violations[i] += 1
    return escaped
