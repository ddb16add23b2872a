"""Analysis of a designed controller on the uncertain loop, and the paper-like figures.

- :func:`robustness`: robust-stability mu (margin ``1/peak``), robust-performance mu (the
  worst-case gain of the weighted loop over the uncertainty set is ``<= peak``), nominal
  performance, with lower bounds.
- :func:`closed_loop` / :func:`engage_response`: the linear closed loop on a member of the
  uncertainty set, engaged at a maximum of the slosh force (``Delta = A0``, ``Delta' = 0``,
  controller state 0), with cycles to 10 % residual amplitude and the hexapod stroke (the
  design loop without the stroke loop: the stroke is taken over the first periods).
- transfer functions: disturbance ``F_d -> Delta'`` open vs closed loop for random plants,
  noise -> command, controller frequency and impulse responses.
- :func:`figures`: PNG files (matplotlib, Agg).
"""
from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np

from . import mu as mu_mod
from .lft_model import DesignModel, PERF_INPUTS

__all__ = ['closed_loop', 'engage_response', 'worst_case_gain', 'EngageMetrics', 'random_values', 'robustness',
           'Robustness', 'disturbance_responses', 'noise_to_command', 'impulse', 'figures',
           'batch_linear']


def _integrators():
    v = ct.ss([[0.0]], [[1.0]], [[1.0]], [[0.0]], inputs=['a_h'], outputs=['v_h'], states=['v_h'],
              name='int_v')
    x = ct.ss([[0.0]], [[1.0]], [[1.0]], [[0.0]], inputs=['v_h'], outputs=['x_h'], states=['x_h'],
              name='int_x')
    return v, x


def closed_loop(dm: DesignModel, K, values=None, open_loop: bool = False) -> ct.StateSpace:
    """Physical loop at given uncertain values (missing: nominal) closed with ``u = K y``
    (with the model's stroke loop, if it has one). Inputs ``[n, F_d]``; outputs
    ``[Delta, Delta_dot, a_h, F_slosh, y, u, u_app, v_h, x_h]`` (``x_h``: the hexapod position,
    the acceleration integrated twice). ``open_loop=True`` gives the same with ``u = 0``."""
    G = dm.physical.sample(values or {})
    G = ct.ss(G.A, G.B, G.C, G.D, inputs=G.input_labels, outputs=G.output_labels,
              states=G.state_labels, name='plant')
    if open_loop:
        Kc = ct.ss([], [], [], [[0.0]], inputs=['y'], outputs=['u'], name='controller')
    else:
        K = ct.ss(K)
        Kc = ct.ss(K.A, K.B, K.C, K.D, inputs=['y'], outputs=['u'], name='controller',
                   **({'states': [f'K{i}' for i in range(K.nstates)]} if K.nstates else {}))
    vi, xi = _integrators()
    outs = ['Delta', 'Delta_dot', 'a_h', 'F_slosh', 'y', 'u', 'u_app', 'v_h', 'x_h']
    T = ct.interconnect([G, Kc, vi, xi], inplist=PERF_INPUTS, outlist=outs, check_unused=False)
    return ct.ss(T.A, T.B, T.C, T.D, inputs=PERF_INPUTS, outputs=outs, states=T.state_labels)


@dataclass
class EngageMetrics:
    cycles_to_10pct: float      # open-loop periods until the amplitude stays below 10 %
    stroke: float               # m, max |x_h| over the evaluation window
    peak_acceleration: float    # m/s^2
    terminal_velocity: float    # m/s, hexapod velocity at the end (the stroke loop removes it)
    stable: bool


def engage_response(dm: DesignModel, K, values=None, amplitude: float = 0.055,
                    periods: float = 8.0, samples_per_period: int = 400):
    """Linear closed-loop response after engaging at a slosh-force maximum (with the model's
    outer stroke loop, as in the graph). Returns ``(t, signals dict, EngageMetrics)``;
    amplitude is the energy-equivalent ``sqrt(Delta^2 + Delta'^2 / omega^2)`` with the plant's
    own omega; stroke is ``max |x_h|``."""
    cl = closed_loop(dm, K, values)
    case = dm.case
    k = (values or {}).get('k', case.k)
    omega = np.sqrt(k / case.m_s)
    labels = list(cl.state_labels)
    # the two output integrators (v_h, x_h) are downstream of the loop: leave them out
    loop = [i for i, n in enumerate(labels) if not n.startswith(('int_v', 'int_x'))]
    ev = np.linalg.eigvals(cl.A[np.ix_(loop, loop)])
    stable = bool(np.all(ev.real < 0))
    iD = next(i for i, n in enumerate(labels) if n.endswith('slosh_Delta'))
    x0 = np.zeros(cl.nstates)
    x0[iD] = amplitude
    T = periods * case.period
    t = np.linspace(0.0, T, int(periods * samples_per_period) + 1)
    r = ct.initial_response(cl, t, x0)
    y = np.asarray(r.outputs).reshape(len(cl.output_labels), -1)
    sig = dict(zip(cl.output_labels, y))
    amp = np.sqrt(sig['Delta'] ** 2 + (sig['Delta_dot'] / omega) ** 2) / amplitude
    above = np.nonzero(amp > 0.1)[0]
    cycles = float(t[above[-1]] / case.period) if len(above) else 0.0
    if not stable or (len(above) and above[-1] == len(t) - 1):
        cycles = float('inf')
    m = EngageMetrics(cycles, float(np.max(np.abs(sig['x_h']))),
                      float(np.max(np.abs(sig['u']))), float(sig['v_h'][-1]), stable)
    sig['amplitude'] = amp
    return t, sig, m


