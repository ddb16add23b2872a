"""Vectorised closed-loop batch simulation: many plants at once, numpy arrays over the plants.

The same closed loop as ``slosh_sim.batch.simulate`` (rig 1 kHz -> load cells -> block average
and 6x6 wrench -> estimator -> engage logic -> controller file's discretisation -> command
bridge (sum of sources, NL block, stroke-safe envelope) -> after the loop latency the rig drive
-> tank + fluid; the stroke loop answers every applied setpoint), with every core's arithmetic
written over a vector of runs instead of one run. Each run has its own plant (k, m_r, modes,
drive delay), noise seed, initial slosh, arm instant and end; the design side (estimator,
stroke loop, controller) is the same for all. ``simulate_many`` returns one
``batch.RunResult`` per run, equal to ``batch.simulate`` on that run up to round-off.

Fluids: ``linear`` and ``two_mode`` (exact ZOH per mode, per plant coefficients as
``fluid.LinearModes``), ``pendulum`` (RK4) and ``multimodal`` in a cylinder (AB2 on batched
solves, per run restoring term and damping) are vectorised; any other registered model is
stepped per run (one scalar model each, in a loop; the rest of the loop stays vectorised).

Scope (checked, else ValueError): the controller runs with the batch's node defaults (no engage
ramp, cold start, a state that can cancel the feed-through); inputs are always valid (the batch
has no faults); setpoints arrive every control period, so the drive's watchdog never acts.

A run may also play an excitation as the graph's sequencer does (``Schedule.excitation``: the
profile's value at the sequencer's ticks, held by the bridge as its excitation source) and
engage immediately instead of at a force maximum (``Schedule.engage_mode``).
"""
from dataclasses import dataclass, replace
from collections import deque
import math
import time as _time

import numpy as np
from scipy.linalg import expm

from hexapod_driver.command_shaper import (LIMIT_ACCELERATION, LIMIT_JERK, LIMIT_STROKE,
                                           LIMIT_VELOCITY, ShaperParameters, _POSITION_MARGIN,
                                           _REST_VELOCITY, CommandShaper)
from hexapod_driver.load_cell_pipeline import block_size_for
from hexapod_driver.load_cells import LoadCellGeometry, default_geometry
from slosh_controller.engage_logic import EngageLogic, MODE_AT_MAXIMUM, MODE_IMMEDIATE
from slosh_controller.estimator import SloshEstimator
from slosh_controller.linear_controller import LinearController, stroke_scale
from slosh_controller.stroke_loop import StrokeLoop
from slosh_model.metrics import interpolated_crossing
from slosh_sim.batch import _STAMP_TOLERANCE, LoopConfig, RunResult
from slosh_sim.drive import HexapodDrive
from slosh_sim.fluid import LinearModes, Pendulum, make_fluid_model
from slosh_sim.rig import RigConfig

__all__ = ['Schedule', 'ExcitationSource', 'simulate_many', 'VECTOR_FLUIDS']

VECTOR_FLUIDS = ('linear', 'two_mode', 'pendulum', 'multimodal')   # others: per plant
_EPS_T = 1e-9


class ExcitationSource:
    """The sequencer's excitation command on the rig clock: ticks at ``start + k / rate_hz``;
    a tick at elapsed time e sends ``excitation.acceleration(e)`` while e < duration, the first
    tick after it 0.0. ``__call__(t)`` gives the bridge's latest (command, tick time) at t, or
    None before the first tick."""

    def __init__(self, excitation, start=0.0, rate_hz=100.0):
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f'excitation rate must be positive, got {rate_hz!r}')
        self.excitation = excitation
        self.start = float(start)
        self.rate_hz = float(rate_hz)

    def tick(self, t):
        """Index of the newest tick at time t (-1 before the first)."""
        return math.floor((t - self.start) * self.rate_hz + 1e-9)

    def __call__(self, t):
        k = self.tick(t)
        if k < 0:
            return None
        elapsed = k / self.rate_hz
        ex = self.excitation
        value = ex.acceleration(elapsed) if elapsed < ex.duration else 0.0
        return value, self.start + elapsed

    @property
    def end(self):
        """Rig time of the tick that ends the excitation (the free motion starts)."""
        return self.start + math.ceil(self.excitation.duration * self.rate_hz - 1e-9) / self.rate_hz


@dataclass(frozen=True)
class Schedule:
    """What a run does, on the rig clock. Scalars apply to every run, sequences give one value
    per run. Default: ``batch.simulate``'s run (initial slosh, armed at ``settle_s``, engage at
    the next force maximum)."""
    initial_amplitude: object = None    # m, first-mode slosh at start (None: the loop's)
    arm_time: object = None             # s, engage logic armed (None: loop.settle_s)
    engage_mode: str = MODE_AT_MAXIMUM  # or MODE_IMMEDIATE
    excitation: object = None           # ExcitationSource or None
    excitation_scale: object = None     # factor on the excitation's command per run (None: 1)
    tare_samples: int = 0               # force-sensor tare over the first samples (0: none)


def _per_run(value, n, default, name='value'):
    if value is None:
        value = default
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f'{name}: need numbers, got {value!r:.80}') from None
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ValueError(f'{name}: need one value per run ({n}), got shape {arr.shape}')
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        raise ValueError(f'{name}: not finite for {bad.size} of {n} runs (run {bad[0]}: '
                         f'{arr[bad[0]]!r})')
    return arr


# --- fluids -----------------------------------------------------------------------------------

class _LinearVec:
    def __init__(self, plants, n_modes, dt, amp):
        models = [LinearModes(p, n_modes) for p in plants]
        self.k1 = np.array([p.k for p in plants])
        # per mode: (P,) arrays of the ZOH coefficients (the matrices of
        # LinearModes._discretisation, one batched expm) and the force parameters
        self.phi = []
        for i in range(n_modes):
            aug = np.zeros((len(plants), 3, 3))
            for j, m in enumerate(models):
                md = m.modes[i]
                aug[j] = np.array([[0.0, 1.0, 0.0], [-md.k / md.mass, -md.c / md.mass, -1.0],
                                   [0.0, 0.0, 0.0]]) * dt
            self.phi.append(expm(aug)[:, :2, :].reshape(len(plants), 6).T.copy())
        self.par = [np.array([m._params[i] for m in models]).T for i in range(n_modes)]
        self.m_rigid = np.array([m.m_rigid for m in models])
        self.h_rigid = np.array([m.h_rigid for m in models])
        self.m_liquid = np.array([m.m_liquid for m in models])
        self.g = np.array([m.g for m in models])
        self.d = [np.zeros(len(plants)) for _ in range(n_modes)]
        self.v = [np.zeros(len(plants)) for _ in range(n_modes)]
        self.d[0] = amp.copy()
        self.a = np.zeros(len(plants))

    def step(self, acc):
        for i, (a00, a01, b0, a10, a11, b1) in enumerate(self.phi):
            d, v = self.d[i], self.v[i]
            self.d[i] = a00 * d + a01 * v + b0 * acc
            self.v[i] = a10 * d + a11 * v + b1 * acc
        self.a = acc

    def force(self):
        a = self.a
        fx = -self.m_rigid * a
        my = -self.m_rigid * self.h_rigid * a
        for i, (mass, k, c, height) in enumerate(self.par):
            spring = k * self.d[i] + c * self.v[i]
            fx = fx + spring
            my = my + (height * spring + self.g * mass * self.d[i])
        return fx, -self.m_liquid * self.g, my

    def amplitude(self):
        e = 0.0
        for i, (mass, k, _, _) in enumerate(self.par):
            e = e + (0.5 * mass * self.v[i] ** 2 + 0.5 * k * self.d[i] ** 2)
        return np.sqrt(2.0 * e / self.k1)

    def amplitude1(self):
        """The first mode's energy-equivalent amplitude alone."""
        mass, k, _, _ = self.par[0]
        return np.sqrt((mass * self.v[0] ** 2 + k * self.d[0] ** 2) / self.k1)


