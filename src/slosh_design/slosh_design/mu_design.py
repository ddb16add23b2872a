"""The mu design of a plant case: LFT, D-K iteration, reduction, robustness numbers.

    d = design_mu(load_case('600L'))        # progress lines on stdout
    d.K, d.mu_peak, d.order, d.seconds

The controller input is the slosh-force estimate (N), its output the hexapod acceleration
command (m/s^2), the loop as in ``lft_model`` (with the graph's stroke loop).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import control as ct
import numpy as np

from . import analysis
from .mu_bounds import MuSweep, freqresp, mu_sweep, refine_sweep
from .mu_synthesis import closed_loop, dk_iteration, reduce_controller
from .lft_model import DesignModel, build_design_model
from .weights import PAPER_LIKE, Weights

__all__ = ['MuDesign', 'design_mu']


@dataclass
class MuDesign:
    model: DesignModel
    K_full: ct.StateSpace
    K: ct.StateSpace                 # reduced
    sweep_full: MuSweep           # robust performance, full controller
    sweep: MuSweep                # robust performance, reduced controller
    sweep_rs: MuSweep             # robust stability, reduced controller
    history: list = field(default_factory=list)
    reduction: list = field(default_factory=list)
    seconds: float = 0.0
    higher_modes: dict | None = None   # analysis.higher_mode_decay of the reduced controller

    @property
    def mu_peak(self) -> float:
        return self.sweep.peak

    @property
    def order(self) -> int:
        return self.K.nstates

    def design_data(self) -> dict:
        """Numbers for the controller file's ``design`` section."""
        dm = self.model
        return {
            'method': 'D-K iteration (mixed mu, AB13MD + repeated-real refinement; K step '
                      'slycot sb10ad; D scalings slycot sb10yd), balanced truncation',
            'weights': dm.weights.describe(dm.case.m_s, dm.omega0),
            'uncertainty': {k: (list(v) if isinstance(v, (list, tuple)) else v)
                            for k, v in dm.case.uncertainty.items()},
            'structure': list(dm.structure_rp.labels),
            'stroke_loop_in_design': dm.stroke_loop,
            'higher_modes_in_design': [{'n': m.n, 'omega_rad_s': m.omega, 'mass_kg': m.mass,
                                        'zeta': m.zeta} for m in dm.higher_modes],
            'higher_modes': {**(self.higher_modes or {}), 'constrained': False},
            'mu_peak_full': self.sweep_full.peak,
            'mu_peak': self.sweep.peak,
            'mu_lower': self.sweep.lower_peak,
            'mu_peak_omega_rad_s': self.sweep.peak_omega,
            'mu_rs_peak': self.sweep_rs.peak,
            'robust_stability_margin': 1.0 / self.sweep_rs.peak,
            'order_full': self.K_full.nstates,
            'order': self.K.nstates,
            'reduction': [{'order': int(r.order), 'peak': float(r.peak), 'excess': float(r.excess),
                           'complete': bool(r.complete), 'omega_rad_s': float(r.omega)}
                          for r in self.reduction],
            'iterations': [{'iteration': r.iteration, 'mu_peak': r.mu_peak, 'gamma': r.gamma,
                            'order': r.controller_order, 'dscale_orders': r.dscale_orders}
                           for r in self.history],
            'seconds': self.seconds,
        }


def design_mu(case, weights: Weights = PAPER_LIKE, max_iter: int = 6, max_rise: float = 0.10,
              progress=print, omega=None, higher_modes: bool = False) -> MuDesign:
    """``higher_modes``: design over the case's slosh modes n >= 2 too (``lft_model``). Off by
    default: with them (real k repeated at peaks damped 5e-4) D-K does not get below 1 here
    (600 l: 2.05 -> 1.40, or 1.33 after rises, at 9-11 rad/s; the K step minimises the bound
    with k taken as complex, which is far off at a lightly damped mode), and the design and
    its reduction take minutes instead of seconds. The result reports whether the controller
    keeps the higher modes decaying (:func:`analysis.higher_mode_decay`)."""
    t0 = time.perf_counter()
    say = progress or (lambda s: None)
    dm = build_design_model(case, weights, higher_modes=higher_modes)
    omega = dm.omega_grid() if omega is None else np.asarray(omega)
    say(f'mu design {case.name}: omega0 {case.omega0:.3f} rad/s, plant order '
        f'{dm.P().nstates}, structure {dm.structure_rp.labels}')
    res = dk_iteration(dm.P(), dm.structure_rp, dm.nmeas, dm.ncon, omega, max_iter=max_iter,
                       progress=progress)
    say(f'balanced truncation of the order-{res.K.nstates} controller (peak mu may rise by '
        f'{100 * max_rise:.0f} %{", and stay below 1" if res.sweep.peak < 1 else ""})')
    P = dm.P()
    n = dm.structure.n
    # the D-K sweeps are split bounds: refine the full controller's peak for the report
    full = refine_sweep(freqresp(closed_loop(P, res.K, 1, 1), omega), dm.structure_rp, res.sweep)
    Kr, sw, table = reduce_controller(P, res.K, dm.structure_rp, dm.nmeas, dm.ncon, omega,
                                      max_rise=max_rise, reference=res.sweep,
                                      progress=progress, lower_at=3,
                                      max_peak=1.0 if res.sweep.peak < 1 else None)
    R = freqresp(closed_loop(P, Kr, 1, 1), omega)
    rs = mu_sweep(R[:n, :n], dm.structure, omega, lower_at=3)
    hm = analysis.higher_mode_decay(case, Kr)
    d = MuDesign(dm, res.K, ct.ss(Kr), full, sw, rs, res.history, table,
                 time.perf_counter() - t0, hm)
    say(f'mu {case.name}: peak {sw.peak:.4f} (lower bound {sw.lower_peak:.4f}) at '
        f'{sw.peak_omega:.3g} rad/s, full order {res.K.nstates}: {full.peak:.4f}; robust '
        f'stability mu {rs.peak:.4f} (margin {1 / rs.peak:.2f}); order {Kr.nstates}; '
        f'{d.seconds:.1f} s')
    if hm is not None:
        say(analysis.describe_higher_modes(hm) + ('' if dm.higher_modes else
                                                  ' (they are not in the design model)'))
    return d
