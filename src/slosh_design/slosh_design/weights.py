"""Performance weights of the slosh design, relative to the slosh frequency omega0.

After the paper (section "Weighting functions"): a disturbance weight ``W_d`` on the relative
velocity Delta' with its corner ``omega_d`` near ``omega0 / 2``, a control-effort weight ``W_c``
rising from ``omega_c = omega_d + d`` (roll-off), and a measurement-noise scale. Frequencies
are multiples of omega0 and gains multiples of the slosh mass, so that a new fill level or
tank needs only a new case file.

- ``W_d(s) = K_d * omega_d / (s + omega_d)`` in N/(m/s), ``|W_d(j omega0)| = 2 zeta_t m_s omega0``:
  for the closed loop ``|W_d T_{F_d -> Delta'}| <= 1`` at the resonance means a damping ratio of
  at least ``zeta_t`` (``|T| = 1 / (2 zeta m_s omega0)`` at the peak of a damped oscillator).
- ``W_c(s) = (m_s / effort_margin) (1 + s/omega_c) / (1 + s/(rolloff_ratio omega_c))
  * ((s + omega_l) / (s + omega_l / g))^q``, ``g = stroke_gain^(1/q)``, in kg: near the
  resonance the hexapod has to take up the disturbance, ``|u / F_d| ~ 1/m_s``; the margin
  leaves room for that. Above ``omega_c`` the weight rises at 20 dB/decade (roll-off); below
  ``omega_l`` it rises at ``20 q`` dB/decade up to ``stroke_gain`` times its mid-band value,
  because low-frequency acceleration costs stroke, ``x = a / omega^2`` (``q = 2`` follows that
  law), and a controller gain at low frequency only feeds the rigid-mass residual back
  (positive feedback on ``-m_s a``).

  The defaults ``q = 2``, ``stroke_gain = 100``, ``omega_l = 0.8 omega0``: a weaker rise lets
  D-K return controllers with a DC gain and slow poles, whose cold-start transient at engage
  drifts the hexapod towards the end of its stroke (docs/history.md).
- noise ``n`` in N, scaled by ``noise`` (load-cell noise after the sensor low-pass).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import control as ct
import numpy as np

__all__ = ['Weights', 'PAPER_LIKE']


@dataclass(frozen=True)
class Weights:
    zeta_target: float = 0.06         # damping ratio at which |W_d T| = 1 at omega0
    disturbance_corner: float = 0.5   # omega_d / omega0 (paper: 2.2 / 4.4)
    rolloff_distance: float = 4.5     # (omega_c - omega_d) / omega0 (paper: d = 20 rad/s at 4.4)
    effort_margin: float = 5.0        # W_c(mid band) = m_s / effort_margin
    rolloff_ratio: float = 100.0      # W_c(inf) / W_c(mid band)
    stroke_corner: float = 0.8        # omega_l / omega0: below it W_c rises (stroke ~ a / w^2)
    stroke_gain: float = 100.0        # W_c(0) / W_c(mid band)
    stroke_order: int = 2             # rise below omega_l: 20 dB/decade per order
    noise: float = 0.3                # N, measurement noise scale (load cells after averaging)

    def __post_init__(self):
        for k, v in asdict(self).items():
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) \
                    or not (np.isfinite(v) and v > 0):
                raise ValueError(f'weight parameter {k} must be positive and finite, got {v!r}')
        if self.stroke_order not in (1, 2):
            raise ValueError(f'weight parameter stroke_order must be 1 or 2, got '
                             f'{self.stroke_order!r}')

    def omega_d(self, omega0: float) -> float:
        return self.disturbance_corner * omega0

    def omega_c(self, omega0: float) -> float:
        return (self.disturbance_corner + self.rolloff_distance) * omega0

    def W_d(self, m_s: float, omega0: float) -> ct.TransferFunction:
        wd = self.omega_d(omega0)
        K = 2.0 * self.zeta_target * m_s * omega0 * np.hypot(1.0, omega0 / wd)
        return ct.tf([K * wd], [1.0, wd])

    def W_c(self, m_s: float, omega0: float) -> ct.TransferFunction:
        wc = self.omega_c(omega0)
        wl = self.stroke_corner * omega0
        K = m_s / self.effort_margin
        rolloff = ct.tf([K / wc, K], [1.0 / (self.rolloff_ratio * wc), 1.0])
        q = self.stroke_order
        per = self.stroke_gain ** (1.0 / q)       # W_c(0) / W_c(mid band) = stroke_gain
        stroke = ct.tf([1.0, wl], [1.0, wl / per]) ** q
        return rolloff * stroke

    def as_dict(self) -> dict:
        return asdict(self)

    def describe(self, m_s: float, omega0: float) -> dict:
        """The weights as numbers for a controller file (rad/s, N, kg)."""
        return {**self.as_dict(), 'omega_d_rad_s': self.omega_d(omega0),
                'omega_c_rad_s': self.omega_c(omega0),
                'W_d': _tf_dict(self.W_d(m_s, omega0)), 'W_c': _tf_dict(self.W_c(m_s, omega0))}


def _tf_dict(tf):
    return {'num': [float(x) for x in np.ravel(tf.num[0][0])],
            'den': [float(x) for x in np.ravel(tf.den[0][0])]}


PAPER_LIKE = Weights()