class _PendulumVec:
    def __init__(self, plants, amp):
        models = [Pendulum(p) for p in plants]
        for m, a in zip(models, amp):
            m.reset(displacement=float(a))
        if any(m.substeps != 1 for m in models):
            raise ValueError('vector pendulum: one RK4 step per rig step only')
        f = lambda name: np.array([getattr(m, name) for m in models])     # noqa: E731
        self.gv, self.mass, self.length = f('g'), f('m'), f('length')
        self.height, self.damping = f('height'), f('damping')
        self.m_rigid, self.h_rigid = f('m_rigid'), f('h_rigid')
        self.k1 = np.array([p.k for p in plants])
        self.theta, self.omega = f('theta'), f('omega')
        self.a = np.zeros(len(plants))

    def _tdd(self, th, om, acc):
        return -(self.gv * np.sin(th) + acc * np.cos(th)) / self.length - self.damping * om

    def step(self, acc, h):
        th, om = self.theta, self.omega
        f = self._tdd
        k1t, k1w = om, f(th, om, acc)
        k2t, k2w = om + 0.5 * h * k1w, f(th + 0.5 * h * k1t, om + 0.5 * h * k1w, acc)
        k3t, k3w = om + 0.5 * h * k2w, f(th + 0.5 * h * k2t, om + 0.5 * h * k2w, acc)
        k4t, k4w = om + h * k3w, f(th + h * k3t, om + h * k3w, acc)
        self.theta = th + h / 6.0 * (k1t + 2 * k2t + 2 * k3t + k4t)
        self.omega = om + h / 6.0 * (k1w + 2 * k2w + 2 * k3w + k4w)
        self.a = acc

    def force(self):
        th, om, a = self.theta, self.omega, self.a
        s, c = np.sin(th), np.cos(th)
        al = self._tdd(th, om, a)
        ln = self.length
        x = ln * s
        z = self.height + ln * (1.0 - c)
        ax = a + ln * (al * c - om * om * s)
        az = ln * (al * s + om * om * c)
        fx_s = -self.mass * ax
        fz_s = -self.mass * (self.gv + az)
        fx = -self.m_rigid * a + fx_s
        fz = -self.m_rigid * self.gv + fz_s
        my = -self.m_rigid * self.h_rigid * a + (z * fx_s - x * fz_s)
        return fx, fz, my

    def amplitude(self):
        ln = self.length
        e = (0.5 * self.mass * (ln * self.omega) ** 2
             + self.mass * self.gv * ln * (1.0 - np.cos(self.theta)))
        return np.sqrt(2.0 * e / self.k1)

    amplitude1 = amplitude      # one mode


class _MultimodalVec:
    """``fluid_multimodal`` (Adams-Bashforth 2, the default integrator) over a vector of runs:
    the coefficient matrices are the geometry's (one tank for all runs, one scalar model builds
    them); the restoring term (the plant's k through the wave gravity), the modal damping and
    the reference k are per run, scaled from that model's. The batched solves are numpy's."""

    def __init__(self, plants, amp):
        geo = {(p.tank.radius, p.tank.height, p.fill_height, p.rho, p.g) for p in plants}
        if len(geo) != 1:
            raise ValueError('vector multimodal: the runs need one tank geometry')
        ref = make_fluid_model('multimodal', plants[0])
        if ref.integrator != 'ab2':
            raise ValueError('vector multimodal: AB2 integrator only')
        # the plant's k enters as the wave gravity g_wave = g k / k_geometry (potential term
        # gN ~ g_wave, frequencies ~ sqrt(g_wave)); damping 2 zeta sqrt(omega_1 omega_i)
        ratio = np.array([p.k for p in plants]) / plants[0].k
        zr = np.array([p.zeta for p in plants]) / plants[0].zeta
        self.gN = ref._gN[None, :] * ratio[:, None]
        self.damp = ref._damp[None, :] * (zr * np.sqrt(ratio))[:, None]
        self.k_ref = np.array([p.k for p in plants])
        y0 = {}
        for a in set(float(x) for x in amp):
            ref.reset(displacement=a, velocity=0.0)
            y0[a] = ref.y.copy()
        self.y = np.array([y0[float(a)] for a in amp])
        self.nm, self.nj = ref._nm, ref._nj
        self.MT = np.ascontiguousarray(ref._M.T)
        qn = ref._Qn                    # rows: y1 (nm^2), then y1 (x) beta (index a nm + j)
        nm = ref._nm
        q2 = qn[nm * nm:].reshape(nm * nm, nm, nm)       # [a, j, k]
        self.Qcat = np.ascontiguousarray(np.hstack((qn[:nm * nm], q2.reshape(nm * nm, nm * nm))))
        self.mlam, self.LN, self.G01 = ref._mlam, ref._LN, ref._G01
        self.m_liquid, self.depth, self.g = ref.m_liquid, ref.depth, ref.g
        self.prev = None
        self.dt = None
        self.a = np.zeros(len(plants))
        self.cache = self._core(self.y)
        self.mom_prev = None
        self.mom = self._momenta()

    def _core(self, y):
        nm, nj = self.nm, self.nj
        n = len(y)
        beta, rr = y[:, :nm], y[:, nm:]
        z = np.empty((n, nm + nm * nm + 1))
        z[:, :nm] = beta
        z[:, nm:-1] = (beta[:, :, None] * beta[:, None, :]).reshape(n, nm * nm)
        z[:, -1] = 1.0
        lin = z @ self.MT
        jm = lin[:, :nj].reshape(n, nm, nm)
        am = lin[:, nj:].reshape(n, nm, nm)
        # [y1, y1 (x) beta] @ Qn as y1 @ [Q1 | Q2] and a contraction with beta (no y1 (x) beta)
        y1 = (rr[:, :, None] * rr[:, None, :]).reshape(n, nm * nm)
        t = y1 @ self.Qcat
        quad = t[:, :nm] + (beta[:, None, :] @ t[:, nm:].reshape(n, nm, nm))[:, 0]
        ar = np.einsum('pij,pj->pi', am, rr)
        d = np.zeros((n, 2, 2 * nm))
        d[:, 0, :nm] = np.linalg.solve(jm, ar[:, :, None])[:, :, 0]
        rhs = np.stack((quad - self.gN * beta, np.broadcast_to(self.mlam, (n, nm))), axis=2)
        sol = np.linalg.solve(jm.transpose(0, 2, 1), rhs)
        d[:, 0, nm:] = sol[:, :, 0] - self.damp * rr
        d[:, 1, nm:] = sol[:, :, 1]
        return ar, d

    def _momenta(self):
        nm = self.nm
        beta, rr = self.y[:, :nm], self.y[:, nm:]
        bdot = self.cache[1][:, 0, :nm]
        lam, rho_n = self.LN
        g = rr @ self.G01
        return (bdot @ lam, (beta * bdot) @ rho_n, g[:, 0] + np.sum(g[:, 1:] * beta, axis=1),
                beta @ lam, 0.5 * self.m_liquid * self.depth + 0.5 * ((beta * beta) @ rho_n))

    def step(self, acc, dt):
        y0 = self.y
        d = self.cache[1]
        a = acc[:, None]
        if self.prev is not None:
            d_prev, h0 = self.prev
            c = 0.5 * dt / h0
            w = dt * (1.0 + c)
            self.prev = (d, dt)
            self.y = (y0 + (w * d[:, 0] + (a * w) * d[:, 1])
                      - ((dt * c) * d_prev[:, 0] + (a * (dt * c)) * d_prev[:, 1]))
        else:
            self.prev = (d, dt)
            dm = self._core(y0 + (0.5 * dt) * (d[:, 0] + a * d[:, 1]))[1]
            self.y = y0 + dt * (dm[:, 0] + a * dm[:, 1])
        if not np.isfinite(self.y).all():
            raise ValueError('multimodal state became non-finite (amplitude far outside the '
                             'model range)')
        self.a = acc
        self.dt = dt
        self.cache = self._core(self.y)
        self.mom_prev = self.mom
        self.mom = self._momenta()

    def force(self):
        p0, pz0, h0, mx0, mz0 = self.mom_prev
        p1, pz1, h1, mx1, mz1 = self.mom
        inv = 1.0 / self.dt
        a, m = self.a, self.m_liquid
        return (-m * a - (p1 - p0) * inv, -m * self.g - (pz1 - pz0) * inv,
                0.5 * (self.g * (mx0 + mx1) - a * (mz0 + mz1)) - (h1 - h0) * inv)

    def amplitude(self):
        nm = self.nm
        beta = self.y[:, :nm]
        e = 0.5 * (np.sum(self.y[:, nm:] * self.cache[0], axis=1)
                   + np.sum(self.gN * (beta * beta), axis=1))
        return np.sqrt(np.maximum(2.0 * e / self.k_ref, 0.0))

    def amplitude1(self):
        """The first (lowest) mode's share of the energy: its kinetic term with the coupled
        mass row and its potential term (the cross terms of the kinetic energy are small at
        slosh amplitudes)."""
        e = 0.5 * (self.y[:, self.nm] * self.cache[0][:, 0] + self.gN[:, 0] * self.y[:, 0] ** 2)
        return np.sqrt(np.maximum(2.0 * e / self.k_ref, 0.0))


