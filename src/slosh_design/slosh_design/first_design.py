"""First controller, designed on the plant case, not typed in.

Structure: a band-limited derivative of the slosh force,

    K(s) = Kd s / ((s/w1 + 1)(s/w2 + 1)),    Kd = 2 zeta_n omega0 / k

Why: with the hexapod kinematically driven, Delta'' + 2 zeta w0 Delta' + w0^2 Delta = -a_h, so
damping needs a_h in phase with Delta'; F_slosh ~ k Delta, so a_h ~ d/dt F_slosh. An ideal
derivative gives the closed-loop damping ratio zeta_n (Kd k = 2 zeta_n w0), and a hexapod
amplitude ~ 2 zeta_n times the slosh amplitude. The two poles limit the bandwidth (noise, the
rigid-mass residual of the estimator, delay).

Design model (python-control): the case's design model (eqs. 1-3) made kinematic
(F_h = m_r a_h - F_sp, so xh'' = a_h), driven through the actuation chain (Pade delay + drive
low-pass), the estimator with the *nominal* chain and m_r (``slosh = m_r0 a_model - F_s``), the
controller, and the outer stroke loop on the integrated setpoint (``stroke_loop.StrokeLoop``,
defaults of the stroke_loop node). The loop delay of the sampled graph (one control period) is
added to the drive delay of the truth.

Engage transient: the controller is engaged cold (state 0, linear_controller ``state_init
'zero'``) at a maximum of the slosh force (Delta = A0, Delta' = 0, hexapod at rest in the centre).
Metrics from the closed-loop initial response: cycles to 10 % (time after which the
energy-equivalent amplitude sqrt(Delta^2 + Delta'^2/w0^2) stays below 10 % of A0, in open-loop
periods), max hexapod stroke, peak acceleration and jerk of the command.

Tuning: scipy.optimize.minimize (Nelder-Mead) over (log zeta_n, log w1/w0, log w2/w0):
minimises the mean of nominal and worst-case cycles to 10 % over the uncertainty corners
(k +-20 %, m_r +-15 %, delay range of ``case.uncertainty``) with penalties on nominal stroke
above ``stroke_max``, on instability at any corner, and on peak acceleration / jerk above the
bridge's limits. The result is written with ``controller_file`` (structure 'first').

CLI: ``python -m slosh_design.first_design --case 600L -o controllers/first_600L.json``.
"""
import argparse
from dataclasses import dataclass, field
import itertools
import math
from pathlib import Path
import sys

import control as ct
import numpy as np
from scipy.linalg import expm
from scipy.optimize import minimize

from slosh_controller import controller_file
from slosh_model.metrics import cycles_to_fraction
from slosh_model.plant_case import load_case
from slosh_controller.stroke_loop import DEFAULT_RATIO, DEFAULT_ZETA  # noqa: F401 (re-exported)

PADE_ORDER = 3


@dataclass(frozen=True)
class DesignSpec:
    initial_amplitude: float = 0.06     # m, slosh-mass amplitude at engage
    stroke_max: float = 0.03            # m, nominal hexapod stroke for that amplitude
    cycles_max: float = 2.5             # open-loop periods to 10 % (worst case)
    accel_max: float = 2.0              # m/s^2, peak command (bridge limit 3.0)
    jerk_max: float = 40.0              # m/s^3, peak command rate (bridge limit 60)
    rate_hz: float = 200.0              # node rate: loop delay of one period
    horizon_periods: float = 8.0        # simulated time after engage
    stroke_ratio: float = DEFAULT_RATIO  # stroke loop omega = omega0 / ratio
    stroke_zeta: float = DEFAULT_ZETA
    rates: tuple = (200.0, 500.0)       # discretisations in the file


@dataclass
class Metrics:
    cycles_to_10pct: float
    max_stroke: float            # m, true hexapod position
    peak_accel: float            # m/s^2, applied command
    peak_jerk: float             # m/s^3
    stable: bool
    final_position: float = 0.0  # m, at the end of the horizon

    def as_dict(self):
        return dict(self.__dict__)


@dataclass
class DesignResult:
    case_name: str
    params: dict
    controller: object           # python-control StateSpace, F_slosh (N) -> a (m/s^2)
    nominal: Metrics
    corners: dict = field(default_factory=dict)      # label -> Metrics
    spec: DesignSpec = field(default_factory=DesignSpec)
    optimiser: dict = field(default_factory=dict)

    @property
    def worst(self):
        ms = list(self.corners.values()) + [self.nominal]
        return Metrics(max(m.cycles_to_10pct for m in ms), max(m.max_stroke for m in ms),
                       max(m.peak_accel for m in ms), max(m.peak_jerk for m in ms),
                       all(m.stable for m in ms))


# --- the controller structure ------------------------------------------------------------------

