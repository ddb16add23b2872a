"""Controller files: a linear SISO controller as versioned JSON (see docs/controller_file.md).

A file holds the continuous state space (input: slosh force F_slosh in N, output: hexapod
acceleration command in m/s^2), its Tustin discretisations at the node rates, the plant case it
was designed for, the structure (``first`` / ``mu`` / ``fixed``), design data and provenance.

    doc = make_document('mu_600L', 'mu', '600L', sys_c, design={...})
    save(doc, 'controllers/mu_600L.json')
    cf = load(find('mu_600L'), expected_dt=1 / 200.0)
    a, b, c, d = cf.discrete(0.005).matrices

Everything that comes in is validated; a problem raises ``ControllerFileError`` naming it.
No rclpy here.
"""
from dataclasses import dataclass, field
import datetime
import json
import math
import os
from pathlib import Path
import subprocess
import tempfile

import numpy as np
from scipy.signal import cont2discrete

FORMAT = 'slosh_controller_file'
SCHEMA_VERSION = 1
STRUCTURES = ('first', 'mu', 'fixed')
DISCRETISATION_METHOD = 'tustin'
MAX_ORDER = 200           # states; more is a broken file, not a controller
MAX_ABS_ENTRY = 1.0e15    # larger matrix entries are refused as "huge"
DT_REL_TOL = 1.0e-6       # relative tolerance when matching a file's dt to the node's
FREQ_REL_TOL = 1.0e-6     # stored discretisation vs Tustin of the continuous system
CONTROLLER_DIR = Path(__file__).resolve().parent / 'controllers'
INPUT_SPEC = {'name': 'F_slosh', 'unit': 'N',
              'meaning': 'slosh force on the tank, k Delta + c Delta\' = m_r xh\'\' - F_s'}
OUTPUT_SPEC = {'name': 'acceleration', 'unit': 'm/s^2',
               'meaning': 'hexapod acceleration command along +x of hexapod_base'}


class ControllerFileError(ValueError):
    """A controller file (or document) is missing, malformed or unusable; the message names why."""


@dataclass(frozen=True)
class Discretisation:
    dt: float                 # s
    rate_hz: float
    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray
    method: str = DISCRETISATION_METHOD

    @property
    def matrices(self):
        return self.a, self.b, self.c, self.d

    @property
    def order(self):
        return self.a.shape[0]

    @property
    def spectral_radius(self):
        return _spectral_radius(self.a)

    def peak_gain(self, points=400):
        """Largest |G(e^{j w dt})| over DC .. Nyquist (log grid plus both ends): (m/s^2)/N."""
        nyquist = math.pi / self.dt
        grid = np.concatenate(([0.0], np.geomspace(1e-3, nyquist, points)))
        return float(max(abs(_freq_response(self, complex(np.exp(1j * w * self.dt))))
                         for w in grid))

    def dc_gain(self):
        n = self.order
        if n == 0:
            return float(self.d[0, 0])
        return float((self.c @ np.linalg.solve(np.eye(n) - self.a, self.b) + self.d)[0, 0])