class _PerPlant:
    """Fallback: one scalar fluid model per run, stepped in a loop."""

    def __init__(self, name, plants, amp):
        self.models = [make_fluid_model(name, p) for p in plants]
        for m, a in zip(self.models, amp):
            m.reset(displacement=float(a), velocity=0.0)

    def step(self, acc, dt):
        for m, a in zip(self.models, acc.tolist()):
            m.step(dt, a)

    def force(self):
        f = np.array([m.force() for m in self.models])
        return f[:, 0], f[:, 1], f[:, 2]

    def amplitude(self):
        return np.array([m.truth().amplitude for m in self.models])

    amplitude1 = amplitude      # no per-mode split in the scalar interface


def _make_fluid(name, plants, dt, amp):
    """The vector model of fluid ``name`` for these runs; ``step(acc)`` advances dt."""
    if name in ('linear', 'two_mode'):
        return _LinearVec(plants, 1 if name == 'linear' else 2, dt, amp)
    if name == 'pendulum':
        f = _PendulumVec(plants, amp)
    elif name == 'multimodal' and all(p.tank.kind == 'cylinder' for p in plants):
        f = _MultimodalVec(plants, amp)
    else:
        f = _PerPlant(name, plants, amp)
    step = f.step
    f.step = lambda acc: step(acc, dt)
    return f


class _Grouped:
    """Runs with different fluid models: each group's vector model on its runs, the outputs
    scattered back into arrays over all runs."""

    def __init__(self, groups, n):
        self.groups = groups
        self.n = n

    def step(self, acc):
        for idx, f in self.groups.values():
            f.step(acc[idx])

    def force(self):
        out = [np.empty(self.n) for _ in range(3)]
        for idx, f in self.groups.values():
            for o, v in zip(out, f.force()):
                o[idx] = v
        return tuple(out)

    def amplitude(self):
        out = np.empty(self.n)
        for idx, f in self.groups.values():
            out[idx] = f.amplitude()
        return out

    def amplitude1(self):
        out = np.empty(self.n)
        for idx, f in self.groups.values():
            out[idx] = f.amplitude1()
        return out


# --- bridge -----------------------------------------------------------------------------------

def _step_violation(x, v, a, x1, v1, stroke, vmax):
    bad = np.where(np.abs(v1) > vmax, LIMIT_VELOCITY, 0)
    bad = np.where((bad == 0) & (np.abs(x1) > stroke), LIMIT_STROKE, bad)
    cross = (a != 0.0) & (((v > 0.0) & (v1 < 0.0)) | ((v < 0.0) & (v1 > 0.0)))
    if (cross & (bad == 0)).any():
        with np.errstate(divide='ignore', invalid='ignore'):
            ext = np.abs(x - v * v / (2.0 * a)) > stroke
        bad = np.where((bad == 0) & cross & ext, LIMIT_STROKE, bad)
    return bad