def controller_tf(case, zeta_n, w1, w2):
    """K(s) = Kd s / ((s/w1 + 1)(s/w2 + 1)), Kd = 2 zeta_n omega0 / k."""
    kd = 2.0 * zeta_n * case.omega0 / case.k
    return ct.tf([kd, 0.0], np.polymul([1.0 / w1, 1.0], [1.0 / w2, 1.0]))


def controller_ss(case, zeta_n, w1, w2):
    return ct.ss(controller_tf(case, zeta_n, w1, w2), inputs=['F_slosh'], outputs=['a_cmd'])


# --- the linear loop ----------------------------------------------------------------------------

def _lp(hz, inp, out, name):
    w = 2 * math.pi * hz
    return ct.ss([[-w]], [[w]], [[1.0]], [[0.0]], inputs=inp, outputs=out, name=name)


def _delay(t, inp, out, name):
    if t <= 0:
        return ct.ss([], [], [], [[1.0]], inputs=inp, outputs=out, name=name)
    num, den = ct.pade(t, PADE_ORDER)
    s = ct.ss(ct.tf(num, den))
    return ct.ss(s.A, s.B, s.C, s.D, inputs=inp, outputs=out, name=name)


def open_loop(truth, nominal, spec=DesignSpec(), loop_delay=None, estimator_delay=None):
    """The loop without the controller: input a_c (controller command, m/s^2), outputs
    [F_hat, Delta, Delta_dot, x_h, u, a_h]. ``truth``: the plant (a scaled PlantCase);
    ``nominal``: what the estimator and stroke loop assume."""
    loop_delay = 1.0 / spec.rate_hz if loop_delay is None else loop_delay
    est_delay = nominal.rig.drive_delay_s if estimator_delay is None else estimator_delay
    plant = truth.design_model()
    plant.name = 'plant'
    w = nominal.omega0 / spec.stroke_ratio
    blocks = [
        plant,
        ct.ss([], [], [], [[truth.m_r, -1.0]], inputs=['a_h', 'F_sp'], outputs=['F_h'], name='kin'),
        _delay(truth.rig.drive_delay_s + loop_delay, 'u', 'u_del', 'delay'),
        _lp(truth.rig.drive_bandwidth_hz, 'u_del', 'a_h', 'drive'),
        # estimator: nominal chain, nominal m_r; F_s = F_h (platform force on the tank)
        _delay(est_delay, 'u', 'u_mdel', 'model_delay'),
        _lp(nominal.rig.drive_bandwidth_hz, 'u_mdel', 'a_model', 'model_lp'),
        ct.ss([], [], [], [[nominal.m_r, -1.0]], inputs=['a_model', 'F_h'], outputs=['F_hat'],
              name='estimator'),
        # bridge integration and the stroke loop
        ct.ss([[0, 1], [0, 0]], [[0], [1]], np.eye(2), np.zeros((2, 1)), inputs='u',
              outputs=['x_sp', 'v_sp'], name='setpoint'),
        ct.ss([], [], [], [[-w * w, -2 * spec.stroke_zeta * w]], inputs=['x_sp', 'v_sp'],
              outputs=['a_u'], name='stroke'),
        ct.summing_junction(inputs=['a_c', 'a_u'], output='u', name='sum'),
    ]
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        sys_ol = ct.interconnect(blocks, inputs=['a_c', 'F_d'],
                                 outputs=['F_hat', 'Delta', 'Delta_dot', 'x_h', 'u', 'a_h'])
    return sys_ol


def close_loop(sys_ol, k_ss):
    """Matrices of the closed loop a_c = K F_hat (F_hat has no feed-through from a_c)."""
    a, b, c, d = (np.asarray(m, float) for m in (sys_ol.A, sys_ol.B, sys_ol.C, sys_ol.D))
    b1, c1 = b[:, [0]], c[[0], :]
    if abs(d[0, 0]) > 1e-12:
        raise ValueError('F_hat has a feed-through from the command; closing the loop needs it 0')
    ak, bk, ck, dk = (np.atleast_2d(np.asarray(m, float)) for m in (k_ss.A, k_ss.B, k_ss.C, k_ss.D))
    nk = ak.shape[0] if ak.size else 0
    ak, bk, ck = ak.reshape(nk, nk), bk.reshape(nk, 1), ck.reshape(1, nk)
    acl = np.block([[a + b1 @ dk @ c1, b1 @ ck], [bk @ c1, ak]])
    # outputs: rows of sys_ol.C plus the command feed-through
    ccl = np.hstack([c + d[:, [0]] @ dk @ c1, d[:, [0]] @ ck])
    return acl, ccl, nk


def state_index(sys_ol, name):
    return list(sys_ol.state_labels).index(name)