@dataclass(frozen=True)
class ControllerFile:
    name: str
    structure: str
    case_name: str
    a: np.ndarray             # continuous state space
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray
    discretisations: tuple    # of Discretisation, one per supported rate
    design: dict = field(default_factory=dict)
    provenance: dict = field(default_factory=dict)
    case: dict = field(default_factory=dict)
    path: str = ''
    document: dict = field(default_factory=dict, repr=False)
    schedule: dict | None = None   # input schedule {'kind': 'amplitude' | 'stroke', ...}
    engage: dict | None = None     # how it starts: {'state_init', 'ramp_s'} (None: the node's)

    @property
    def order(self):
        return self.a.shape[0]

    @property
    def dts(self):
        return tuple(dz.dt for dz in self.discretisations)

    @property
    def rates_hz(self):
        return tuple(dz.rate_hz for dz in self.discretisations)

    def discrete(self, dt):
        """The stored discretisation at this sample time; ControllerFileError if there is none."""
        for dz in self.discretisations:
            if _same_dt(dz.dt, dt):
                return dz
        raise ControllerFileError(
            f'{self._where()}: no discretisation for dt={dt!r} s ({_rate_text(dt)}); the file '
            f'has {", ".join(f"{r:g} Hz" for r in self.rates_hz) or "none"}')

    def higher_mode_warning(self):
        """A warning text if the design's check says the tank's higher slosh modes (n >= 2)
        grow with this controller (``design.higher_modes.closed_loop_slowest_decay_1_s < 0``),
        else None (decaying, or no check in the file)."""
        hm = self.design.get('higher_modes') if isinstance(self.design, dict) else None
        rate = hm.get('closed_loop_slowest_decay_1_s') if isinstance(hm, dict) else None
        if not _is_number(rate) or not rate < 0:
            return None
        return (f'the design check says the higher slosh modes (n >= 2) grow with {self.name} '
                f'(up to {-rate:.3g} 1/s over the uncertainty box): watch the force near twice '
                f'the slosh frequency in long runs')

    def sys_c(self):
        """The continuous controller as a python-control StateSpace."""
        import control
        return control.ss(self.a, self.b, self.c, self.d, inputs=['F_slosh'],
                          outputs=['a_cmd'], name=self.name)

    def _where(self):
        return self.path or f'controller {self.name!r}'


# --- writing ---------------------------------------------------------------------------------

def make_document(name, structure, case_name, sys_c, design=None, provenance=None,
                  rates=(200.0, 500.0), schedule=None, engage=None):
    """A controller document (plain JSON-able dict) for the continuous SISO ``sys_c``.

    sys_c: python-control StateSpace (or anything ``control.ss`` accepts), input slosh force in
    N, output acceleration in m/s^2. case_name: the case name, or a PlantCase (its name and
    summary are stored). Discretised with Tustin at each of ``rates`` (Hz). ``schedule``: a
    schedule of the input (``{'force_ref_N': F, 'window_s': W}``, or ``{'kind': 'stroke',
    'stroke_m', 'omega_rad_s', 'window_s', 'offset_window_s'}``, ``linear_controller``), or
    None. ``engage``: how the controller starts
    (``{'state_init': 'track' | 'zero', 'ramp_s': s}``, overriding the node's parameters), or
    None. Raises
    ControllerFileError if the result would not pass ``load`` (non-finite, unstable, ...).
    """
    import control
    if not isinstance(name, str) or not name.strip():
        raise ControllerFileError(f'name must be a non-empty string, got {name!r}')
    if structure not in STRUCTURES:
        raise ControllerFileError(f'structure must be one of {STRUCTURES}, got {structure!r}')
    case_info = {}
    if hasattr(case_name, 'summary') and hasattr(case_name, 'name'):
        case_info = _jsonable(case_name.summary(), 'case')
        case_name = case_name.name
    if not isinstance(case_name, str) or not case_name:
        raise ControllerFileError(f'case_name must be a non-empty string, got {case_name!r}')
    try:
        ss = sys_c if isinstance(sys_c, control.StateSpace) else control.ss(sys_c)
    except Exception as err:  # noqa: BLE001 - anything control cannot turn into a state space
        raise ControllerFileError(f'sys_c is not a state space system: {err}') from None
    if not ss.isctime(strict=False) or (ss.dt not in (0, None)):
        raise ControllerFileError(f'sys_c must be continuous time, has dt={ss.dt!r}')
    a, b, c, d = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (ss.A, ss.B, ss.C, ss.D))
    n, m, p = ss.nstates, ss.ninputs, ss.noutputs
    if (m, p) != (1, 1):
        raise ControllerFileError(f'{name}: controller must be SISO (input slosh force, output '
                                  f'acceleration), has {m} inputs and {p} outputs')
    a, b, c, d = a.reshape(n, n), b.reshape(n, m), c.reshape(p, n), d.reshape(p, m)
    _check_system(a, b, c, d, 'continuous', name)
    rates = tuple(float(r) for r in rates)
    if not rates:
        raise ControllerFileError('at least one rate is needed')
    discrete = []
    for rate in rates:
        if not (math.isfinite(rate) and rate > 0):
            raise ControllerFileError(f'rate must be positive and finite, got {rate!r}')
        dz = tustin(a, b, c, d, 1.0 / rate)
        rho = _spectral_radius(dz.a)
        if not rho < 1.0:
            raise ControllerFileError(
                f'{name}: Tustin discretisation at {rate:g} Hz is not stable (spectral radius '
                f'{rho:.6g} >= 1; continuous poles {np.round(np.linalg.eigvals(a), 6).tolist()})')
        discrete.append({'rate_hz': rate, 'dt': 1.0 / rate, 'method': DISCRETISATION_METHOD,
                         'spectral_radius': rho, **_matrices_dict(*dz.matrices)})
    doc = {
        'format': FORMAT,
        'schema_version': SCHEMA_VERSION,
        'name': name,
        'structure': structure,
        'case': {'name': case_name, **({'summary': case_info} if case_info else {})},
        'input': dict(INPUT_SPEC),
        'output': dict(OUTPUT_SPEC),
        'continuous': {'order': n, **_matrices_dict(a, b, c, d)},
        'discrete': discrete,
        'design': _jsonable(design or {}, 'design'),
        'provenance': _jsonable({**default_provenance(), **(provenance or {})}, 'provenance'),
    }
    if schedule:
        doc['schedule'] = {'kind': 'amplitude', **_jsonable(dict(schedule), 'schedule')}
        # (a 'kind' in ``schedule`` overrides the default 'amplitude')
    if engage:
        doc['engage'] = _jsonable(dict(engage), 'engage')
    from_document(doc)   # the document must pass the validation of load
    return doc