class _ShaperVec:
    """``CommandShaper`` in MODE_RUN over a vector of runs (the batch never stops the bridge)."""

    def __init__(self, params, n):
        self.p = params
        ref = CommandShaper(params)
        self.max_brake_steps = ref._max_brake_steps
        self.chunk = 16                  # braking steps evaluated at once
        self.x = np.full(n, ref.x)
        self.v = np.zeros(n)
        self.a = np.zeros(n)
        self.limit_counts = {b: np.zeros(n, dtype=int) for b in
                             (LIMIT_ACCELERATION, LIMIT_JERK, LIMIT_VELOCITY, LIMIT_STROKE)}

    def brake(self, v, a_prev):
        p = self.p
        d, a_lim = p.max_delta, p.acceleration
        r = -v / p.dt
        q = np.abs(r) / d
        n = np.maximum(np.ceil((np.sqrt(8.0 * q + 1.0) - 1.0) / 2.0) - 1, 0.0)
        a_star = np.where(q > 0.0, np.copysign((np.abs(r) + d * n * (n + 1) / 2.0) / (n + 1), r),
                          0.0)
        low = np.maximum(-a_lim, a_prev - d)
        high = np.minimum(a_lim, a_prev + d)
        inv = low > high
        if inv.any():
            c = np.maximum(-a_lim, np.minimum(a_lim, a_prev))
            low = np.where(inv, c, low)
            high = np.where(inv, c, high)
        return np.minimum(np.maximum(a_star, low), high)

    def violation(self, x, v, a, margin=_POSITION_MARGIN):
        """``CommandShaper.violation`` for arrays of states. The braking law's clipped phase
        (a ramping at the jerk limit towards +-A, or held there) is evaluated for a chunk of
        steps at once: the accelerations of the ramp, the velocities and positions as running
        sums in the scalar's order of operations (so bit for bit its values), then every
        step's checks; the first event of each run (rest, deadbeat curve reached, a step out of
        the limits, the ramp turning, the step bound) ends its chunk."""
        p = self.p
        stroke = p.stroke - margin
        vmax, dt, d, a_lim = p.velocity, p.dt, p.max_delta, p.acceleration
        out = np.zeros(len(x), dtype=int)
        x1, v1 = x + v * dt + 0.5 * a * dt * dt, v + a * dt
        bad = _step_violation(x, v, a, x1, v1, stroke, vmax)
        out[:] = bad
        idx = np.flatnonzero(bad == 0)
        x, v, a = x1[idx], v1[idx], a[idx]
        it = np.zeros(idx.size, dtype=int)
        chunk = self.chunk
        with np.errstate(divide='ignore', invalid='ignore'):
            while idx.size:
                m = idx.size
                # direction of the ramp from the first state of the chunk
                r = -v / dt
                q = np.abs(r) / d
                nn = np.maximum(np.ceil((np.sqrt(8.0 * q + 1.0) - 1.0) / 2.0) - 1, 0.0)
                a_star = np.copysign((np.abs(r) + d * nn * (nn + 1) / 2.0) / (nn + 1), r)
                low = np.where(a - d > -a_lim, a - d, -a_lim)
                down = a_star < low
                # the chunk's accelerations a_0 .. a_K (ramp at -+D, held at -+A)
                u = np.empty((m, chunk + 1))
                u[:, 0] = a
                u[:, 1:] = np.where(down, -d, d)[:, None]
                np.cumsum(u, axis=1, out=u)
                aseq = u
                aseq[:, 1:] = np.where(down[:, None], np.where(u[:, 1:] > -a_lim, u[:, 1:], -a_lim),
                                       np.where(u[:, 1:] < a_lim, u[:, 1:], a_lim))
                vseq = np.empty((m, chunk + 1))
                vseq[:, 0] = v
                np.multiply(aseq[:, 1:], dt, out=vseq[:, 1:])
                np.cumsum(vseq, axis=1, out=vseq)
                # x_(k+1) = (x_k + v_k dt) + a_(k+1) dt^2 / 2, interleaved running sum
                xi = np.empty((m, 2 * chunk + 1))
                xi[:, 0] = x
                np.multiply(vseq[:, :-1], dt, out=xi[:, 1::2])
                xi[:, 2::2] = 0.5 * aseq[:, 1:] * dt * dt
                np.cumsum(xi, axis=1, out=xi)
                xseq = xi[:, ::2]
                # checks at the states 0 .. K-1 and of the steps k -> k+1
                vk, ak, xk = vseq[:, :-1], aseq[:, :-1], xseq[:, :-1]
                rest = (np.abs(vk) <= _REST_VELOCITY) & (np.abs(ak) <= d)
                r = -vk / dt
                q = np.abs(r) / d
                nn = np.maximum(np.ceil((np.sqrt(8.0 * q + 1.0) - 1.0) / 2.0) - 1, 0.0)
                a_star = np.copysign((np.abs(r) + d * nn * (nn + 1) / 2.0) / (nn + 1), r)
                low = np.where(ak - d > -a_lim, ak - d, -a_lim)
                high = np.where(ak + d < a_lim, ak + d, a_lim)
                dead = ~rest & (low <= a_star) & (a_star <= high)
                turn = ~rest & ~dead & ((a_star < low) != down[:, None])
                step_bad = _step_violation(xk, vk, aseq[:, 1:], xseq[:, 1:], vseq[:, 1:],
                                           stroke, vmax)
                spent = (it[:, None] + np.arange(chunk)[None, :]) >= self.max_brake_steps
                event = spent | rest | dead | turn | (step_bad != 0)
                first = np.argmax(event, axis=1)
                rows = np.arange(m)
                hit = event[rows, first]
                k = np.where(hit, first, chunk)
                xe, ve, ae = xseq[rows, k], vseq[rows, k], aseq[rows, k]
                fk = first
                e_spent, e_rest = spent[rows, fk], rest[rows, fk]
                e_dead, e_turn = dead[rows, fk], turn[rows, fk]
                m_ = np.abs(a_star[rows, fk])
                n_ = nn[rows, fk]
                travel = (n_ + 1) * ve * dt + np.copysign(
                    dt * dt * (m_ * (n_ + 1) ** 2 / 2.0 - d * n_ * (n_ + 1) * (2 * n_ + 1) / 12.0),
                    a_star[rows, fk])
                res = np.where(
                    e_spent, LIMIT_STROKE,
                    np.where(e_rest, np.where(np.abs(xe) + np.abs(ve) * dt <= stroke, 0,
                                              LIMIT_STROKE),
                             np.where(e_dead, np.where(np.abs(xe + travel) <= stroke, 0,
                                                       LIMIT_STROKE),
                                      step_bad[rows, fk])))
                final = hit & ~e_turn
                out[idx[final]] = res[final]
                cont = ~final
                idx, x, v, a = idx[cont], xe[cont], ve[cont], ae[cont]
                it = it[cont] + k[cont]
        return out

    def _bisect(self, xs, vs, lo, hi, active):
        """The scalar shaper's bisection between a safe ``lo`` and an unsafe ``hi`` (up to 30
        halvings, until the interval is below 1e-4 D), several halvings per envelope check:
        the midpoints of ``levels`` halvings (all of them, computed as the scalar does, so the
        same numbers) are checked at once, then each run walks its own path through them."""
        tol = 1e-4 * self.p.max_delta
        done_steps = np.zeros(len(lo), dtype=int)
        while True:
            ai = np.flatnonzero(active & (done_steps < 30))
            m = ai.size
            if m == 0:
                return lo
            levels = 5 if m <= 2 else 4 if m <= 6 else 3 if m <= 16 else 2 if m <= 48 else 1
            bounds = np.stack((lo[ai], hi[ai]), axis=1)
            for _ in range(levels):
                mids = 0.5 * (bounds[:, :-1] + bounds[:, 1:])
                nxt = np.empty((m, 2 * bounds.shape[1] - 1))
                nxt[:, ::2] = bounds
                nxt[:, 1::2] = mids
                bounds = nxt
            width = bounds.shape[1] - 1
            inner = bounds[:, 1:-1]
            unsafe = (self.violation(np.repeat(xs[ai], width - 1), np.repeat(vs[ai], width - 1),
                                     inner.ravel()) != 0).reshape(m, width - 1)
            i_lo = np.zeros(m, dtype=int)
            i_hi = np.full(m, width)
            going = np.ones(m, dtype=bool)
            rows = np.arange(m)
            steps = done_steps[ai]
            for _ in range(levels):
                go = going & (steps < 30)
                i_mid = (i_lo + i_hi) // 2
                u = unsafe[rows, np.maximum(i_mid - 1, 0)]     # (a stopped run: any index)
                i_hi = np.where(go & u, i_mid, i_hi)
                i_lo = np.where(go & ~u, i_mid, i_lo)
                steps = steps + go
                going = go & (np.abs(bounds[rows, i_hi] - bounds[rows, i_lo]) > tol)
            lo[ai] = bounds[rows, i_lo]
            hi[ai] = bounds[rows, i_hi]
            done_steps[ai] = steps
            active[ai] = going

    def step(self, requested):
        p = self.p
        d = p.max_delta
        limits = np.zeros(len(requested), dtype=int)
        target = requested
        over = np.abs(target) > p.acceleration
        target = np.where(over, np.copysign(p.acceleration, target), target)
        limits |= np.where(over, LIMIT_ACCELERATION, 0)
        low = np.maximum(-p.acceleration, self.a - d)
        high = np.minimum(p.acceleration, self.a + d)
        inv = low > high
        if inv.any():
            c = np.maximum(-p.acceleration, np.minimum(p.acceleration, self.a))
            low, high = np.where(inv, c, low), np.where(inv, c, high)
        clip = (target < low) | (target > high)
        target = np.where(clip, np.minimum(np.maximum(target, low), high), target)
        limits |= np.where(clip, LIMIT_JERK, 0)
        bad = self.violation(self.x, self.v, target)
        applied = target.copy()
        bi = np.flatnonzero(bad)
        if bi.size:
            limits[bi] |= bad[bi]
            xs, vs = self.x[bi], self.v[bi]
            safe = self.brake(vs, self.a[bi])
            fallback = self.violation(xs, vs, safe, margin=0.5 * _POSITION_MARGIN) != 0
            lo = self._bisect(xs, vs, safe.copy(), target[bi].copy(), ~fallback)
            applied[bi] = np.where(fallback, safe, lo)
        x1 = self.x + self.v * p.dt + 0.5 * applied * p.dt * p.dt
        v1 = self.v + applied * p.dt
        if not ((np.abs(x1) <= p.stroke) & (np.abs(v1) <= p.velocity)).all():
            raise RuntimeError('vector shaper: a state left the envelope (the scalar shaper would '
                               'hard-clamp it; never expected)')
        self.x, self.v, self.a = x1, v1, applied
        for bit, count in self.limit_counts.items():
            count += (limits & bit) != 0
        return x1, v1, applied


