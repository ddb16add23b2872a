"""Identification of the design model from an acceleration-pulse response (paper, section
"System identification").

Model (docs/architecture.md): measured force ``F_s = m_r a - F_slosh + F_0`` with the slosh
force of the spring-mass, ``Delta'' = -(k/m_s) Delta - (c/m_s) Delta' - a``,
``F_slosh = k Delta + c Delta'`` (``F_0``: a force offset, e.g. an imperfect tare).

First estimates as in the paper: ``m_r`` from the force jump at the start of the pulse (the
slosh force is continuous, the rigid part follows the acceleration at once), ``k / m_s`` from
the frequency of the free oscillation after the pulse, ``m_s`` (hence ``k``) from the first
force peak, ``c`` from the decay (log decrement); then all of them together by least squares
(``scipy.optimize.least_squares``) on the whole record. Each value comes with its standard
deviation from the Jacobian (``cov = s^2 (J^T J)^-1``, ``s^2`` the residual variance) and the
fit residual.

Loaders: arrays, a CSV file (columns time / acceleration / force), or a bench run directory or
MCAP file (measured acceleration from ``/hexapod/feedback``, or the applied setpoint's
``/hexapod/setpoint``; force ``/force_sensor/wrench`` x).
"""
from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.optimize
import scipy.signal

__all__ = ['PulseRecord', 'PulseFit', 'identify_pulse', 'load_csv', 'load_mcap', 'load_record',
           'record_from_arrays', 'write_case', 'simulate_pulse']


@dataclass
class PulseRecord:
    t: np.ndarray
    acceleration: np.ndarray
    force: np.ndarray
    source: str = ''


def record_from_arrays(t, acceleration, force, source='arrays') -> PulseRecord:
    t, a, f = (np.asarray(x, dtype=float).ravel() for x in (t, acceleration, force))
    if not (len(t) == len(a) == len(f)) or len(t) < 20:
        raise ValueError(f'{source}: need equally long arrays of at least 20 samples, got '
                         f'{len(t)}, {len(a)}, {len(f)}')
    ok = np.isfinite(t) & np.isfinite(a) & np.isfinite(f)
    if not ok.all():
        raise ValueError(f'{source}: {np.count_nonzero(~ok)} samples are not finite')
    if np.any(np.diff(t) <= 0):
        raise ValueError(f'{source}: time must increase strictly')
    return PulseRecord(t - t[0], a, f, source)


_T_NAMES = ('t', 'time', 'time_s', 'stamp')
_A_NAMES = ('acceleration', 'a', 'accel', 'acc', 'a_h', 'xh_ddot', 'acceleration_m_s2')
_F_NAMES = ('force', 'f', 'f_s', 'force_x', 'fx', 'force_n')


def load_csv(path) -> PulseRecord:
    path = Path(path)
    with open(path, newline='') as fh:
        rows = list(csv.reader(fh))
    if len(rows) < 2:
        raise ValueError(f'{path}: empty CSV')
    head = [h.strip().lower() for h in rows[0]]

    def col(names, what):
        for n in names:
            if n in head:
                return head.index(n)
        raise ValueError(f'{path}: no {what} column (one of {", ".join(names)}); header '
                         f'{rows[0]}')
    it, ia, iff = col(_T_NAMES, 'time'), col(_A_NAMES, 'acceleration'), col(_F_NAMES, 'force')
    try:
        data = np.array([[float(r[it]), float(r[ia]), float(r[iff])] for r in rows[1:] if r],
                        dtype=float)
    except (ValueError, IndexError) as err:
        raise ValueError(f'{path}: not numeric ({err})') from None
    return record_from_arrays(data[:, 0], data[:, 1], data[:, 2], str(path))