def cold_start_realisation(sys_c):
    """The realisation a cold-started file should hold (``engage.state_init: zero``): balanced,
    the same transfer function. The cold start sets the minimum-norm state with a zero output
    (``linear_controller``), and which state that is depends on the realisation: in a series
    form it puts energy into the slow washout poles, and the platform comes back late (verify,
    fixed_600L: 4.1 mm from the centre 8 s after engage in series form, 1.4 mm balanced;
    damper_600L: 25-45 mm of drift against 14-17 mm). A tracking start does not depend on it.
    Needs a stable, minimal ``sys_c`` (python-control StateSpace), as every file's is."""
    import control
    ss = control.ss(sys_c)
    return control.balred(ss, ss.nstates)


def tustin(a, b, c, d, dt):
    """Tustin (bilinear) discretisation with scipy, as a Discretisation."""
    a, b, c, d = (np.asarray(m, dtype=float) for m in (a, b, c, d))
    ad, bd, cd, dd, _ = cont2discrete((a, b, c, d), dt, method='bilinear')
    return Discretisation(dt=float(dt), rate_hz=1.0 / float(dt), a=np.asarray(ad),
                          b=np.asarray(bd), c=np.asarray(cd), d=np.asarray(dd))


def save(doc, path):
    """Validate ``doc`` and write it as JSON (atomically: a temp file renamed into place)."""
    from_document(doc, source=str(path))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(doc, indent=1, allow_nan=False) + '\n'
    fd, tmp = tempfile.mkstemp(prefix=path.name + '.', suffix='.tmp', dir=str(path.parent))
    try:
        with os.fdopen(fd, 'w') as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def default_provenance():
    now = datetime.datetime.now(datetime.timezone.utc)
    prov = {'created_utc': now.isoformat(timespec='seconds'),
            'tool': 'slosh_controller.controller_file'}
    try:
        import control
        import scipy
        prov['versions'] = {'numpy': np.__version__, 'scipy': scipy.__version__,
                            'control': control.__version__}
    except ImportError:
        pass
    try:
        out = subprocess.run(['git', 'rev-parse', '--short', 'HEAD'], cwd=Path(__file__).parent,
                             capture_output=True, text=True, timeout=2.0)
        if out.returncode == 0 and out.stdout.strip():
            prov['git_commit'] = out.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        pass
    return prov