def engage_response(sys_ol, k_ss, truth, spec=DesignSpec(), dt_sim=0.005, simulate_unstable=False):
    """Engage cold at a force maximum: Delta = A0, Delta' = 0, hexapod at rest at 0.
    Returns (Metrics, (t, y)); y columns: F_hat, Delta, Delta_dot, x_h, u, a_h. An unstable loop
    gives infinite metrics and no response unless ``simulate_unstable`` (e.g. without the stroke
    loop, where the setpoint double integrator is marginally stable)."""
    acl, ccl, nk = close_loop(sys_ol, k_ss)
    stable = is_stable(acl)
    x0 = np.zeros(acl.shape[0])
    x0[state_index(sys_ol, 'plant_x_s')] = spec.initial_amplitude   # x_s - x_h = A0
    if not stable and not simulate_unstable:
        return Metrics(math.inf, math.inf, math.inf, math.inf, False), None
    t_end = spec.horizon_periods * truth.period
    n = int(round(t_end / dt_sim)) + 1
    phi = expm(acl * dt_sim)
    xs = np.empty((n, acl.shape[0]))
    x = x0
    for i in range(n):
        xs[i] = x
        x = phi @ x
    y = xs @ ccl.T       # columns: F_hat, Delta, Delta_dot, x_h, u, a_h
    t = np.arange(n) * dt_sim
    amp = np.hypot(y[:, 1], y[:, 2] / truth.omega0)
    cycles = cycles_to_fraction(t, amp, 0.0, truth.period)
    jerk = np.max(np.abs(np.diff(y[:, 4]))) / dt_sim
    m = Metrics(cycles, float(np.max(np.abs(y[:, 3]))), float(np.max(np.abs(y[:, 4]))), float(jerk),
                stable, float(y[-1, 3]))
    return m, (t, y)


def is_stable(acl):
    """All eigenvalues in the open left half plane, except the two zero eigenvalues of the
    plant's translation (x_s and x_h shifted or moving together: no force, unobservable)."""
    eig = np.linalg.eigvals(acl)
    small = np.abs(eig) < 1e-5
    return bool(np.count_nonzero(small) <= 2 and np.all(eig[~small].real < -1e-9))


def corner_cases(case):
    """(label, plant) for the uncertainty corners: k, m_r relative half-ranges, delay range."""
    unc = case.uncertainty
    dk, dm = unc.get('k', 0.2), unc.get('m_r', 0.15)
    delays = unc.get('delay', [case.rig.drive_delay_s, case.rig.drive_delay_s])
    out = []
    for fk, fm, td in itertools.product((1 - dk, 1 + dk), (1 - dm, 1 + dm),
                                        (delays[0], delays[-1])):
        out.append((f'k{fk:.2f}_mr{fm:.2f}_delay{td * 1000:.0f}ms',
                    case.scaled(k=fk, m_r=fm, drive_delay_s=td)))
    out.append(('truth', case.truth()))
    return out


class Evaluator:
    """Open loops of the nominal plant and the corners built once; evaluates a controller."""

    def __init__(self, case, spec=DesignSpec()):
        self.case, self.spec = case, spec
        self.nominal = (case, open_loop(case, case, spec))
        self.corners = [(label, plant, open_loop(plant, case, spec))
                        for label, plant in corner_cases(case)]

    def evaluate(self, k_ss):
        nom, _ = engage_response(self.nominal[1], k_ss, self.case, self.spec)
        corners = {label: engage_response(ol, k_ss, plant, self.spec)[0]
                   for label, plant, ol in self.corners}
        return nom, corners

    def cost(self, p):
        zeta_n, w1, w2 = params_from_vector(p, self.case)
        if not (0.02 < zeta_n < 1.0 and 0.5 * self.case.omega0 < w1 < w2 < 200.0):
            return 1e3
        nom, corners = self.evaluate(controller_ss(self.case, zeta_n, w1, w2))
        ms = [nom] + list(corners.values())
        if not all(m.stable for m in ms):
            return 1e3
        worst = max(m.cycles_to_10pct for m in ms)
        s = self.spec
        pen = (50 * max(0.0, nom.max_stroke / s.stroke_max - 1)
               + 10 * max(0.0, max(m.peak_accel for m in ms) / s.accel_max - 1)
               + 10 * max(0.0, max(m.peak_jerk for m in ms) / s.jerk_max - 1)
               + 20 * max(0.0, worst / s.cycles_max - 1))
        return 0.5 * (nom.cycles_to_10pct + worst) + pen


def params_from_vector(p, case):
    return math.exp(p[0]), case.omega0 * math.exp(p[1]), case.omega0 * math.exp(p[2])