def random_values(dm: DesignModel, n: int, seed: int = 1, real_only: bool = True) -> list:
    """``n`` random members of the uncertainty set (reals uniform; complex blocks random
    stable systems of norm <= 1 unless ``real_only``)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        v = dm.physical.random_values(rng, complex_bandwidth=10 * dm.omega0)
        if real_only:
            v = {k: x for k, x in v.items() if dm.blocks[k].kind == 'real'}
        out.append(v)
    return out


def batch_linear(dm: DesignModel, K, values_list, **kw):
    """EngageMetrics for each set of values."""
    return [engage_response(dm, K, v, **kw)[2] for v in values_list]


# ---------------------------------------------------------------------------------------------
@dataclass
class Robustness:
    omega: np.ndarray
    rs: mu_mod.MuSweep          # robust stability (uncertainty blocks)
    rp: mu_mod.MuSweep          # robust performance (plus performance block)
    nominal_performance: np.ndarray   # max singular value of the weighted nominal loop

    @property
    def stability_margin(self) -> float:
        """1 / peak RS mu: the uncertainty set can grow by this factor before instability."""
        return 1.0 / self.rs.peak

    @property
    def worst_case_gain(self) -> float:
        """Upper bound of the worst-case H-infinity norm of the weighted loop over the set
        (mu RP peak; valid when <= 1 ... the skewed bound is not computed here)."""
        return self.rp.peak

    def summary(self) -> dict:
        return {'mu_rs_peak': self.rs.peak, 'mu_rs_lower': self.rs.lower_peak,
                'mu_rs_peak_omega': self.rs.peak_omega,
                'stability_margin': self.stability_margin,
                'mu_rp_peak': self.rp.peak, 'mu_rp_lower': self.rp.lower_peak,
                'mu_rp_peak_omega': self.rp.peak_omega,
                'nominal_performance_peak': float(np.max(self.nominal_performance))}


def robustness(dm: DesignModel, K, omega=None, lower_at: int = 3) -> Robustness:
    omega = dm.omega_grid() if omega is None else np.asarray(omega)
    N = mu_mod.closed_loop(dm.P(), K, dm.nmeas, dm.ncon)
    R = mu_mod.freqresp(N, omega)
    n = dm.structure.n
    rs = mu_mod.mu_sweep(R[:n, :n], dm.structure, omega, lower_at=lower_at)
    rp = mu_mod.mu_sweep(R, dm.structure_rp, omega, lower_at=lower_at)
    nomp = np.array([np.linalg.norm(R[n:, n:, i], 2) for i in range(len(omega))])
    return Robustness(omega, rs, rp, nomp)


def worst_case_gain(dm: DesignModel, K, starts: int = 6, seed: int = 0) -> dict:
    """Worst case over the real parameters (k, m_r, delay; searched: corners, random points,
    local refinement) of the weighted requirement of ``worstcase.requirement`` (performance
    block and each complex block's own loop), with the exact norm (ab13dd) at the worst point."""
    from . import worstcase as wc
    omega = dm.omega_grid()
    val, vals = wc.worst_case_search(dm, K, omega, starts=starts, seed=seed)
    sp = wc.sample_plant(dm, vals, omega)
    exact = wc.exact_requirement(sp, K) if val < 1e5 else float('inf')
    return {'gain': exact, 'grid_gain': val,
            'values': {k: float(f'{v:.5g}') for k, v in vals.items()}}


def disturbance_responses(dm: DesignModel, K, values_list, omega):
    """|F_d -> Delta'| (m/s per N) open and closed loop for each plant: arrays (n, nf)."""
    op, cl = [], []
    for v in values_list:
        for lst, ol in ((op, True), (cl, False)):
            T = closed_loop(dm, K, v, open_loop=ol)
            i, j = T.output_labels.index('Delta_dot'), T.input_labels.index('F_d')
            lst.append(np.abs(mu_mod.freqresp(T[i, j], omega)[0, 0]))
    return np.array(op), np.array(cl)


def noise_to_command(dm: DesignModel, K, omega, values=None):
    """|n -> u| in (m/s^2) per N of measurement noise (n scaled by weights.noise removed)."""
    T = closed_loop(dm, K, values)
    i, j = T.output_labels.index('u'), T.input_labels.index('n')
    return np.abs(mu_mod.freqresp(T[i, j], omega)[0, 0]) / dm.weights.noise


def impulse(sys, t):
    """Impulse response of a SISO system (without the Dirac part of a feedthrough)."""
    r = ct.impulse_response(ct.ss(sys), t)
    return np.asarray(r.outputs).ravel()


# ---------------------------------------------------------------------------------------------
def figures(dm: DesignModel, controllers: dict, outdir, full=None, sweeps: dict | None = None,
            seed: int = 1, prefix: str = ''):
    """PNG figures in the spirit of the paper's figures 9/11: controller transfer functions
    (full vs reduced), mu over frequency, disturbance TF open vs closed for 10 random plants,
    noise -> command, impulse responses, linear engage responses. ``controllers``: name ->
    StateSpace; ``full``: optional full-order mu controller. Returns written paths."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from pathlib import Path

    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    omega = dm.omega_grid(200)
    fhz = omega / (2 * np.pi)
    paths = []
    case = dm.case

    fig, ax = plt.subplots(2, 2, figsize=(11, 8))
    a = ax[0, 0]
    if full is not None:
        a.loglog(fhz, np.abs(mu_mod.freqresp(full, omega)[0, 0]), 'k--',
                 label=f'mu full ({ct.ss(full).nstates} states)')
    for name, K in controllers.items():
        a.loglog(fhz, np.abs(mu_mod.freqresp(K, omega)[0, 0]),
                 label=f'{name} ({ct.ss(K).nstates} states)')
    a.set(title='controller |K| (m/s^2 per N)', xlabel='Hz')
    a.legend(fontsize=8)
    a.grid(True, which='both', alpha=0.3)
    a = ax[0, 1]
    sweeps = sweeps or {}
    for name, K in controllers.items():
        rb = sweeps.get(name) or robustness(dm, K, omega, lower_at=0)
        a.semilogx(rb.omega / (2 * np.pi), rb.rp.upper, label=f'{name} RP')
        a.semilogx(rb.omega / (2 * np.pi), rb.rs.upper, '--', label=f'{name} RS')
    if full is not None:
        rb = robustness(dm, full, omega, lower_at=0)
        a.semilogx(rb.omega / (2 * np.pi), rb.rp.upper, 'k:', label='mu full RP')
    a.axhline(1.0, color='r', lw=0.8)
    a.set(title='mu upper bound', xlabel='Hz')
    a.legend(fontsize=8)
    a.grid(True, which='both', alpha=0.3)
    vals = random_values(dm, 10, seed)
    K0 = next(iter(controllers.values()))
    op, cl = disturbance_responses(dm, K0, vals, omega)
    a = ax[1, 0]
    for o in op:
        a.loglog(fhz, o, color='0.6', lw=0.8)
    for c in cl:
        a.loglog(fhz, c, color='C0', lw=0.8)
    a.set(title=f'F_d -> Delta\' (m/s/N), open (grey) / closed ({next(iter(controllers))})',
          xlabel='Hz')
    a.grid(True, which='both', alpha=0.3)
    a = ax[1, 1]
    for name, K in controllers.items():
        a.loglog(fhz, noise_to_command(dm, K, omega), label=name)
    a.set(title='noise -> command (m/s^2 per N)', xlabel='Hz')
    a.legend(fontsize=8)
    a.grid(True, which='both', alpha=0.3)
    fig.suptitle(f'{prefix}{case.name}: controllers and closed loop')
    fig.tight_layout()
    p = out / f'{prefix}{case.name}_frequency.png'
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)

    # impulse responses and engage responses
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    t = np.linspace(0, 2 * case.period, 800)
    for name, K in controllers.items():
        ax[0].plot(t, impulse(K, t), label=name)
    ax[0].set(title='controller impulse responses', xlabel='s')
    ax[0].legend(fontsize=8)
    ax[0].grid(alpha=0.3)
    for name, K in controllers.items():
        for v in vals[:10]:
            tt, sig, m = engage_response(dm, K, v)
            ax[1].plot(tt / case.period, sig['amplitude'], lw=0.7,
                       color='C0' if name == next(iter(controllers)) else 'C1')
    ax[1].axhline(0.1, color='r', lw=0.8)
    ax[1].set(title='linear engage response, 10 random plants (amplitude / A0)',
              xlabel='open-loop periods', ylim=(0, 1.2))
    ax[1].grid(alpha=0.3)
    fig.tight_layout()
    p = out / f'{prefix}{case.name}_time.png'
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)
    return paths