# --- drive ------------------------------------------------------------------------------------

class _DriveVec:
    """``HexapodDrive`` for setpoints that arrive without stamps at the same rig steps for every
    run (the batch's case), each run with its own delay."""

    def __init__(self, plants, limits, tracking_hz, dt, ring=256):
        n = len(plants)
        bw = {p.rig.drive_bandwidth_hz for p in plants}
        if len(bw) != 1:
            raise ValueError('vector drive: one drive bandwidth for all runs')
        ref = HexapodDrive(bandwidth_hz=bw.pop(), limits=limits, tracking_hz=tracking_hz)
        self.phi = ref._transition(dt)
        self.w = ref.w_track
        self.lim = limits
        self.delay = np.array([p.rig.drive_delay_s for p in plants])
        self.ring = ring
        self.spx, self.spv, self.spa = (np.zeros((ring, n)) for _ in range(3))   # setpoints
        self.sp_time = np.zeros(ring)          # arrival times (common to all runs)
        self.count = 0                         # setpoints received
        self.active = np.full(n, -1)           # index of the active setpoint (-1: start hold)
        self.t0 = np.zeros(n)
        self.xa, self.va, self.aa = np.zeros(n), np.zeros(n), np.zeros(n)
        self.ref = (np.zeros(n), np.zeros(n), np.zeros(n))
        self.x, self.v, self.a = np.zeros(n), np.zeros(n), np.zeros(n)
        self.limited = np.zeros(n, dtype=bool)

    def command(self, arrival, x, v, a):
        """One setpoint of each run (arrays), arriving at rig time ``arrival`` (common)."""
        i = self.count % self.ring
        if self.count - self.active.min() >= self.ring - 1:
            raise RuntimeError('vector drive: setpoint ring overflow (delay too long)')
        self.sp_time[i] = arrival
        self.spx[i], self.spv[i], self.spa[i] = x, v, a
        self.count += 1

    def step(self, t, dt):
        # the next setpoint becomes active when its effective time (arrival + delay) is reached
        nxt = self.active + 1
        has = nxt < self.count
        if has.any():
            j = nxt % self.ring
            eff = self.sp_time[j] + self.delay
            go = has & (eff <= t + _EPS_T)
            if go.any():
                gi = np.flatnonzero(go)
                jj = j[gi]
                self.active[gi] = nxt[gi]
                self.t0[gi] = eff[gi]
                self.xa[gi] = self.spx[jj, gi]
                self.va[gi] = self.spv[jj, gi]
                self.aa[gi] = self.spa[jj, gi]
        s = np.where(t > self.t0, t - self.t0, 0.0)
        x_in = self.xa + self.va * s + 0.5 * self.aa * s * s
        v_in = self.va + self.aa * s
        a_in = self.aa
        x_f, v_f, a_f = self.ref
        (p00, _, _, p03, p04, p05), (p11, _, _, p14, p15), (p22, _, _, p25) = self.phi
        ref_new = (p00 * x_f + p03 * x_in + p04 * v_in + p05 * a_in,
                   p11 * v_f + p14 * v_in + p15 * a_in,
                   p22 * a_f + p25 * a_in)
        self.ref = ref_new
        a_ff = (ref_new[1] - v_f) / dt
        w = self.w
        error = x_f - self.x
        v_corr = np.minimum(0.5 * w * np.abs(error), np.sqrt(self.lim.acceleration * np.abs(error)))
        a_cmd = a_ff + 2.0 * w * (v_f + np.copysign(v_corr, error) - self.v)
        self._move(a_cmd, dt)

    def _move(self, a_cmd, dt):
        lim = self.lim
        x, v = self.x, self.v
        a = a_cmd
        limited = np.abs(a) > lim.acceleration
        a = np.where(limited, np.copysign(lim.acceleration, a), a)
        v_new = v + a * dt
        vl = np.abs(v_new) > lim.velocity
        if vl.any():
            av = (np.copysign(lim.velocity, v_new) - v) / dt
            av = np.maximum(-lim.acceleration, np.minimum(lim.acceleration, av))
            a = np.where(vl, av, a)
            limited |= vl
            v_new = v + a * dt
        direction = np.copysign(1.0, v_new)
        remaining = lim.stroke - direction * (x + v * dt + 0.5 * a * dt * dt)
        guard = ((v_new != 0.0) & (v_new * v_new / (2.0 * lim.acceleration) >= remaining)
                 & (direction * a > -lim.acceleration))
        if guard.any():
            a = np.where(guard, -direction * lim.acceleration, a)
            limited |= guard
            v_new = v + a * dt
        x_new = x + v * dt + 0.5 * a * dt * dt
        hard = np.abs(x_new) > lim.stroke
        if hard.any():
            x_new = np.where(hard, np.copysign(lim.stroke, x_new), x_new)
            a = np.where(hard, (0.0 - v) / dt, a)
            v_new = np.where(hard, 0.0, v_new)
            limited |= hard
        self.x, self.v, self.a = x_new, v_new, a
        self.limited = limited