# --- reading ---------------------------------------------------------------------------------

def list_controllers():
    """Names of the shipped controller files."""
    return sorted(p.stem for p in CONTROLLER_DIR.glob('*.json'))


def find(name):
    """Path of a controller: a shipped name ('mu_600L' -> controllers/mu_600L.json) or a path."""
    if not isinstance(name, (str, os.PathLike)) or not str(name).strip():
        raise ControllerFileError(f'controller name must be a non-empty string, got {name!r}')
    path = Path(name).expanduser()
    if path.is_file():
        return path.resolve()
    shipped = CONTROLLER_DIR / (path.name if path.suffix == '.json' else f'{path.name}.json')
    if path.parent == Path('.') and shipped.is_file():
        return shipped
    raise ControllerFileError(
        f'no controller file {str(name)!r} (neither a file nor a shipped name; shipped: '
        f'{", ".join(list_controllers()) or "none"} in {CONTROLLER_DIR})')


def load(path, expected_dt=None):
    """Read and validate a controller file; with ``expected_dt`` it must carry that sample time."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as err:
        raise ControllerFileError(f'{path}: cannot read ({err.strerror or err})') from None
    try:
        doc = json.loads(text, parse_constant=_refuse_constant)
    except ControllerFileError as err:
        raise ControllerFileError(f'{path}: {err}') from None
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ControllerFileError(f'{path}: not valid JSON ({err})') from None
    return from_document(doc, expected_dt=expected_dt, source=str(path))


def from_document(doc, expected_dt=None, source=''):
    """Validate a document (a dict as read from JSON) and return the ControllerFile."""
    where = source or 'controller document'
    if not isinstance(doc, dict):
        raise ControllerFileError(f'{where}: top level must be a JSON object, '
                                  f'got {type(doc).__name__}')
    fmt = doc.get('format')
    if fmt != FORMAT:
        raise ControllerFileError(f'{where}: format must be {FORMAT!r}, got {fmt!r}')
    version = doc.get('schema_version')
    if not isinstance(version, int) or isinstance(version, bool):
        raise ControllerFileError(f'{where}: schema_version missing or not an integer '
                                  f'({version!r})')
    if version != SCHEMA_VERSION:
        raise ControllerFileError(f'{where}: schema_version {version} is not supported '
                                  f'(this reader knows {SCHEMA_VERSION})')
    name = doc.get('name')
    if not isinstance(name, str) or not name.strip():
        raise ControllerFileError(f'{where}: name missing or empty')
    where = f'{where} ({name})' if source else f'controller {name!r}'
    structure = doc.get('structure')
    if structure not in STRUCTURES:
        raise ControllerFileError(f'{where}: structure must be one of {STRUCTURES}, '
                                  f'got {structure!r}')
    case = doc.get('case')
    if not isinstance(case, dict) or not isinstance(case.get('name'), str) or not case['name']:
        raise ControllerFileError(f'{where}: case.name missing')
    for key, spec in (('input', INPUT_SPEC), ('output', OUTPUT_SPEC)):
        got = doc.get(key)
        if not isinstance(got, dict) or got.get('unit') != spec['unit']:
            raise ControllerFileError(f'{where}: {key}.unit must be {spec["unit"]!r}, got '
                                      f'{got.get("unit") if isinstance(got, dict) else got!r}')
    cont = doc.get('continuous')
    if not isinstance(cont, dict):
        raise ControllerFileError(f'{where}: continuous missing')
    a, b, c, d = _read_system(cont, f'{where}: continuous')
    _check_system(a, b, c, d, 'continuous', where)
    if 'order' in cont and cont['order'] != a.shape[0]:
        raise ControllerFileError(f'{where}: continuous.order {cont["order"]!r} does not match '
                                  f'A ({a.shape[0]} states)')
    disc = doc.get('discrete')
    if not isinstance(disc, list) or not disc:
        raise ControllerFileError(f'{where}: discrete must be a non-empty list of discretisations')
    discretisations = []
    for i, entry in enumerate(disc):
        label = f'{where}: discrete[{i}]'
        if not isinstance(entry, dict):
            raise ControllerFileError(f'{label} is not an object')
        dt = entry.get('dt')
        if not _is_number(dt) or not (math.isfinite(dt) and dt > 0):
            raise ControllerFileError(f'{label}.dt must be a positive finite number, got {dt!r}')
        rate = entry.get('rate_hz', 1.0 / dt)
        if not _is_number(rate) or not _same_dt(1.0 / rate, dt):
            raise ControllerFileError(f'{label}: rate_hz {rate!r} does not match dt {dt!r}')
        method = entry.get('method')
        if method != DISCRETISATION_METHOD:
            raise ControllerFileError(f'{label}.method must be {DISCRETISATION_METHOD!r}, '
                                      f'got {method!r}')
        ad, bd, cd, dd = _read_system(entry, label)
        _check_system(ad, bd, cd, dd, 'discrete', label)
        if ad.shape != a.shape:
            raise ControllerFileError(f'{label}: order {ad.shape[0]} differs from the continuous '
                                      f'order {a.shape[0]}')
        rho = _spectral_radius(ad)
        if not rho < 1.0:
            raise ControllerFileError(f'{label}: discretisation at {rate:g} Hz is not stable '
                                      f'(spectral radius {rho:.6g} >= 1)')
        if any(_same_dt(dt, other.dt) for other in discretisations):
            raise ControllerFileError(f'{label}: dt {dt!r} appears twice')
        dz = Discretisation(dt=float(dt), rate_hz=float(rate), a=ad, b=bd, c=cd, d=dd)
        _check_matches_continuous(dz, a, b, c, d, label)
        discretisations.append(dz)
    design = doc.get('design', {})
    provenance = doc.get('provenance', {})
    if not isinstance(design, dict) or not isinstance(provenance, dict):
        raise ControllerFileError(f'{where}: design and provenance must be objects')
    schedule = _read_schedule(doc.get('schedule'), where)
    engage = _read_engage(doc.get('engage'), where)
    cf = ControllerFile(name=name, structure=structure, case_name=case['name'], a=a, b=b, c=c, d=d,
                        discretisations=tuple(discretisations), design=design,
                        provenance=provenance, case=case, path=source, document=doc,
                        schedule=schedule, engage=engage)
    if expected_dt is not None:
        if not _is_number(expected_dt) or not (math.isfinite(expected_dt) and expected_dt > 0):
            raise ControllerFileError(f'expected_dt must be a positive number, got {expected_dt!r}')
        if not any(_same_dt(dz.dt, expected_dt) for dz in discretisations):
            raise ControllerFileError(
                f'{where}: sample time does not match the node: the node runs at '
                f'dt={expected_dt:g} s ({_rate_text(expected_dt)}), the file has '
                f'{", ".join(f"dt={dz.dt:g} s ({dz.rate_hz:g} Hz)" for dz in discretisations)}')
    return cf


# --- helpers ---------------------------------------------------------------------------------

def _read_engage(obj, where):
    """The optional start: None, or {'state_init': 'zero' | 'track', 'ramp_s' >= 0} ('track'
    needs a ramp: the running state's output is switched in by the gain ramp), optionally
    'split_s' > ramp_s (half the output at engage, the other half split_s later: the onset's
    transient cancels at the frequency pi / split_s)."""
    if obj is None:
        return None
    if not isinstance(obj, dict) or obj.get('state_init') not in ('zero', 'track'):
        raise ControllerFileError(f"{where}: engage.state_init must be 'zero' or 'track', got "
                                  f'{obj!r}')
    ramp = obj.get('ramp_s', 0.0)
    if not _is_number(ramp) or not (math.isfinite(ramp) and ramp >= 0):
        raise ControllerFileError(f'{where}: engage.ramp_s must be a number >= 0, got {ramp!r}')
    if obj['state_init'] == 'track' and not ramp > 0:
        raise ControllerFileError(f"{where}: engage.state_init 'track' needs ramp_s > 0")
    out = {'state_init': obj['state_init'], 'ramp_s': float(ramp)}
    if 'split_s' in obj:
        split = obj['split_s']
        if not _is_number(split) or not (math.isfinite(split) and split > ramp):
            raise ControllerFileError(f'{where}: engage.split_s must be a number > ramp_s, got '
                                      f'{split!r}')
        out['split_s'] = float(split)
    return out


def _read_schedule(obj, where):
    """The optional input schedule: None, or {'kind': 'amplitude', 'force_ref_N' > 0,
    'window_s' > 0}, or {'kind': 'stroke', 'stroke_m' > 0, 'omega_rad_s' > 0, 'window_s' > 0,
    'offset_window_s' > 0} (``linear_controller``); other keys stay in the document only."""
    if obj is None:
        return None
    kinds = {'amplitude': ('force_ref_N', 'window_s'),
             'stroke': ('stroke_m', 'omega_rad_s', 'window_s', 'offset_window_s')}
    if not isinstance(obj, dict) or obj.get('kind') not in kinds:
        raise ControllerFileError(f"{where}: schedule must be an object with kind 'amplitude' "
                                  f"or 'stroke', got {obj!r}")
    out = {'kind': obj['kind']}
    for key in kinds[obj['kind']]:
        v = obj.get(key)
        if not _is_number(v) or not (math.isfinite(v) and v > 0):
            raise ControllerFileError(f'{where}: schedule.{key} must be a positive number, '
                                      f'got {v!r}')
        out[key] = float(v)
    return out


def _refuse_constant(token):
    raise ControllerFileError(f'non-finite number {token} in the file (JSON has no NaN/Infinity)')


def _is_number(x):
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _same_dt(a, b):
    return abs(a - b) <= DT_REL_TOL * max(abs(a), abs(b))


def _rate_text(dt):
    try:
        return f'{1.0 / dt:g} Hz'
    except (TypeError, ZeroDivisionError):
        return 'no rate'


def _spectral_radius(a):
    if a.size == 0:
        return 0.0
    return float(np.max(np.abs(np.linalg.eigvals(a))))


def _matrices_dict(a, b, c, d):
    return {'A': a.tolist(), 'B': b.tolist(), 'C': c.tolist(), 'D': d.tolist()}


def _read_matrix(value, rows, cols, label):
    """A list of ``rows`` lists of ``cols`` finite numbers (rows=None: any count)."""
    if not isinstance(value, list):
        raise ControllerFileError(f'{label} must be a list of rows, got {type(value).__name__}')
    if rows is not None and len(value) != rows:
        raise ControllerFileError(f'{label} has {len(value)} rows, expected {rows}')
    for r, row in enumerate(value):
        if not isinstance(row, list):
            raise ControllerFileError(f'{label} row {r} is not a list')
        if cols is not None and len(row) != cols:
            raise ControllerFileError(f'{label} row {r} has {len(row)} entries, expected {cols}')
        for j, x in enumerate(row):
            if not _is_number(x):
                raise ControllerFileError(f'{label}[{r}][{j}] is not a number ({x!r})')
            if not math.isfinite(x):
                raise ControllerFileError(f'{label}[{r}][{j}] is not finite ({x!r})')
            if abs(x) > MAX_ABS_ENTRY:
                raise ControllerFileError(f'{label}[{r}][{j}] = {x:g} is huge '
                                          f'(> {MAX_ABS_ENTRY:g})')
    return np.array(value, dtype=float).reshape(len(value), cols if cols is not None else
                                               (len(value[0]) if value else 0))


def _read_system(obj, label):
    for key in 'ABCD':
        if key not in obj:
            raise ControllerFileError(f'{label}: matrix {key} missing')
    a_raw = obj['A']
    if not isinstance(a_raw, list):
        raise ControllerFileError(f'{label}.A must be a list of rows')
    n = len(a_raw)
    if n > MAX_ORDER:
        raise ControllerFileError(f'{label}: order {n} exceeds the limit {MAX_ORDER}')
    a = _read_matrix(a_raw, n, n, f'{label}.A (must be {n}x{n})')
    b = _read_matrix(obj['B'], n, 1, f'{label}.B (must be {n}x1, single input F_slosh)')
    c = _read_matrix(obj['C'], 1, n, f'{label}.C (must be 1x{n}, single output acceleration)')
    d = _read_matrix(obj['D'], 1, 1, f'{label}.D (must be 1x1)')
    return a, b, c, d


def _check_system(a, b, c, d, kind, where):
    n = a.shape[0]
    if a.ndim != 2 or a.shape != (n, n):
        raise ControllerFileError(f'{where}: {kind} A must be square, is {a.shape}')
    if n > MAX_ORDER:
        raise ControllerFileError(f'{where}: order {n} exceeds the limit {MAX_ORDER}')
    if b.shape != (n, 1):
        raise ControllerFileError(f'{where}: {kind} B must be {n}x1 (one input, slosh force), is '
                                  f'{b.shape[0]}x{b.shape[1] if b.ndim > 1 else 1}')
    if c.shape != (1, n):
        raise ControllerFileError(f'{where}: {kind} C must be 1x{n} (one output, acceleration), is '
                                  f'{c.shape[0]}x{c.shape[1] if c.ndim > 1 else 1}')
    if d.shape != (1, 1):
        raise ControllerFileError(f'{where}: {kind} D must be 1x1, is {d.shape}')
    for key, m in zip('ABCD', (a, b, c, d)):
        if not np.all(np.isfinite(m)):
            raise ControllerFileError(f'{where}: {kind} {key} has non-finite entries')
        if m.size and np.max(np.abs(m)) > MAX_ABS_ENTRY:
            raise ControllerFileError(f'{where}: {kind} {key} has huge entries '
                                      f'(> {MAX_ABS_ENTRY:g})')


def _check_matches_continuous(dz, a, b, c, d, label):
    """The stored discretisation must be the Tustin image of the continuous system: compare the
    frequency responses at a few frequencies below Nyquist (realisation independent)."""
    ref = tustin(a, b, c, d, dz.dt)
    nyquist = math.pi / dz.dt
    for w in np.geomspace(1e-2, 0.8 * nyquist, 12):
        z = np.exp(1j * w * dz.dt)
        g_file = _freq_response(dz, z)
        g_ref = _freq_response(ref, z)
        scale = max(abs(g_ref), 1e-12 * (1.0 + np.max(np.abs(ref.d))), 1e-300)
        if (not np.isfinite(g_file)
                or abs(g_file - g_ref) > FREQ_REL_TOL * scale + 1e-12 * abs(g_ref)):
            raise ControllerFileError(
                f'{label}: discretisation does not match the Tustin image of the continuous '
                f'system (at {w / (2 * math.pi):.4g} Hz: {g_file:.6g} vs {g_ref:.6g})')


def _freq_response(dz, z):
    n = dz.order
    if n == 0:
        return complex(dz.d[0, 0])
    return complex((dz.c @ np.linalg.solve(z * np.eye(n) - dz.a, dz.b) + dz.d)[0, 0])


def _jsonable(value, label):
    """Plain JSON types; numpy scalars/arrays converted; non-finite floats stored as strings."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v, f'{label}.{k}') for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v, f'{label}[{i}]') for i, v in enumerate(value)]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist(), label)
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        value = float(value)
        return value if math.isfinite(value) else repr(value)   # 'inf', '-inf', 'nan'
    if isinstance(value, complex):
        return {'re': _jsonable(value.real, label), 'im': _jsonable(value.imag, label)}
    if value is None or isinstance(value, str):
        return value
    if isinstance(value, os.PathLike):
        return str(value)
    raise ControllerFileError(f'{label}: {type(value).__name__} is not JSON serialisable')