def design(case, spec=DesignSpec(), start=(0.2, 2.0, 6.0), maxiter=300):
    """Tune (zeta_n, w1, w2) on the case; returns a DesignResult."""
    ev = Evaluator(case, spec)
    x0 = [math.log(start[0]), math.log(start[1]), math.log(start[2])]
    res = minimize(ev.cost, x0, method='Nelder-Mead',
                   options=dict(maxiter=maxiter, xatol=1e-3, fatol=1e-3, initial_simplex=None))
    zeta_n, w1, w2 = params_from_vector(res.x, case)
    k_ss = controller_ss(case, zeta_n, w1, w2)
    nom, corners = ev.evaluate(k_ss)
    params = {'zeta_n': zeta_n, 'w1_rad_s': w1, 'w2_rad_s': w2,
              'Kd_m_s_per_N': 2 * zeta_n * case.omega0 / case.k}
    return DesignResult(case.name, params, k_ss, nom, corners, spec,
                        {'method': 'scipy.optimize.minimize Nelder-Mead', 'cost': float(res.fun),
                         'iterations': int(res.nit), 'evaluations': int(res.nfev),
                         'message': str(res.message)})


def higher_mode_record(case, K):
    """The controller file's ``design.higher_modes`` record, with the keys the mu and fixed
    designs write: ``analysis.higher_mode_decay`` (slowest decay of the modes n >= 2 over the
    box; the controller node warns when it is negative), the modes, and ``constrained``
    (False: this design does not constrain them). None for a case with one mode."""
    from .analysis import higher_mode_decay
    hm = higher_mode_decay(case, K)
    if hm is None:
        return None
    return {'modes': [{'n': m.n, 'omega_rad_s': m.omega, 'mass_kg': m.mass, 'zeta': m.zeta}
                      for m in case.modes[1:]], **hm, 'constrained': False}


def to_document(result, case, name=None):
    spec = result.spec
    worst = result.worst
    design_data = {
        'method': 'band-limited derivative of the slosh force tuned on the linear loop '
                  '(slosh_design.first_design)',
        'structure': 'K(s) = Kd s / ((s/w1 + 1)(s/w2 + 1)), Kd = 2 zeta_n omega0 / k',
        'params': result.params,
        'engage': {'state_init': 'zero', 'at': 'force maximum'},
        'spec': {k: (list(v) if isinstance(v, tuple) else v) for k, v in spec.__dict__.items()},
        'stroke_loop': {'omega_rad_s': case.omega0 / spec.stroke_ratio, 'zeta': spec.stroke_zeta},
        'loop_model': {'pade_order': PADE_ORDER, 'loop_delay_s': 1.0 / spec.rate_hz,
                       'plant': 'design model (eqs. 1-3), kinematic hexapod, drive LP + delay; '
                                'estimator with nominal m_r and chain'},
        'nominal': result.nominal.as_dict(),
        'worst_case': worst.as_dict(),
        'corners': {k: v.as_dict() for k, v in result.corners.items()},
        'optimiser': result.optimiser,
        'higher_modes': higher_mode_record(case, result.controller),
    }
    return controller_file.make_document(name or f'first_{case.name}', 'first', case,
                                         result.controller, design=design_data,
                                         provenance={'tool': 'slosh_design.first_design'},
                                         rates=spec.rates)


def main(argv=None):
    parser = argparse.ArgumentParser(prog='first_design', description=__doc__.split('\n')[0])
    parser.add_argument('--case', default='600L', help='plant case name or YAML path')
    parser.add_argument('-o', '--output', help='controller file to write '
                        '(default: the shipped controllers/first_<case>.json)')
    parser.add_argument('--amplitude', type=float, default=DesignSpec.initial_amplitude,
                        help='slosh amplitude at engage (m)')
    parser.add_argument('--stroke-max', type=float, default=DesignSpec.stroke_max,
                        help='nominal stroke bound for that amplitude (m)')
    parser.add_argument('--maxiter', type=int, default=300)
    args = parser.parse_args(argv)
    case = load_case(args.case)
    spec = DesignSpec(initial_amplitude=args.amplitude, stroke_max=args.stroke_max)
    result = design(case, spec, maxiter=args.maxiter)
    out = (Path(args.output) if args.output
           else controller_file.CONTROLLER_DIR / f'first_{case.name}.json')
    controller_file.save(to_document(result, case), out)
    print(format_report(result))
    print(f'wrote {out}')
    return 0


def format_report(result):
    params = ', '.join(f'{k}={v:.5g}' for k, v in result.params.items())
    lines = [f'case {result.case_name}: ' + params,
             f'{"plant":32s} {"cycles":>7s} {"stroke_m":>9s} {"accel":>7s} {"jerk":>7s}']
    rows = [('nominal', result.nominal)] + list(result.corners.items()) + [('worst', result.worst)]
    for label, m in rows:
        lines.append(f'{label:32s} {m.cycles_to_10pct:7.3f} {m.max_stroke:9.4f} '
                     f'{m.peak_accel:7.3f} {m.peak_jerk:7.2f}')
    return '\n'.join(lines)


if __name__ == '__main__':
    sys.exit(main())
