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

__all__ = ['MuDesign', 'Shaping', 'design_mu']


@dataclass(frozen=True)
class Shaping:
    """Fixed filter ``F`` in series with the synthesised ``K0`` (the file's controller is
    ``K = F K0``); it sits in the generalised plant between ``K0``'s output and the command
    ``u`` that the effort weight and the loop see, so D-K designs ``K0`` for the loop with it.

    - ``washout`` (``w_h / omega0``, 0: none): ``F = s / (s + w_h)``, an exact zero at DC. The
      effort weight only makes the DC gain small (1e-4 (m/s^2)/N with the defaults); a force
      offset times that walks the platform against the stroke loop. With the zero it cannot.
      ``washout_order`` 2: ``(s / (s + w_h))^2``, a double zero: the platform position is then
      ``x = K y / s^2`` without an integrator, so a sine switched on at any phase leaves no
      offset of the position (with one zero the velocity integrates the switch-on transient
      and the platform swings once to the side by about the damping motion's amplitude).
    - ``lead`` (``w_l / omega0``, 0: none) and ``lead_ratio`` ``r``: a lead section
      ``(s / w_l r^-1/2 + 1) / (s / (w_l r^1/2) + 1)``, maximum phase ``asin((r-1)/(r+1))`` at
      ``w_l``: it fixes the controller's phase at the higher slosh modes (the first mode's
      phase K0 restores).
    - ``notches``: ``(r, zeta_z, zeta_p)`` each, a band-stop
      ``(s^2 + 2 zeta_z w s + w^2) / (s^2 + 2 zeta_p w s + w^2)`` at ``w = r omega0``, depth
      ``zeta_z / zeta_p``: at the higher slosh modes (1.7-2.8 omega0 over the k range) the loop
      gain must be small, as their own damping (5e-4) leaves no room for a phase error.
    """

    washout: float = 0.0
    washout_order: int = 1
    lead: float = 0.0
    lead_ratio: float = 4.0
    notches: tuple = ()

    def tf(self, omega0: float) -> ct.TransferFunction | None:
        F = None
        if self.washout > 0:
            wh = self.washout * omega0
            F = ct.tf([1.0, 0.0], [1.0, wh]) ** int(self.washout_order)
        if self.lead > 0:
            wl, r = self.lead * omega0, float(self.lead_ratio)
            L = ct.tf([1.0 / (wl / np.sqrt(r)), 1.0], [1.0 / (wl * np.sqrt(r)), 1.0])
            F = L if F is None else F * L
        for r, zz, zp in self.notches:
            w = float(r) * omega0
            N = ct.tf([1.0, 2.0 * float(zz) * w, w * w], [1.0, 2.0 * float(zp) * w, w * w])
            F = N if F is None else F * N
        return F

    def synthesised_part(self, K, omega0: float) -> ct.StateSpace:
        """``K0`` with ``K = F K0`` for a controller ``K`` that contains this filter (D-K's warm
        start from a shipped file); ValueError if ``K / F`` is not a stable K0."""
        K = ct.ss(K)
        F = self.tf(omega0)
        if F is None:
            return K
        # a file's zeros at s = 0 are spread by ~1e-6 in its balanced realisation: cancel them
        # with F's poles up to 1e-4 rad/s, then check that F K0 is K
        K0 = ct.ss(ct.minreal(ct.tf(K) / F, 1e-4, verbose=False))
        w = omega0 * np.array([0.05, 0.5, 1.0, 2.0, 10.0])
        want = np.array([complex(ct.evalfr(K, 1j * x)) for x in w])
        got = np.array([complex(ct.evalfr(K0, 1j * x) * ct.evalfr(F, 1j * x)) for x in w])
        # a pole of F^-1 that K did not cancel stays at s = 0 (to rounding): refuse it
        if K0.nstates and np.max(np.linalg.eigvals(K0.A).real) >= -1e-6 * omega0 or \
                not np.allclose(got, want, rtol=1e-3, atol=1e-9 * np.abs(want).max()):
            raise ValueError(f'K does not contain the shaping filter {self.as_dict()} '
                             '(K / F is not a stable K0)')
        return K0

    def as_dict(self) -> dict:
        return {'washout': self.washout, 'washout_order': self.washout_order, 'lead': self.lead,
                'lead_ratio': self.lead_ratio,
                'notches': [list(map(float, n)) for n in self.notches]}

    @staticmethod
    def parse_notch(text: str) -> tuple:
        """``R:ZZ:ZP`` (ratio to omega0, zero and pole damping) as a notch tuple."""
        try:
            r, zz, zp = (float(x) for x in text.split(':'))
        except ValueError:
            raise ValueError(f'--notch {text!r}: expected R:ZETA_Z:ZETA_P') from None
        if not (r > 0 and zp > 0 and 0 <= zz < zp):
            raise ValueError(f'--notch {text!r}: need R > 0, 0 <= ZETA_Z < ZETA_P')
        return (r, zz, zp)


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
    shaping: Shaping = Shaping()
    K0: ct.StateSpace | None = None     # the synthesised part (reduced), K = F K0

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
            'higher_modes_design_zeta': dm.higher_mode_zeta,
            'shaping': self.shaping.as_dict(),
            'synthesised_order': None if self.K0 is None else self.K0.nstates,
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
              progress=print, omega=None, higher_modes: bool = False,
              higher_mode_zeta: float | None = None, shaping: Shaping = Shaping(),
              initial: ct.StateSpace | None = None) -> MuDesign:
    """``higher_modes``: design over the case's slosh modes n >= 2 too (``lft_model``). With
    their own damping (5e-4, real k repeated at the peaks) D-K does not get below 1 (600 l:
    2.05 -> 1.40 at 9-11 rad/s; the K step takes k as complex, which is far off at a lightly
    damped mode). ``higher_mode_zeta``: the damping ratio the design model gives them instead
    (e.g. 0.05): the loop must still not destabilise them over the k range, the bound is not
    dominated by their peaks. ``shaping``: the fixed filter ``F`` of :class:`Shaping` in the
    synthesis plant, the controller is ``F K0``. The result reports whether the controller
    keeps the case's higher modes (true damping) decaying (:func:`analysis.higher_mode_decay`).
    ``initial``: the synthesised part ``K0`` to start D-K from (``dk_iteration``'s warm start;
    with a shaping filter, the controller is ``F initial`` at the start)."""
    t0 = time.perf_counter()
    say = progress or (lambda s: None)
    hm_on = higher_modes or higher_mode_zeta is not None
    dm = build_design_model(case, weights, higher_modes=hm_on, higher_mode_zeta=higher_mode_zeta)
    omega = dm.omega_grid() if omega is None else np.asarray(omega)
    F = shaping.tf(case.omega0)
    P = dm.P() if F is None else build_design_model(
        case, weights, higher_modes=hm_on, higher_mode_zeta=higher_mode_zeta, shaping=F).P()
    say(f'mu design {case.name}: omega0 {case.omega0:.3f} rad/s, plant order '
        f'{P.nstates}, structure {dm.structure_rp.labels}'
        + (f', shaping {shaping.as_dict()}' if F is not None else ''))
    res = dk_iteration(P, dm.structure_rp, dm.nmeas, dm.ncon, omega, max_iter=max_iter,
                       progress=progress, initial=initial)
    say(f'balanced truncation of the order-{res.K.nstates} controller (peak mu may rise by '
        f'{100 * max_rise:.0f} %{", and stay below 1" if res.sweep.peak < 1 else ""})')
    n = dm.structure.n
    # the D-K sweeps are split bounds: refine the full controller's peak for the report
    full = refine_sweep(freqresp(closed_loop(P, res.K, 1, 1), omega), dm.structure_rp, res.sweep)
    Kr, sw, table = reduce_controller(P, res.K, dm.structure_rp, dm.nmeas, dm.ncon, omega,
                                      max_rise=max_rise, reference=res.sweep,
                                      progress=progress, lower_at=3,
                                      max_peak=1.0 if res.sweep.peak < 1 else None)
    R = freqresp(closed_loop(P, Kr, 1, 1), omega)
    if dm.higher_modes:
        # with the modes n >= 2 (k repeated three times) AB13MD stalls on the robust-stability
        # problem below ~0.3 omega0 (minutes per point); there the robust-performance bound,
        # never below the robust-stability one, stands in for it
        hi = omega >= 0.3 * case.omega0
        rs_hi = mu_sweep(R[:n, :n, hi], dm.structure, omega[hi], lower_at=3)
        up = np.where(hi, 0.0, sw.upper)
        up[hi] = rs_hi.upper
        dd, gg = np.ones((dm.structure.n, len(omega))), np.zeros((dm.structure.n, len(omega)))
        dd[:, hi], gg[:, hi] = rs_hi.d, rs_hi.g
        low = None
        if rs_hi.lower is not None:
            low = np.full(len(omega), np.nan)
            low[hi] = rs_hi.lower
        rs = MuSweep(omega, up, dd, gg, low)
    else:
        rs = mu_sweep(R[:n, :n], dm.structure, omega, lower_at=3)
    K0 = ct.ss(Kr)
    K = K0 if F is None else ct.ss(ct.series(K0, ct.ss(F)))
    K_full = res.K if F is None else ct.ss(ct.series(ct.ss(res.K), ct.ss(F)))
    hm = analysis.higher_mode_decay(case, K)
    d = MuDesign(dm, K_full, K, full, sw, rs, res.history, table,
                 time.perf_counter() - t0, hm, shaping, K0)
    say(f'mu {case.name}: peak {sw.peak:.4f} (lower bound {sw.lower_peak:.4f}) at '
        f'{sw.peak_omega:.3g} rad/s, full order {res.K.nstates}: {full.peak:.4f}; robust '
        f'stability mu {rs.peak:.4f} (margin {1 / rs.peak:.2f}); order {K.nstates} '
        f'({Kr.nstates} synthesised); {d.seconds:.1f} s')
    if hm is not None:
        say(analysis.describe_higher_modes(hm) + ('' if dm.higher_modes else
                                                  ' (they are not in the design model)'))
    return d