def load_mcap(path) -> PulseRecord:
    """Acceleration (measured feedback, else applied setpoint) and force x from a recording,
    resampled onto the force sample times."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from slosh_common import topics
    want = [topics.HEXAPOD_FEEDBACK.name, topics.HEXAPOD_SETPOINT.name, topics.WRENCH.name]
    data = {w: [] for w in want}
    with open(path, 'rb') as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _s, channel, _m, msg in reader.iter_decoded_messages(topics=want):
            st = (msg.header.stamp.sec, msg.header.stamp.nanosec)
            if channel.topic == topics.WRENCH.name:
                data[channel.topic].append((st, msg.wrench.force.x))
            else:
                data[channel.topic].append((st, msg.acceleration))
    # stamps relative to the first one, in integer nanoseconds first (float seconds since the
    # epoch resolve only ~0.2 us)
    first = min((rows[0][0] for rows in data.values() if rows), default=(0, 0))

    def arr(rows):
        return np.array([((s - first[0]) + (ns - first[1]) * 1e-9, v) for (s, ns), v in rows],
                        dtype=float).reshape(-1, 2)
    force = arr(data[topics.WRENCH.name])
    acc = arr(data[topics.HEXAPOD_FEEDBACK.name] or data[topics.HEXAPOD_SETPOINT.name])
    if len(force) < 20 or len(acc) < 20:
        raise ValueError(f'{path}: too few force ({len(force)}) or acceleration ({len(acc)}) '
                         'messages for an identification')
    force = force[np.argsort(force[:, 0])]
    acc = acc[np.argsort(acc[:, 0])]
    a = np.interp(force[:, 0], acc[:, 0], acc[:, 1])
    keep = np.concatenate([[True], np.diff(force[:, 0]) > 0])
    return record_from_arrays(force[keep, 0], a[keep], force[keep, 1], str(path))


def load_record(path) -> PulseRecord:
    """A CSV file, an MCAP file, or a run directory holding one MCAP (or CSV) file."""
    p = Path(path)
    if p.is_dir():
        found = sorted(p.glob('*.mcap')) or sorted(p.glob('*/*.mcap'))
        if found:
            return load_mcap(found[0])
        found = sorted(p.glob('*.csv'))
        if found:
            return load_csv(found[0])
        raise FileNotFoundError(f'{p}: no .mcap or .csv file in the run directory')
    if not p.is_file():
        raise FileNotFoundError(f'{p}: no such file or directory')
    if p.suffix == '.mcap':
        return load_mcap(p)
    return load_csv(p)


# ---------------------------------------------------------------------------------------------
def simulate_pulse(t, acceleration, m_r, k, m_s, c, offset=0.0):
    """Measured force of the design model for an acceleration record on a uniform time grid,
    the acceleration linear between samples: ``F_s = m_r a - F_slosh + offset`` with
    ``F_slosh / a = -m_s (c s + k) / (m_s s^2 + c s + k)``, discretised exactly for that input
    (first-order hold, scipy ``cont2discrete``) and run as a filter."""
    t = np.asarray(t, dtype=float)
    a = np.asarray(acceleration, dtype=float)
    d = np.diff(t)
    dt = float(d.mean())
    if not np.all(np.abs(d - dt) <= 1e-6 * dt):
        raise ValueError('simulate_pulse needs uniformly spaced sample times')
    num, den, _ = scipy.signal.cont2discrete(([-m_s * c, -m_s * k], [m_s, c, k]), dt,
                                             method='foh')
    return m_r * a - scipy.signal.lfilter(np.ravel(num), den, a) + offset


@dataclass
class PulseFit:
    names: tuple
    values: np.ndarray
    std: np.ndarray
    initial: dict
    residual_rms: float
    residual_relative: float      # rms residual / rms force
    samples: int
    source: str = ''

    def value(self, name):
        return float(self.values[self.names.index(name)])

    def as_dict(self):
        return {n: {'value': float(v), 'std': float(s)} for n, v, s in
                zip(self.names, self.values, self.std)}

    @property
    def omega0(self):
        return float(np.sqrt(self.value('k') / self.value('m_s')))

    @property
    def zeta(self):
        return self.value('c') / (2 * np.sqrt(self.value('k') * self.value('m_s')))

    def report(self) -> str:
        lines = [f'identification from {self.source} ({self.samples} samples):']
        units = {'m_r': 'kg', 'k': 'N/m', 'm_s': 'kg', 'c': 'N s/m', 'offset': 'N'}
        for n, v, s in zip(self.names, self.values, self.std):
            lines.append(f'  {n:6s} = {v:12.5g} +- {s:.3g} {units.get(n, "")}  '
                         f'(first estimate {self.initial.get(n, float("nan")):.5g})')
        lines.append(f'  omega0 = {self.omega0:.4f} rad/s, zeta = {self.zeta:.5f}')
        lines.append(f'  residual rms {self.residual_rms:.4g} N '
                     f'({100 * self.residual_relative:.2f} '
                     '% of the force rms)')
        return '\n'.join(lines)


def _uniform(rec: PulseRecord, max_gap: float = 10.0) -> PulseRecord:
    """The record on a uniform time grid (the simulation of the fit needs one): as is if the
    sample times are uniform to 1e-6 of the step, else linearly interpolated at the median step
    (a recording's stamps jitter). Where samples are missing for more than ``max_gap`` steps
    (a recording's start-up), the longest stretch without such a gap is used."""
    d = np.diff(rec.t)
    dt = float(np.median(d))
    if np.all(np.abs(d - dt) <= 1e-6 * dt):
        return rec
    t, a, f, source = rec.t, rec.acceleration, rec.force, rec.source
    gaps = np.nonzero(d > max_gap * dt)[0]
    if len(gaps):
        edges = np.concatenate([[0], gaps + 1, [len(t)]])
        j = int(np.argmax(np.diff(edges)))
        i0, i1 = edges[j], edges[j + 1]
        if i1 - i0 < 20:
            raise ValueError(f'{source}: no stretch of 20 samples without a gap of more than '
                             f'{max_gap:g} sample steps')
        source += (f' (samples {i0}..{i1 - 1} of {len(t)}, between gaps of more than '
                   f'{max_gap:g} steps)')
        t, a, f = t[i0:i1] - t[i0], a[i0:i1], f[i0:i1]
    tu = np.arange(0.0, t[-1] + 0.5 * dt, dt)
    tu = tu[tu <= t[-1]]
    return PulseRecord(tu, np.interp(tu, t, a), np.interp(tu, t, f),
                       source + ' (resampled to a uniform grid)')


def _first_estimates(t, a, f):
    amax = np.max(np.abs(a))
    if amax <= 0:
        raise ValueError('the acceleration record is zero: no pulse to identify from')
    on = np.nonzero(np.abs(a) > 0.5 * amax)[0]
    i0, i1 = on[0], on[-1]
    dt = np.median(np.diff(t))
    # jump: force change over the rise of the acceleration (a few samples either side)
    w = max(2, int(round(0.02 / dt)))
    pre = max(0, i0 - w)
    post = min(len(t) - 1, i0 + w)
    da = a[post] - a[pre]
    m_r = (f[post] - f[pre]) / da if abs(da) > 0.2 * amax else np.nan
    a0 = float(np.median(a[i0:i1 + 1]))
    offset = float(np.median(f[:max(1, pre)])) if pre > 0 else 0.0
    # free oscillation after the pulse: frequency and decay of the force
    free = np.arange(i1 + w, len(t))
    if len(free) < 20:
        raise ValueError('the record ends too soon after the pulse to see the free oscillation')
    tt = t[free]
    ff = f[free] - np.mean(f[free])
    # dominant frequency (zero-padded FFT, parabolic peak interpolation), then a zero-phase
    # low-pass at three times it so that noise does not cross zero
    nfft = 1 << int(np.ceil(np.log2(len(ff) * 8)))
    spec = np.abs(np.fft.rfft(ff * np.hanning(len(ff)), nfft))
    freqs = np.fft.rfftfreq(nfft, dt)
    kk = 1 + int(np.argmax(spec[1:]))
    if 1 <= kk < len(spec) - 1:
        y0, y1, y2 = np.log(spec[kk - 1:kk + 2] + 1e-300)
        kk = kk + 0.5 * (y0 - y2) / (y0 - 2 * y1 + y2)
    f_hz = float(kk) * (freqs[1] - freqs[0])
    if 3 * f_hz < 0.45 / dt:
        b, aa = scipy.signal.butter(2, 3 * f_hz * 2 * dt)
        ff = scipy.signal.filtfilt(b, aa, ff)
    zc = np.nonzero(np.signbit(ff[:-1]) != np.signbit(ff[1:]))[0]
    if len(zc) < 3:
        raise ValueError('fewer than two half periods of free oscillation after the pulse')
    tz = tt[zc] - ff[zc] * (tt[zc + 1] - tt[zc]) / (ff[zc + 1] - ff[zc])
    period = 2 * float(np.median(np.diff(tz)))
    omega = 2 * np.pi / period
    # peaks of |force| between zero crossings: log decrement
    peaks = np.array([np.max(np.abs(ff[zc[i]:zc[i + 1] + 1])) for i in range(len(zc) - 1)])
    tp = 0.5 * (tz[:-1] + tz[1:])
    if len(peaks) >= 3 and np.all(peaks > 0):
        slope = np.polyfit(tp, np.log(peaks), 1)[0]
        zeta = max(-slope / omega, 1e-5)
    else:
        zeta = 1e-3
    # first force peak during the pulse: F_s = (m_r + m_s (1 - cos w t)) a0 -> (m_r + 2 m_s) a0
    if np.isnan(m_r):
        m_r = float(np.median(f[i0:i1 + 1] - offset) / a0)
    seg = f[i0:i1 + 1] - offset
    half = np.pi / omega
    if t[i1] - t[i0] >= half:
        j = i0 + int(np.argmax(seg * np.sign(a0) if a0 else seg))
        m_s = max((f[j] - offset) / a0 - m_r, 1e-3) / 2.0
    else:
        m_s = 0.5 * m_r
    if not (np.isfinite(m_r) and m_r > 0):
        raise ValueError(f'the record does not look like an acceleration pulse: the force jump '
                         f'at its start gives a rigid mass of {m_r:.4g} kg')
    return {'m_r': float(m_r), 'm_s': float(m_s), 'k': float(m_s * omega ** 2),
            'c': float(2 * zeta * omega * m_s), 'offset': offset, 'omega': omega, 'zeta': zeta}


def identify_pulse(t, acceleration, force, case=None, source='',
                   max_residual: float = 0.25) -> PulseFit:
    """Fit ``(m_r, k, m_s, c, offset)`` to a pulse record (see module docstring). ``case``
    (optional) is not needed by the fit; it is accepted for the caller's convenience. A fit
    whose rms residual exceeds ``max_residual`` of the force's rms is refused (ValueError)."""
    rec = _uniform(record_from_arrays(t, acceleration, force, source or 'record'))
    t, a, f = rec.t, rec.acceleration, rec.force
    init = _first_estimates(t, a, f)
    # parameters x = (m_r, log m_s, log omega, log zeta, offset): well scaled
    x0 = np.array([init['m_r'], np.log(init['m_s']), np.log(init['omega']),
                   np.log(max(init['zeta'], 1e-5)), init['offset']])

    def unpack(x):
        m_r, m_s, om, ze, off = x[0], np.exp(x[1]), np.exp(x[2]), np.exp(x[3]), x[4]
        return m_r, m_s * om ** 2, m_s, 2 * ze * om * m_s, off

    scale = max(np.std(f), 1e-9)

    def resid(x):
        return (simulate_pulse(t, a, *unpack(x)) - f) / scale

    sol = scipy.optimize.least_squares(resid, x0, method='lm', x_scale='jac', max_nfev=400)
    names = ('m_r', 'k', 'm_s', 'c', 'offset')
    vals = np.array(unpack(sol.x))
    r = sol.fun * scale
    dof = max(len(f) - len(x0), 1)
    s2 = float(np.sum(r ** 2) / dof)
    J = sol.jac * scale
    try:
        cov_x = s2 * np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        cov_x = np.full((len(x0), len(x0)), np.inf)
    # delta method to (m_r, k, m_s, c, offset)
    eps = 1e-6
    T = np.zeros((len(names), len(x0)))
    for j in range(len(x0)):
        dx = np.zeros(len(x0))
        dx[j] = eps * max(1.0, abs(sol.x[j]))
        T[:, j] = (np.array(unpack(sol.x + dx)) - np.array(unpack(sol.x - dx))) / (2 * dx[j])
    with np.errstate(invalid='ignore', over='ignore'):
        cov = T @ cov_x @ T.T
    std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    rms = float(np.sqrt(np.mean(r ** 2)))
    fit = PulseFit(names, vals, std, {k: init[k] for k in names}, rms,
                   rms / max(float(np.sqrt(np.mean((f - np.mean(f)) ** 2))), 1e-12), len(f),
                   rec.source)
    if not (fit.residual_relative <= max_residual and np.all(np.isfinite(std))):
        raise ValueError(f'{rec.source}: the design model does not fit the record (residual '
                         f'{100 * fit.residual_relative:.1f} % of the force rms, limit '
                         f'{100 * max_residual:.0f} %; fitted m_r {vals[0]:.4g} kg, k '
                         f'{vals[1]:.4g} N/m, m_s {vals[2]:.4g} kg): not an acceleration-pulse '
                         'response of one slosh mode?')
    return fit


def write_case(fit: PulseFit, path, base):
    """A case file: the base case's file (tank, liquid, rig, uncertainty), renamed
    ``<name>_identified``, with the structural mass that makes the model's rigid mass the
    identified one, and the identified first-mode parameters in an ``identified`` section (with
    their standard deviations and the residual). ``plant_case`` computes the slosh mode from
    the tank and the liquid (Dodge); the ``identified`` section carries the measured k, m_s, c
    next to it."""
    import yaml
    if base is None or not getattr(base, 'source', ''):
        raise ValueError('write_case needs a base case loaded from a case file (its tank, '
                         'liquid and rig complete the identified parameters)')
    try:
        doc = yaml.safe_load(Path(base.source).read_text()) or {}
    except (OSError, yaml.YAMLError) as err:
        raise ValueError(f'base case file {base.source}: {err}') from None
    doc = dict(doc)
    doc['name'] = f'{doc.get("name") or base.name}_identified'
    doc['identified'] = {
        'source': fit.source,
        'samples': int(fit.samples),
        'parameters': fit.as_dict(),
        'omega0_rad_s': float(fit.omega0),
        'zeta': float(fit.zeta),
        'residual_rms_N': float(fit.residual_rms),
        'residual_relative': float(fit.residual_relative),
        'dodge_nominal': {'m_r': float(base.m_r), 'k': float(base.k), 'm_s': float(base.m_s),
                          'c': float(base.c)},
    }
    # plant_case computes m_r = m_structure + m_liquid - m_s (Dodge's m_s): the structural mass
    # that makes the loaded case's rigid mass the identified one
    m_structure = float(fit.value('m_r') - (base.m_liquid - base.m_s))
    if not m_structure > 0:
        raise ValueError(f'identified m_r {fit.value("m_r"):.4g} kg leaves no positive '
                         f'structural mass next to the base case\'s rigid liquid mass '
                         f'{base.m_liquid - base.m_s:.4g} kg')
    doc['m_structure'] = m_structure
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text('# written by ./bench design identify\n' + yaml.safe_dump(doc, sort_keys=False))
    return path
