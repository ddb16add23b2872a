"""How much CPU the host left the machine during a run: steal time from /proc/stat.

On a VM the hypervisor can take CPU away ("steal"); the graph then misses its real-time
deadlines (wrench gaps, docs/history.md) and a damping figure measured in that window says more
about the host than about the controller. Runs record the steal so that a figure can be judged,
and the end-to-end tests can tell a slow host from a broken graph. Linux only; elsewhere the
fraction is None.
"""
from __future__ import annotations

from pathlib import Path

__all__ = ['CpuSteal']

STAT = Path('/proc/stat')


def _sample(path=STAT):
    """(steal ticks, all ticks) of the machine, or None without /proc/stat."""
    try:
        fields = path.read_text().splitlines()[0].split()
    except (OSError, IndexError):
        return None
    if fields[0] != 'cpu' or len(fields) < 9:
        return None
    ticks = [int(x) for x in fields[1:]]
    # user nice system idle iowait irq softirq steal [guest guest_nice: already in user/nice]
    return ticks[7], sum(ticks[:8])


class CpuSteal:
    """``with CpuSteal() as s: ...`` then ``s.fraction``: stolen share of all CPU time in the
    block (0..1), None if not measurable."""

    def __init__(self, path=STAT):
        self.path = path
        self.fraction = None
        self._start = None

    def __enter__(self):
        self._start = _sample(self.path)
        return self

    def __exit__(self, *exc):
        end = _sample(self.path)
        if self._start is not None and end is not None and end[1] > self._start[1]:
            self.fraction = (end[0] - self._start[0]) / (end[1] - self._start[1])
        return False
