"""The paper's uncertain LFT of the slosh loop, built from a PlantCase.

Signals (SI): ``u`` hexapod acceleration command (m/s^2, the controller output), ``y`` the slosh
force estimate (N, the controller input), ``F_d`` the auxiliary disturbance force on the slosh
mass (N), ``n`` measurement noise (N, before scaling by ``Weights.noise``)::

  u -> stroke loop (u_app = u - w_s^2 x_c - 2 z_s w_s v_c, x_c'' = u_app) -> u_app
  u_app -> LP_drive -> v -> (1 + W_a(s) Delta_2) -> Pade2(T), T uncertain (Delta_5) -> a_h
  slosh:  m_s Delta'' = -k Delta - c Delta' - m_s a_h + F_d,  k uncertain (Delta_1)
          F_slosh = k Delta + c Delta'
  force:  F_s = m_r a_h - F_slosh,  m_r uncertain (Delta_3)
  sensor: F_meas = (1 + W_s(s) Delta_4) LP_sensor F_s + noise * n
  estimator: y = m_r0 * LP_sensor * Pade2(T0) * v - F_meas

The estimator subtracts the rigid force its nominal actuation model predicts; what stays in
``y`` besides the slosh force is the residual of m_r and actuator mismatch -- the way m_r enters
as an uncertain real parameter (the paper's Delta_3). At nominal values ``y = LP_sensor F_slosh
- noise n``.

``W_a``, ``W_s``: the case's magnitudes at high frequency, a quarter of it at low frequency,
rising at the drive / sensor bandwidth (:class:`UncertaintyShape`).

Performance outputs: ``e_d = W_d Delta'`` and ``e_c = W_c u`` (weights.py).

The delay is normalised geometrically (``T = g (1 + r delta) / (1 - r delta)``, see
``uncertain.UReal``) and appears twice (a repeated real scalar) in the second-order Pade: the
mu bounds of ``mu_bounds.py`` handle the repetition (AB13MD on split scalars, then full D and G
on the repeated block).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import control as ct
import numpy as np

from .uncertain import MuStructure, UComplex, UReal, USys, ucomplex, uconnect, udelay, ureal
from .weights import PAPER_LIKE, Weights

__all__ = ['DesignModel', 'build_design_model', 'UncertaintyShape', 'multiplicative_weight',
           'uncertain_blocks', 'PERF_INPUTS', 'PERF_OUTPUTS']

PERF_INPUTS = ['n', 'F_d']
PERF_OUTPUTS = ['e_d', 'e_c']
PHYSICAL_OUTPUTS = ['Delta', 'Delta_dot', 'a_h', 'F_slosh', 'F_meas', 'u_app', 'y']


def _lp(hz: float, inp: str, out: str) -> ct.StateSpace:
    w = 2 * np.pi * hz
    return ct.ss(ct.tf([w], [1.0, w]), inputs=[inp], outputs=[out])


def _gain(g: float, inp: str, out: str) -> ct.StateSpace:
    return ct.ss(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), [[float(g)]],
                 inputs=[inp], outputs=[out])


def uncertain_blocks(case) -> dict:
    """The uncertain parameters of a case: dict name -> UReal / UComplex, plus the complex
    weights ``W_a``, ``W_s``."""
    unc = case.uncertainty
    try:
        dmin, dmax = (float(x) for x in unc['delay'])
        blocks = {
            'k': UReal.relative('k', case.k, float(unc['k'])),
            'm_r': UReal.relative('m_r', case.m_r, float(unc['m_r'])),
            'delay': UReal('delay', case.rig.drive_delay_s, dmin, dmax, mapping='geometric'),
            'actuator': UComplex('actuator'),
            'sensor': UComplex('sensor'),
        }
        W_a, W_s = float(unc['actuator']), float(unc['sensor'])
    except KeyError as err:
        raise ValueError(f'case {case.name}: uncertainty needs k, m_r, delay, actuator, sensor; '
                         f'missing {err}') from None
    if not dmin <= case.rig.drive_delay_s <= dmax:
        raise ValueError(f'case {case.name}: nominal delay {case.rig.drive_delay_s} s outside '
                         f'the uncertainty range [{dmin}, {dmax}]')
    return blocks, W_a, W_s


@dataclass
class DesignModel:
    """The uncertain loop of one case with its weights."""

    case: object
    weights: Weights
    generalized: USys            # inputs [n, F_d, u], outputs [e_d, e_c, y]
    physical: USys               # inputs [n, F_d, u], outputs PHYSICAL_OUTPUTS (unweighted)
    blocks: dict = field(default_factory=dict)
    stroke_loop: bool = True
    higher_modes: tuple = ()     # the case's modes n >= 2 that are in the model (SloshMode)
    higher_mode_zeta: float | None = None   # their damping in the model (None: the case's)

    nmeas: int = 1
    ncon: int = 1

    @property
    def omega0(self) -> float:
        return self.case.omega0

    @property
    def structure(self) -> MuStructure:
        """Uncertainty blocks only (robust stability)."""
        return self.generalized.mu_structure()

    @property
    def structure_rp(self) -> MuStructure:
        """Uncertainty blocks plus the 2x2 full complex performance block."""
        return self.structure.append(MuStructure.performance(len(PERF_INPUTS)))

    def P(self) -> ct.StateSpace:
        """Partitioned plant for synthesis/analysis: inputs [w (Delta), n, F_d, u], outputs
        [z (Delta), e_d, e_c, y]."""
        return self.generalized.M

    def omega_grid(self, n: int = 60, dense: int = 15) -> np.ndarray:
        """Frequency grid (rad/s): 0.02 .. 200 omega0 log-spaced, denser around omega0, plus
        one point near DC (1e-4 omega0: the weights' low-frequency end, where the loop is
        quasi-static).

        Nothing between 1e-4 and 0.02 omega0: there mu is flat (the delay's real scalars sit
        decoupled at their Moebius pole ``r``), and AB13MD is very slow in that band, where
        those nearly real, nearly decoupled scalars drive its G scaling towards infinity."""
        w0 = self.omega0
        base = np.logspace(np.log10(0.02 * w0), np.log10(200 * w0), n)
        near = [w0 * np.linspace(0.7, 1.4, dense)]
        # higher modes: their lightly damped peak moves with k over about +-10 %
        near += [m.omega * np.linspace(0.85, 1.15, 9) for m in self.higher_modes]
        return np.unique(np.concatenate([[1e-4 * w0], base] + near))

    def plant_sample(self, values=None) -> ct.StateSpace:
        """Physical plant at given uncertain values (missing: nominal)."""
        return self.physical.sample(values or {})

    def loop_plant(self, values=None) -> ct.StateSpace:
        """The SISO channel the controller closes, force estimate ``y`` <- command ``u``, of
        the physical plant at given uncertain values (missing: nominal)."""
        G = self.plant_sample(values)
        return G[G.output_labels.index('y'), G.input_labels.index('u')]


def multiplicative_weight(high: float, corner_rad_s: float,
                          low_ratio: float) -> ct.TransferFunction:
    """``W(s) = high (s + low_ratio corner) / (s + corner)``: relative error ``low_ratio * high``
    at low frequency rising to ``high`` above ``corner`` (unmodelled dynamics of a chain of
    that bandwidth)."""
    return ct.tf([high, high * low_ratio * corner_rad_s], [1.0, corner_rad_s])


@dataclass(frozen=True)
class UncertaintyShape:
    """Frequency shape of the complex weights: the case file gives their high-frequency
    magnitude (``uncertainty.actuator`` / ``.sensor``); at low frequency the relative error is
    ``low_ratio`` times that, the rise sits at the drive / sensor bandwidth."""

    low_ratio: float = 0.25


def stroke_loop_parts(omega: float, zeta: float, inp: str = 'u', out: str = 'u_app'):
    """The outer stroke loop of the graph around the controller's command: the bridge
    integrates the applied acceleration to the setpoint (x_c, v_c), the stroke loop adds
    ``-(omega^2 x_c + 2 zeta omega v_c)``. From command to applied acceleration this is the
    high-pass ``s^2 / (s^2 + 2 zeta omega s + omega^2)``."""
    integ = ct.ss([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], np.eye(2), np.zeros((2, 1)),
                  inputs=[out], outputs=['x_c', 'v_c'], states=['x_c', 'v_c'], name='setpoint')
    law = ct.ss(np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((1, 0)),
                [[-omega ** 2, -2.0 * zeta * omega]], inputs=['x_c', 'v_c'], outputs=['a_s'])
    total = ct.summing_junction([inp, 'a_s'], out)
    return [integ, law, total]


def higher_mode_parts(case, k_block, zeta=None):
    """The case's slosh modes n >= 2 as parts of the loop: each a mass ``m_n`` on a spring
    ``k_n = m_n w_n^2`` and damper ``2 zeta_n w_n m_n``, driven by ``a_h``. The springs scale
    with the first mode's uncertain k (one Dodge formula, one error: the parameter repeats).
    Output ``F_hm`` is what the modes add to the measured force: the rigid mass ``m_r`` of the
    case counts their masses as rigid, so mode n adds ``m_n Delta_n'' = -(m_n a_h + F_n)`` to
    ``F_s`` (``F_n`` its spring and damper force on the tank); ``F_s = m_r a_h - F_slosh -
    F_hm``. Far below ``w_n`` the mode moves with the tank (adds nothing), far above it stays
    behind (the estimate sees ``+m_n a_h``)."""
    parts, names = [], []
    for md in case.modes[1:]:
        n, m, w = md.n, md.mass, md.omega
        c_n = 2.0 * (md.zeta if zeta is None else float(zeta)) * w * m
        # state [Delta_n, Delta_n']: m Delta_n'' = -F_k - c_n Delta_n' - m a_h
        parts.append(ct.ss([[0.0, 1.0], [0.0, -c_n / m]], [[0.0, 0.0], [-1.0, -1.0 / m]],
                           [[1.0, 0.0], [0.0, c_n]], [[0.0, 0.0], [m, 1.0]],
                           inputs=['a_h', f'F_k{n}'], outputs=[f'Delta{n}', f'F_hm{n}'],
                           states=[f'Delta{n}', f'Delta{n}_dot'], name=f'slosh{n}'))
        parts.append(ureal(k_block, f'Delta{n}', f'kD{n}'))
        parts.append(_gain(m * w * w / case.k, f'kD{n}', f'F_k{n}'))
        names.append(f'F_hm{n}')
    if names:
        parts.append(ct.summing_junction(names, 'F_hm'))
    return parts


def build_design_model(case, weights: Weights = PAPER_LIKE,
                       shape: UncertaintyShape = UncertaintyShape(),
                       stroke_loop: bool = True, higher_modes: bool = False,
                       higher_mode_zeta: float | None = None, shaping=None) -> DesignModel:
    """The uncertain loop of ``case``. ``stroke_loop``: include the graph's outer stroke loop
    (``slosh_controller.stroke_loop`` defaults, omega0 / 10, critically damped) between the
    controller's command ``u`` and the applied acceleration ``u_app``, which the estimator and
    the drive see; the controller is then designed for the loop it runs in.

    ``higher_modes``: put the case's slosh modes n >= 2 into the loop (:func:`higher_mode_parts`),
    for analysis (does a controller keep them decaying?) and for trying designs over them. They
    have no performance output; a controller only has to keep them stable over the k range, by
    its phase at 1.9-2.5 omega0 (their loop gain at the ~5e-4 damped peak is far above 1).
    ``higher_mode_zeta``: their damping ratio in the model instead of the case's (a design
    model: the synthesis sees the modes and their phase without their razor-thin peaks).

    ``shaping``: a fixed filter ``F`` (transfer function) between the synthesised controller's
    output ``u`` and the loop (``u_f = F u`` drives the stroke loop and the drive); the effort
    weight stays on ``u``, so the synthesis problem keeps its regularity (an ``F`` with a zero at
    DC on the weighted channel would put a zero of ``P12`` on the imaginary axis). The model of
    such a design is for synthesis only: the file's controller is ``F K0``, to be analysed on
    the unshaped model."""
    if higher_mode_zeta is not None and not (np.isfinite(higher_mode_zeta)
                                             and 0 < higher_mode_zeta < 1):
        raise ValueError(f'higher_mode_zeta must be in (0, 1), got {higher_mode_zeta!r}')
    blocks, W_a, W_s = uncertain_blocks(case)
    rig = case.rig
    m_s, c = case.m_s, case.c
    m_r0 = case.m_r
    wa = ct.ss(multiplicative_weight(W_a, 2 * np.pi * rig.drive_bandwidth_hz, shape.low_ratio))
    ws = ct.ss(multiplicative_weight(W_s, 2 * np.pi * rig.sensor_bandwidth_hz, shape.low_ratio))

    # actuation chain: drive low-pass, complex multiplicative uncertainty, uncertain delay
    u_in = 'u' if shaping is None else 'u_f'
    if stroke_loop:
        from slosh_controller.stroke_loop import DEFAULT_RATIO, DEFAULT_ZETA
        outer = stroke_loop_parts(case.omega0 / DEFAULT_RATIO, DEFAULT_ZETA, u_in, 'u_app')
    else:
        outer = [_gain(1.0, u_in, 'u_app')]
    if shaping is not None:
        outer.append(ct.ss(shaping, inputs=['u'], outputs=['u_f']))
    lp_drive = _lp(rig.drive_bandwidth_hz, 'u_app', 'v')
    act = (1 + wa * ucomplex(blocks['actuator'])).relabel(inputs=['v'], outputs=['v2'])
    delay = udelay(blocks['delay'], 2, 'v2', 'a_h')
    num0, den0 = ct.pade(rig.drive_delay_s, 2)
    delay0 = ct.ss(ct.tf(num0, den0), inputs=['v'], outputs=['a0'])

    # slosh DEQ, state [Delta, Delta']: m_s Delta'' = -F_k - c Delta' - m_s a_h + F_d
    deq = ct.ss([[0.0, 1.0], [0.0, -c / m_s]],
                [[0.0, 0.0, 0.0], [-1.0, 1.0 / m_s, -1.0 / m_s]],
                np.eye(2), np.zeros((2, 3)),
                inputs=['a_h', 'F_d', 'F_k'], outputs=['Delta', 'Delta_dot'],
                states=['Delta', 'Delta_dot'], name='slosh')
    spring = ureal(blocks['k'], 'Delta', 'F_k')
    damper = _gain(c, 'Delta_dot', 'F_c')
    f_slosh = ct.summing_junction(['F_k', 'F_c'], 'F_slosh')

    # force measurement and estimator
    rigid = ureal(blocks['m_r'], 'a_h', 'F_rig')
    hm = higher_mode_parts(case, blocks['k'], higher_mode_zeta) if higher_modes else []
    f_true = ct.summing_junction(['F_rig', '-F_slosh'] + (['-F_hm'] if hm else []), 'F_s')
    sensor = ((1 + ws * ucomplex(blocks['sensor'])) *
              _lp(rig.sensor_bandwidth_hz, 'F_s', 'F_lp')).relabel(inputs=['F_s'], outputs=['F_lp'])
    noise = _gain(weights.noise, 'n', 'n_N')
    f_meas = ct.summing_junction(['F_lp', 'n_N'], 'F_meas')
    model = ct.ss(m_r0 * ct.tf(*_lp_coeffs(rig.sensor_bandwidth_hz)), inputs=['a0'],
                  outputs=['F_model'])
    estimate = ct.summing_junction(['F_model', '-F_meas'], 'y')

    # performance weights
    wd = ct.ss(weights.W_d(m_s, case.omega0), inputs=['Delta_dot'], outputs=['e_d'])
    wc = ct.ss(weights.W_c(m_s, case.omega0), inputs=['u'], outputs=['e_c'])

    parts = outer + [lp_drive, act, delay, delay0, deq, spring, damper, f_slosh, rigid, f_true,
                     sensor, noise, f_meas, model, estimate] + hm
    inputs = PERF_INPUTS + ['u']
    generalized = uconnect(parts + [wd, wc], inputs, PERF_OUTPUTS + ['y'])
    physical = uconnect(parts, inputs, PHYSICAL_OUTPUTS + (['x_c'] if stroke_loop else []))
    return DesignModel(case, weights, generalized, physical, blocks, stroke_loop=stroke_loop,
                       higher_modes=tuple(case.modes[1:]) if hm else (),
                       higher_mode_zeta=higher_mode_zeta if hm else None)


def _lp_coeffs(hz):
    w = 2 * np.pi * hz
    return [w], [1.0, w]
