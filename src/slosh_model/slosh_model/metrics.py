"""The damping metrics, one implementation for every caller (recorded runs, batch simulation,
design): the open-loop period from zero crossings, the settling time after engage and the
headline figure, cycles to 10 % of the amplitude at engage.

Settling is measured on a sampled amplitude record: the time from ``t_start`` after which the
amplitude stays below ``fraction`` times the reference (its value at ``t_start`` unless given),
the final downward crossing located by linear interpolation between the two samples around it.

Convention for "not below the bound within the record": the time and the cycles are
``math.inf`` (larger than any bound, so a check ``cycles <= 3`` fails, and it sorts last in
statistics), and :class:`Settling` carries ``settled = False`` with the reason. ``nan`` means
"not defined": no sample at or after ``t_start``, or no period (fewer than two crossings).
"""
import math
from typing import NamedTuple

import numpy as np

NOT_SETTLED = math.inf
# the amplitude cycles_to_10pct follows in the batch simulation: every mode's energy; the first
# mode's; that of the modes with a horizontal force (the ones the platform's x motion drives and
# the x force shows; a real tank's other modes are filled only by the nonlinear coupling with
# the first, at twice its frequency, and no x-axis controller reaches them but through it)
AMPLITUDE_METRICS = ('energy', 'first_mode', 'x_coupled')
REASON_ABOVE_AT_END = 'still above the bound at the end of the record'
REASON_NO_SAMPLES = 'no sample at or after the start'


class Settling(NamedTuple):
    """Result of :func:`settling_time`."""
    time: float        # s after t_start; NOT_SETTLED (inf) or nan, see ``reason``
    reference: float   # the amplitude the fraction refers to
    reason: str = ''   # '' when settled

    @property
    def settled(self):
        return math.isfinite(self.time)


def period_from_crossings(t, x):
    """Mean period of an oscillation from its upward zero crossings (linear interpolation);
    nan with fewer than two crossings."""
    t, x = np.asarray(t, float), np.asarray(x, float)
    if x.size < 2:
        return math.nan
    x = x - np.mean(x)
    idx = np.nonzero((x[:-1] < 0) & (x[1:] >= 0))[0]
    if len(idx) < 2:
        return math.nan
    tc = t[idx] - x[idx] * (t[idx + 1] - t[idx]) / (x[idx + 1] - x[idx])
    return float((tc[-1] - tc[0]) / (len(tc) - 1))


def settling_time(t, amplitude, t_start, fraction=0.1, reference=None):
    """Time after ``t_start`` from which ``amplitude`` stays below ``fraction * reference``
    (reference: the amplitude interpolated at ``t_start`` unless given). 0 if it is below from
    the start; see the module docstring for inf and nan."""
    t, a = np.asarray(t, float), np.asarray(amplitude, float)
    after = t >= t_start
    if not after.any():
        return Settling(math.nan, math.nan, REASON_NO_SAMPLES)
    a0 = float(np.interp(t_start, t, a)) if reference is None else float(reference)
    level = fraction * a0
    above = np.nonzero(after & (a >= level))[0]
    if len(above) == 0:
        return Settling(0.0, a0)
    i = above[-1]
    if i == len(t) - 1:
        return Settling(NOT_SETTLED, a0, REASON_ABOVE_AT_END)
    crossing = interpolated_crossing(t[i], a[i], t[i + 1], a[i + 1], level)
    return Settling(max(float(crossing) - t_start, 0.0), a0)


def interpolated_crossing(t_above, a_above, t_below, a_below, level):
    """Where the straight line from the last sample at or above ``level`` to the next one (below
    it) crosses ``level``: the settling instant of :func:`settling_time`, also for callers that
    keep only those two samples (the vectorised batch simulation). Works on arrays too."""
    return t_above + (a_above - level) / (a_above - a_below) * (t_below - t_above)


def cycles_to_fraction(t, amplitude, t_start, period, fraction=0.1, reference=None):
    """:func:`settling_time` in periods of ``period`` (s): inf if not settled within the
    record, nan if undefined (no samples after ``t_start``, or ``period`` nan)."""
    return settling_time(t, amplitude, t_start, fraction, reference).time / period