# --- the loop ---------------------------------------------------------------------------------

def _check_controller(ctl):
    if ctl.state_init == 'track' and ctl.engage_ramp_s > 0:
        return
    if ctl.engage_ramp_s != 0.0 or ctl.state_init != 'zero' or not ctl._can_cancel:
        raise ValueError('vector batch: the controller must run cold-started without an engage '
                         'ramp, with a state that cancels its feed-through (the batch defaults), '
                         'or track with a ramp (a file that says so)')


def simulate_many(case, plants, controller, fluid_model='linear', seeds=None, loop=LoopConfig(),
                  rig_config=None, schedule=Schedule(), record=False, metric='energy'):
    """One closed-loop run per plant of ``plants`` (PlantCases; the rig simulates each as is),
    all at once; ``fluid_model``: a name, or one name per run (runs of several fluids share
    the loop). ``case``: the nominal design case; ``controller``: a ControllerFile; ``seeds``:
    one rig seed per run (default 0); ``schedule``: see :class:`Schedule`. ``record``: keep
    each run's amplitude and platform position (``result.trace_t``, ``.trace_amp``, ``.trace_x``,
    every control period). Returns a list of ``batch.RunResult`` (``.speed`` on the first:
    simulated seconds per wall second, all runs together; ``.cpu_speed``: per CPU second of
    this process, which a loaded machine does not change as much). ``metric``: the amplitude
    of cycles_to_10pct: ``'energy'`` (all modes, energy-equivalent) or ``'first_mode'`` (the
    first mode's alone; each result then also carries ``higher_mode_amplitude_at_engage`` and
    ``higher_mode_amplitude_final``, the rest of the energy as an amplitude)."""
    if metric not in ('energy', 'first_mode'):
        raise ValueError(f"metric must be 'energy' or 'first_mode', got {metric!r}")
    wall0 = _time.perf_counter()
    cpu0 = _time.process_time()
    plants = list(plants)
    n = len(plants)
    if n < 1:
        raise ValueError('simulate_many: no plant')
    seeds = [0] * n if seeds is None else [int(s) for s in seeds]
    if len(seeds) != n:
        raise ValueError(f'simulate_many: {len(seeds)} seeds for {n} plants')
    if schedule.engage_mode not in (MODE_AT_MAXIMUM, MODE_IMMEDIATE):
        raise ValueError(f'engage mode {schedule.engage_mode!r}')
    amp0 = _per_run(schedule.initial_amplitude, n, loop.initial_amplitude, 'initial amplitude')
    arm_time = _per_run(schedule.arm_time, n, loop.settle_s, 'arm time')
    dt_ctl = 1.0 / loop.control_rate_hz
    cfg = replace(rig_config or RigConfig(), fluid_model=fluid_model)
    geometry = default_geometry() if cfg.geometry_path is None else \
        LoadCellGeometry.load(cfg.geometry_path)
    dt = cfg.dt
    block = block_size_for(1.0 / dt, loop.control_rate_hz)
    latency_steps = max(0, int(round(loop.loop_latency_s / dt)))
    if latency_steps >= block:
        raise ValueError('vector batch: loop latency must be shorter than a control period')
    if loop.lowpass_cutoff_hz:
        raise ValueError('vector batch: no force-sensor low-pass')
    if cfg.brake_timeout_s <= block * dt:
        raise ValueError('vector batch: the drive watchdog would act between setpoints')

    # rig: structure, cell map, offsets and noise per run
    m_struct = np.array([p.m_r - (p.m_liquid - p.m_s) for p in plants])
    if np.any(m_struct <= 0):
        raise ValueError('a plant leaves no structural mass')
    g = np.array([p.g for p in plants])
    unit = geometry.forces(np.eye(6))
    px, pz, pm = unit[0], unit[2], unit[4]            # cell forces per unit Fx, Fz, My
    rngs = [np.random.default_rng(s) for s in seeds]
    if cfg.cell_offsets is not None:
        offsets = np.tile(np.asarray(cfg.cell_offsets, dtype=float), (n, 1))
    else:
        offsets = np.array([r.normal(0.0, cfg.cell_offset, 6) for r in rngs])
    wx = geometry.matrix[0]                            # Fx row of the calibration
    # only Fx of the wrench is used: the cells' block average and the 6x6 matrix are linear,
    # so each sample's contribution to Fx is summed instead of the six cells
    cx_fx, cx_fz, cx_my = px @ wx, pz @ wx, pm @ wx
    off_x = offsets @ wx
    noisy = cfg.noise > 0
    noise_x = None
    noise_index = 1000
    if noisy:          # the rig's first sample (at reset) used row 0 of the first block
        noise_x = np.stack([r.normal(0.0, cfg.noise, (1000, 6)) for r in rngs], axis=1) @ wx
        noise_index = 1

    # fluid: one model name for all runs, or one per run (grouped, one vector model a group)
    names = [fluid_model] * n if isinstance(fluid_model, str) else list(fluid_model)
    if len(names) != n:
        raise ValueError(f'simulate_many: {len(names)} fluid models for {n} plants')
    cfg = replace(cfg, fluid_model=names[0])
    groups = {}
    for i, name in enumerate(names):
        groups.setdefault(name, []).append(i)
    if len(groups) == 1:
        fluid = _make_fluid(names[0], plants, dt, amp0)
    else:
        fluid = _Grouped({name: (np.array(idx), _make_fluid(name, [plants[i] for i in idx], dt,
                                                           amp0[idx]))
                          for name, idx in groups.items()}, n)
    fstep = fluid.step
    drive = _DriveVec(plants, cfg.limits, cfg.tracking_hz, dt)

    # design side: the real cores give the coefficients
    est = SloshEstimator.from_case(case, dt_ctl)
    model = est.model
    pieces = model._pieces
    n_est = model._c.shape[1]
    x_est = np.zeros((n_est, n))
    hist_len = model._history.maxlen
    hist = np.zeros((hist_len, n))                     # oldest .. newest applied accelerations
    c_est = model._c[0]
    logic_ref = EngageLogic(dt_ctl, window_s=loop.engage_window_s, min_force=loop.engage_min_force,
                            rise_threshold=loop.engage_rise_threshold,
                            timeout_s=loop.engage_timeout_s)
    win = logic_ref.window
    cv, cs, cc = logic_ref._c_value, logic_ref._c_slope, logic_ref._c_curv
    fbuf = np.zeros((n, win))
    fcount = 0
    start = controller.engage or {}
    ctl_ref = LinearController.from_discretisation(controller.discrete(dt_ctl),
                                                   schedule=controller.schedule,
                                                   output_limit=loop.output_limit,
                                                   fade_s=loop.fade_s,
                                                   engage_ramp_s=start.get('ramp_s', 0.0),
                                                   state_init=start.get('state_init', 'zero'),
                                                   engage_split_s=start.get('split_s', 0.0))
    track = ctl_ref.state_init == 'track'     # state runs while disengaged, raised-cosine ramp
    ramp_phase = np.zeros(n)
    split_steps = ctl_ref._split_steps         # split engage: the second half's ramp
    split_phase = np.zeros(n)
    split_count = np.zeros(n, dtype=int)
    if split_steps and not track:
        raise ValueError('vector batch: a split engage needs the tracking start')
    sched_f = ctl_ref.schedule_force          # amplitude schedule (inf: none)
    sched_buf = np.zeros((n, ctl_ref.schedule_window))
    sched_i = 0
    sched_stroke = ctl_ref.stroke_schedule    # stroke schedule: an unscaled copy of the state
    pos_buf = np.zeros((n, ctl_ref.schedule_offset_window))   # platform positions
    pos_i = 0
    _check_controller(ctl_ref)
    A, B, C, D = ctl_ref.a, ctl_ref.b, ctl_ref.c, float(ctl_ref.d[0, 0])
    c_pinv = ctl_ref._c_pinv[:, 0]
    nk = ctl_ref.order
    xk = np.zeros((n, nk))
    xu = np.zeros((n, nk))
    last_x = np.zeros(n)                 # the newest setpoint position and acceleration
    last_a = np.zeros(n)                 # (stroke schedule)
    stroke = StrokeLoop.for_case(case, loop.stroke_ratio, loop.stroke_zeta, loop.stroke_limit)
    sw, sz, slim = stroke.omega, stroke.zeta, stroke.output_limit
    lim = loop.setpoint_limits
    shaper = _ShaperVec(ShaperParameters.from_rate(
        loop.control_rate_hz, stroke=lim.stroke, velocity=lim.velocity,
        acceleration=lim.acceleration, jerk=loop.jerk_limit), n)
    exc = schedule.excitation
    exc_scale = _per_run(schedule.excitation_scale, n, 1.0, 'excitation scale')
    tare_n = int(schedule.tare_samples)
    tare_sum = np.zeros(n)
    tare_x = np.zeros(n)

    # run state
    applied_a = np.zeros(n)
    stroke_cmd = np.zeros(n)
    source_lag = loop.source_lag_periods * dt_ctl   # stroke loop, excitation: the graph's rule
    stroke_queue = deque()                       # (step time from which it acts, commands)
    armed = np.zeros(n, dtype=bool)
    logic_armed = np.zeros(n, dtype=bool)
    armed_time = np.zeros(n)
    rising = np.zeros(n, dtype=bool)
    sign_prev = np.zeros(n)
    engaged = np.zeros(n, dtype=bool)
    engage_time = np.full(n, math.nan)
    amp_engage = np.full(n, math.nan)
    threshold = np.full(n, math.nan)       # 10 % of the amplitude at engage
    t_end = np.full(n, math.inf)
    done = np.zeros(n, dtype=bool)
    max_stroke = np.zeros(n)
    peak_accel = np.zeros(n)
    last_above = np.full(n, -1)            # rig step index of the last sample >= 10 % after engage
    amp_above = np.zeros(n)                # the amplitude there
    amp_next = np.zeros(n)                 # and at the sample after it (metrics: the crossing)
    final_step = np.zeros(n, dtype=int)
    final_amp = np.full(n, math.nan)
    hm_engage = np.full(n, math.nan)       # metric 'first_mode': the higher modes' amplitude
    hm_final = np.full(n, math.nan)
    violations = np.zeros(n, dtype=int)
    max_steps = np.round((arm_time + loop.engage_timeout_s + loop.control_s + 1.0) / dt).astype(int)
    pending = []                           # (rig step of arrival, x, v, a)
    rec = ([], [], []) if record else None
    cell_sum = None
    blk_count = 0
    step = 0
    while not done.all():
        while pending and pending[0][0] <= step:
            _, x, v, a = pending.pop(0)
            drive.command(step * dt, x, v, a)
        # --- rig step ---
        drive.step(step * dt, dt)
        acc = drive.a
        fstep(acc)
        step += 1
        t = step * dt
        fx_l, fz_l, my_l = fluid.force()
        fx = m_struct * acc - fx_l
        fz = m_struct * g - fz_l
        my = m_struct * cfg.structure_cg_height * acc - (my_l + cfg.tank_bottom_height * fx_l)
        cx = cx_fx * fx + cx_fz * fz + cx_my * my + off_x
        if noisy:
            if noise_index >= 1000:
                noise_x = np.stack([r.normal(0.0, cfg.noise, (1000, 6)) for r in rngs],
                                   axis=1) @ wx
                noise_index = 0
            cx = cx + noise_x[noise_index]
            noise_index += 1
        amp = fluid.amplitude()
        if metric == 'first_mode':
            amp_all, amp = amp, fluid.amplitude1()
            hm_now = np.sqrt(np.maximum(amp_all * amp_all - amp * amp, 0.0))
        live = ~done
        np.maximum(max_stroke, np.where(live, np.abs(drive.x), 0.0), out=max_stroke)
        np.maximum(peak_accel, np.where(live, np.abs(acc), 0.0), out=peak_accel)
        watch = live & engaged
        above = watch & (amp >= threshold)
        following = watch & ~above & (last_above == step - 1)
        amp_next = np.where(following, amp, amp_next)
        last_above = np.where(above, step, last_above)
        amp_above = np.where(above, amp, amp_above)
        final_amp = np.where(live, amp, final_amp)
        if metric == 'first_mode':
            hm_final = np.where(live, hm_now, hm_final)
        final_step = np.where(live, step, final_step)
        if step <= tare_n:
            tare_sum = tare_sum + cx
            if step == tare_n:
                tare_x = tare_sum / tare_n
        cell_sum = cx if cell_sum is None else cell_sum + cx
        blk_count += 1
        timed_out = live & (step >= max_steps)
        if blk_count < block:
            done |= timed_out
            continue
        force_x = cell_sum / block
        if tare_n:
            force_x = force_x - tare_x
        cell_sum = None
        blk_count = 0
        # --- estimator ---
        hist = np.vstack((hist[1:], applied_a))
        for ad, bd, lag in pieces:
            x_est = ad @ x_est + bd * hist[-1 - lag]
        a_model = c_est @ x_est
        slosh = est.m_r * a_model - force_x
        # --- engage logic ---
        newly = ~armed & (t >= arm_time) & live
        if newly.any():
            armed |= newly
            logic_armed |= newly
            armed_time[newly] = 0.0
            rising[newly] = False
        fbuf = np.concatenate((fbuf[:, 1:], slosh[:, None]), axis=1)
        fcount += 1
        fire = np.zeros(n, dtype=bool)
        if logic_armed.any():
            if schedule.engage_mode == MODE_IMMEDIATE:
                fire = logic_armed.copy()
            else:
                armed_time = np.where(logic_armed, armed_time + logic_ref.dt, armed_time)
                tout = logic_armed & (loop.engage_timeout_s > 0) & \
                    (armed_time >= loop.engage_timeout_s - 1e-12)
                fire |= tout
                if fcount >= win:
                    value = fbuf @ cv
                    slope = fbuf @ cs
                    curv = fbuf @ cc
                    chk = logic_armed & ~tout
                    sign = np.where(value != 0, np.copysign(1.0, value), 0.0)
                    changed = chk & (sign != sign_prev)
                    sign_prev = np.where(chk, sign, sign_prev)
                    rising &= ~changed
                    rate = sign * slope
                    cv_ = sign * curv
                    big = np.abs(value) >= loop.engage_min_force
                    with np.errstate(divide='ignore', invalid='ignore'):
                        to_vertex = np.where(cv_ < 0, rate / -cv_, math.inf)
                    hit = chk & rising & big & ((rate <= 0.0) | (to_vertex <= 0.5 * logic_ref.dt))
                    fire |= hit
                    rising |= chk & ~hit & (rate > loop.engage_rise_threshold) & big
            logic_armed &= ~fire
        if fire.any():
            engaged |= fire
            engage_time[fire] = t
            amp_engage[fire] = amp[fire]
            threshold = 0.1 * amp_engage
            if metric == 'first_mode':
                hm_engage[fire] = hm_now[fire]
            last_above[fire] = step
            amp_above[fire] = amp[fire]
            t_end[fire] = t + loop.control_s
        # --- controller (cold start: x = pinv(C) (0 - D u) with the first input) ---
        if math.isfinite(sched_f):            # the input's amplitude schedule (linear_controller)
            sched_buf[:, sched_i] = np.abs(slosh)
            sched_i = (sched_i + 1) % sched_buf.shape[1]
            peak = sched_buf.max(axis=1)
            with np.errstate(divide='ignore'):
                slosh = slosh * np.where(peak > 0, np.minimum(1.0, sched_f / peak), 1.0)
        slosh_raw = slosh
        if sched_stroke:                      # the stroke schedule (linear_controller)
            pos_buf[:, pos_i] = last_x + last_a / ctl_ref.schedule_omega ** 2
            pos_i = (pos_i + 1) % pos_buf.shape[1]
            offset = np.mean(pos_buf, axis=1)
            if nk and not track:
                xu[fire] = c_pinv[None, :] * (0.0 - D * slosh[fire])[:, None]
            y_u = xu @ C[0] + D * slosh if nk else D * slosh
            y_seen = np.where(engaged | track, y_u, 0.0)
            sched_buf[:, sched_i] = np.where(np.isfinite(y_seen), np.abs(y_seen), 0.0)
            sched_i = (sched_i + 1) % sched_buf.shape[1]
            slosh = slosh * stroke_scale(sched_buf.max(axis=1), ctl_ref.schedule_omega,
                                         ctl_ref.schedule_stroke, offset)
        if nk and not track:
            xk[fire] = c_pinv[None, :] * (0.0 - D * slosh[fire])[:, None]
        y = xk @ C[0] + D * slosh if nk else D * slosh
        if track:
            ramp_phase = np.where(engaged, np.minimum(1.0, ramp_phase + dt_ctl /
                                                      ctl_ref.engage_ramp_s), 0.0)
            ramp_gain = 0.5 - 0.5 * np.cos(np.pi * ramp_phase)
            if split_steps:
                split_count = np.where(engaged, split_count + 1, 0)
                split_phase = np.where(engaged & (split_count > split_steps),
                                       np.minimum(1.0, split_phase + dt_ctl /
                                                  ctl_ref.engage_ramp_s),
                                       np.where(engaged, split_phase, 0.0))
                ramp_gain = ramp_gain * (0.5 + 0.5 * (0.5 - 0.5 * np.cos(np.pi * split_phase)))
            y = y * ramp_gain
        out = np.where(engaged, y, 0.0)
        out = np.where(np.abs(out) > loop.output_limit, np.copysign(loop.output_limit, out), out)
        if nk:
            xk = np.where((engaged | track)[:, None], xk @ A.T + slosh[:, None] * B[:, 0], xk)
            if sched_stroke:
                xu = np.where((engaged | track)[:, None], xu @ A.T + slosh_raw[:, None] * B[:, 0],
                              xu)
        # --- bridge ---
        while stroke_queue and stroke_queue[0][0] <= t + _STAMP_TOLERANCE:
            stroke_cmd = stroke_queue.popleft()[1]
        requested = 0.0 + out + stroke_cmd
        if exc is not None:
            cmd = exc(t - source_lag + _STAMP_TOLERANCE)
            if cmd is not None and t - cmd[1] <= 0.5:
                requested = requested + exc_scale * cmd[0]
        xo, vo, ao = shaper.step(requested)
        applied_a = ao
        last_x, last_a = xo, ao
        if round(t / dt_ctl) % loop.stroke_every == 0:
            cmd_s = -(sw * sw * (xo - stroke.centre) + 2.0 * sz * sw * vo)
            stroke_queue.append((t + source_lag, np.maximum(-slim, np.minimum(slim, cmd_s))))
        viol = ((np.abs(xo) > lim.stroke * (1 + 1e-9)) | (np.abs(vo) > lim.velocity * (1 + 1e-9))
                | (np.abs(ao) > lim.acceleration * (1 + 1e-9)))
        violations += viol & live
        pending.append((step + latency_steps, xo.copy(), vo.copy(), ao.copy()))
        if record:
            rec[0].append(t)
            rec[1].append(amp.copy())
            rec[2].append(drive.x.copy())
        done |= timed_out | (live & (t >= t_end))
    wall = _time.perf_counter() - wall0
    cpu = _time.process_time() - cpu0
    results = []
    for i, p in enumerate(plants):
        r = RunResult(names[i], {}, seeds[i], bool(engaged[i]), period=p.period)
        r.max_stroke = float(max_stroke[i])
        r.peak_accel = float(peak_accel[i])
        r.final_amplitude = float(final_amp[i])
        r.limit_violations = int(violations[i])
        if metric == 'first_mode':
            r.higher_mode_amplitude_at_engage = float(hm_engage[i])
            r.higher_mode_amplitude_final = float(hm_final[i])
        r.shaper_limit_counts = {str(b): int(c[i]) for b, c in shaper.limit_counts.items()}
        if engaged[i]:
            r.engage_time = float(engage_time[i])
            r.amplitude_at_engage = float(amp_engage[i])
            if last_above[i] == final_step[i]:
                r.cycles_to_10pct = math.inf
            else:
                crossing = interpolated_crossing(last_above[i] * dt, amp_above[i],
                                                 (last_above[i] + 1) * dt, amp_next[i],
                                                 0.1 * amp_engage[i])
                r.cycles_to_10pct = max(float(crossing) - r.engage_time, 0.0) / p.period
        if record:
            r.trace_t = np.asarray(rec[0])
            r.trace_amp = np.array([a[i] for a in rec[1]])
            r.trace_x = np.array([x[i] for x in rec[2]])
        results.append(r)
    sim_seconds = float(np.sum(final_step) * dt)
    results[0].speed = sim_seconds / wall if wall > 0 else math.inf
    results[0].cpu_speed = sim_seconds / cpu if cpu > 0 else math.inf
    return results
