"""Command line of the design toolchain: ``./bench design <command> ...`` calls ``main(argv)``.

    mu --case 600L -o FILE [--figures DIR]
                                      mixed-mu D-K design, reduced; prints RESULT mu_peak=...
    fixed --case 600L --reference MU_FILE -o FILE
                                      fixed-structure robust tuning (paper's structure)
    identify RUN [-o CASE_FILE] [--case 600L]
                                      m_r, k, m_s, c from an acceleration-pulse record
    analyze FILE [FILE ...] [--figures DIR]
                                      robust stability margin, robust performance mu, worst-case
                                      gain, time simulations on random plants, PNG figures
    batch FILE [FILE ...] [--plants 50] [--fluids linear,pendulum]
                                      closed-loop batch simulation (slosh_sim.batch, no ROS) on
                                      random uncertain plants; RESULT cycles_p95=... stroke_p95=...
    verify FILE [--case C] [--plants N] [--seed S] [--fluids ...] [--scenario ...] [--plant ...]
                                      time-domain verification over the box (slosh_design.verify):
                                      RESULT controller=.. cycles_p95=.. zeta_min=.. worst=..
    compare-dkpy [--case 600L]        dkpy's D-K (complex blocks only) next to ours, same problem
    sections FILE [--schedule-stroke X] [--engage-ramp S] -o OUT
                                      the same controller with other runtime sections; records
                                      the design command that makes it from scratch
    reproduce FILE [--tol 1e-3]       re-run the design command a controller file records on this
                                      checkout; compare mu peak (within tol) and order;
                                      RESULT reproduce=... ok=...

FILE is a controller file path or the name of a shipped one (mu_600L, first_600L, ...).
``batch`` and ``analyze --sim`` use the batch simulation of the slosh_sim package, which sits
above slosh_controller: it is imported when those commands run.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from slosh_model.metrics import AMPLITUDE_METRICS

__all__ = ['main']


def _case(name):
    from slosh_model.plant_case import load_case
    return load_case(name)


def _build_provenance():
    """What a design's result may depend on beyond numpy/scipy/control (the file's default
    provenance has those and the commit): the other numerical packages, whether the checkout
    had uncommitted changes, and the BLAS threads."""
    import importlib.metadata
    out = {'versions_numerical': {}}
    for pkg in ('slycot', 'cvxpy', 'clarabel'):
        try:
            out['versions_numerical'][pkg] = importlib.metadata.version(pkg)
        except importlib.metadata.PackageNotFoundError:
            pass
    try:
        st = subprocess.run(['git', 'status', '--porcelain', '--untracked-files=no'],
                            cwd=Path(__file__).parent, capture_output=True, text=True,
                            timeout=5.0)
        if st.returncode == 0:
            out['git_dirty'] = bool(st.stdout.strip())
    except (OSError, subprocess.SubprocessError):
        pass
    out['blas_threads'] = str(blas_threads())
    return out


# OpenBLAS (numpy's and scipy's) reads these, in this order; unset, it uses every CPU it may
BLAS_THREAD_VARIABLES = ('OPENBLAS_NUM_THREADS', 'GOTO_NUM_THREADS', 'OMP_NUM_THREADS')


def blas_threads(environ=None):
    """The threads OpenBLAS runs with in a process started with ``environ`` (default: this
    one's). A design's result depends on it: the threads split the sums of a matrix product, and
    an optimiser that starts from a rounding-level difference can end elsewhere (fixed_1100L:
    mu 1.0471 with 2 threads, 1.0521 with 1)."""
    environ = os.environ if environ is None else environ
    for name in BLAS_THREAD_VARIABLES:
        value = environ.get(name, '').strip()
        if value.isdigit() and int(value) > 0:
            return int(value)
    return len(os.sched_getaffinity(0))


def _schedule(case, amplitude, stroke=0.0, omega_ratio=None):
    """The input schedule of a controller file (``linear_controller``), None for none.
    ``amplitude`` (m): the linear law acts on at most the slosh force of that much first-mode
    slosh on the nominal case (``k A``), measured as the largest |force| over half a slosh
    period. ``stroke`` (m): the linear law's command is scaled so that the platform motion it
    would cause at ``omega_ratio`` omega0 (default: the lowest slosh frequency of the
    uncertainty box, ``sqrt(1 - dk)``; a lower frequency asks for more stroke) over half a
    period stays within ``stroke`` less the platform's mean offset over a period."""
    if amplitude and stroke:
        raise ValueError('--schedule-amplitude and --schedule-stroke exclude each other')
    if stroke:
        if not (np.isfinite(stroke) and stroke > 0):
            raise ValueError(f'--schedule-stroke must be positive, got {stroke!r}')
        if omega_ratio is None:
            omega_ratio = float(np.sqrt(1.0 - float(case.uncertainty.get('k', 0.0))))
        if not (np.isfinite(omega_ratio) and omega_ratio > 0):
            raise ValueError(f'--schedule-omega-ratio must be positive, got {omega_ratio!r}')
        return {'kind': 'stroke', 'stroke_m': float(stroke),
                'omega_rad_s': float(omega_ratio * case.omega0),
                'window_s': float(case.period / 2), 'offset_window_s': float(case.period),
                'omega_ratio': float(omega_ratio)}
    if not amplitude:
        return None
    if not (np.isfinite(amplitude) and amplitude > 0):
        raise ValueError(f'--schedule-amplitude must be positive, got {amplitude!r}')
    return {'force_ref_N': float(case.k * amplitude), 'window_s': float(case.period / 2),
            'amplitude_m': float(amplitude)}


def _file_schedule(case, args):
    """The schedule the file-section options ask for."""
    return _schedule(case, args.schedule_amplitude, args.schedule_stroke,
                     args.schedule_omega_ratio)


def _engage(ramp_s, split=False, case=None):
    """The file's start: 'track' (the state runs on the estimate while disengaged, the output
    is switched in by a raised-cosine ramp of ``ramp_s``), None for 0 (the node's default).
    ``split``: half the output at engage, the other half half a nominal slosh period later
    (``linear_controller``: no platform offset or drift from the switch-on)."""
    if not ramp_s:
        if split:
            raise ValueError('--engage-split needs --engage-ramp')
        return None
    if not (np.isfinite(ramp_s) and ramp_s > 0):
        raise ValueError(f'--engage-ramp must be positive, got {ramp_s!r}')
    out = {'state_init': 'track', 'ramp_s': float(ramp_s)}
    if split:
        out['split_s'] = float(case.period / 2)
    return out


def _write_controller(name, structure, case, K, design, path, provenance=None, schedule=None,
                      engage=None):
    """Through slosh_controller.controller_file (continuous + Tustin at 200 and 500 Hz)."""
    from slosh_controller import controller_file
    doc = controller_file.make_document(name, structure, case, K, design=design,
                                        provenance={'tool': 'slosh_design.cli',
                                                    **_build_provenance(),
                                                    **(provenance or {})}, schedule=schedule,
                                        engage=engage)
    controller_file.save(doc, path)
    return doc


def _weights(items):
    """Weights from ``NAME=VALUE`` overrides of the defaults (weights.PAPER_LIKE)."""
    from dataclasses import fields, replace
    from .weights import PAPER_LIKE
    known = {f.name: f.type for f in fields(PAPER_LIKE)}
    kw = {}
    for item in items or ():
        name, sep, value = item.partition('=')
        if not sep or name not in known:
            raise ValueError(f'--weight {item!r}: expected NAME=VALUE with NAME one of '
                             f'{sorted(known)}')
        try:
            kw[name] = int(value) if name == 'stroke_order' else float(value)
        except ValueError:
            raise ValueError(f'--weight {item!r}: {value!r} is not a number') from None
    return replace(PAPER_LIKE, **kw)


def _ss_dict(K):
    import control as ct
    K = ct.ss(K)
    return {'A': K.A.tolist(), 'B': K.B.tolist(), 'C': K.C.tolist(), 'D': K.D.tolist()}


def cmd_mu(args):
    from .mu_design import Shaping, design_mu
    case = _case(args.case)
    weights = _weights(args.weight)
    shaping = Shaping(washout=args.washout, washout_order=args.washout_order, lead=args.lead,
                      lead_ratio=args.lead_ratio,
                      notches=tuple(Shaping.parse_notch(n) for n in args.notch or ()))
    initial = _initial_K0(args.initial, case, shaping) if args.initial else None
    t0 = time.perf_counter()
    d = design_mu(case, weights=weights, max_iter=args.max_iter,
                  higher_mode_zeta=args.higher_mode_zeta, shaping=shaping, initial=initial)
    seconds = time.perf_counter() - t0
    name = args.name or f'mu_{case.name}'
    out = Path(args.output or f'{name}.json')
    design = d.design_data()
    design['seconds'] = seconds
    # the full-order controller and the mu curve, for analyze (full vs reduced figures)
    design['full_controller'] = _ss_dict(d.K_full)
    sw = d.sweep
    design['mu_curve'] = {'omega_rad_s': sw.omega, 'upper': sw.upper,
                          'lower': sw.lower if sw.lower is not None else []}
    # the exact command: every option that changes the design (output and name do not)
    cmd = f'design mu --case {args.case}' + ''.join(f' --weight {w}' for w in args.weight or ()) + \
        (f' --max-iter {args.max_iter}' if args.max_iter != 6 else '') + \
        (f' --higher-mode-zeta {args.higher_mode_zeta}' if args.higher_mode_zeta else '') + \
        _washout_args(args) + \
        (f' --lead {args.lead} --lead-ratio {args.lead_ratio}' if args.lead else '') + \
        ''.join(f' --notch {n}' for n in args.notch or ()) + \
        (f' --initial {args.initial}' if args.initial else '') + \
        _file_section_args(args)
    _write_controller(name, 'mu', case, d.K, design, out, provenance={'command': cmd},
                      schedule=_file_schedule(case, args),
                      engage=_engage(args.engage_ramp, args.engage_split, case))
    print(f'wrote {out}')
    if args.figures:
        from . import analysis_plots
        for p in analysis_plots.figures(d.model, {name: d.K}, args.figures, full=d.K_full):
            print(f'figure {p}')
    print(f'RESULT mu_peak={d.mu_peak:.4f} order={d.order} seconds={seconds:.1f}')
    return 0


def _initial_K0(file, case, shaping):
    """The synthesised part K0 that makes controller file ``file``'s K with the shaping
    filter F (K = F K0), for D-K's warm start."""
    from slosh_controller import controller_file
    cf = controller_file.load(controller_file.find(file))
    if cf.case_name != case.name:
        raise ValueError(f'--initial {file}: a controller for case {cf.case_name}, the design '
                         f'is for {case.name}')
    try:
        return shaping.synthesised_part(cf.sys_c(), case.omega0)
    except ValueError:
        raise ValueError(f'--initial {file}: its controller does not contain the shaping filter '
                         f'{shaping.as_dict()}; give the shaping options it was designed with, '
                         'or none') from None


def _add_washout_options(q, where):
    q.add_argument('--washout', type=float, default=0.0, metavar='R',
                   help=f'fixed washout s/(s + R omega0) {where} (zero DC gain; 0: none)')
    q.add_argument('--washout-order', type=int, choices=(1, 2), default=1,
                   help='order of the washout (2: no position offset from a switch-on)')


def _add_file_section_options(q):
    q.add_argument('--schedule-amplitude', type=float, default=0.0, metavar='A',
                   help='amplitude schedule: the linear law acts on at most the slosh force of '
                   'A m of slosh (0: none; linear_controller)')
    q.add_argument('--schedule-stroke', type=float, default=0.0, metavar='X',
                   help='stroke schedule: the linear law moves the platform by at most X m less '
                   'its offset (0: none; linear_controller)')
    q.add_argument('--schedule-omega-ratio', type=float, default=None, metavar='R',
                   help='frequency of the stroke prediction, R omega0 (default: the lowest of '
                   'the box, sqrt(1 - dk))')
    q.add_argument('--engage-ramp', type=float, default=0.0, metavar='S',
                   help="the file's start: state tracking while disengaged, gain ramp of S s "
                   "(0: the node's default, cold start)")
    q.add_argument('--engage-split', action='store_true',
                   help='with --engage-ramp: half the output at engage, the other half half a '
                   'slosh period later (no platform offset or drift from the switch-on)')


def _file_section_option_arity():
    """{option: how many words it takes on a command line} of the file-section options."""
    q = argparse.ArgumentParser(add_help=False)
    _add_file_section_options(q)
    return {o: 0 if a.nargs == 0 else 1 for a in q._actions for o in a.option_strings}


def _washout_args(args):
    """The washout options as the recorded design command spells them."""
    return ((f' --washout {args.washout}' if args.washout else '')
            + (f' --washout-order {args.washout_order}' if args.washout_order != 1 else ''))


def _file_section_args(args):
    """The schedule / engage options as the recorded design command spells them."""
    return ((f' --schedule-amplitude {args.schedule_amplitude}' if args.schedule_amplitude
             else '')
            + (f' --schedule-stroke {args.schedule_stroke}' if args.schedule_stroke else '')
            + (f' --schedule-omega-ratio {args.schedule_omega_ratio}'
               if args.schedule_stroke and args.schedule_omega_ratio is not None else '')
            + (f' --engage-ramp {args.engage_ramp}' if args.engage_ramp else '')
            + (' --engage-split' if args.engage_split else ''))


def _repo_relative(path):
    """``path`` relative to the working directory (the checkout: src/...) when it lies below
    it, else absolute."""
    try:
        return str(Path(path).resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(Path(path).resolve())


def cmd_sections(args):
    """A copy of a controller file with other runtime sections (schedule, engage): the same
    controller, so the design need not be re-run; the recorded command is the source's with
    its file-section options replaced, i.e. the command that makes this file from scratch
    (``design reproduce`` re-runs it)."""
    import shlex
    from slosh_controller import controller_file
    cf = controller_file.load(controller_file.find(args.file))
    command = (cf.provenance or {}).get('command', '')
    argv = shlex.split(command)
    if argv[:1] != ['design'] or len(argv) < 2 or argv[1] not in REPRODUCIBLE:
        raise ValueError(f'{cf.name}: recorded command {command!r} is not a design '
                         f'{" / ".join(REPRODUCIBLE)} command; the new file could not say how '
                         'it is made')
    arity = _file_section_option_arity()
    kept, i = [], 2
    while i < len(argv):
        if argv[i] in arity:             # the source's own sections: replaced below
            i += 1 + arity[argv[i]]
            continue
        kept.append(argv[i])
        i += 1
    new_command = shlex.join(argv[:2] + kept) + _file_section_args(args)
    case = _case(cf.case_name)
    name = args.name or cf.name
    out = Path(args.output or f'{name}.json')
    prov = dict(cf.provenance or {})
    source = _repo_relative(cf.path)
    prov.update({'command': new_command,
                 'sections_from': {'file': source, 'command': command,
                                   'created_utc': prov.get('created_utc'),
                                   'git_commit': prov.get('git_commit')},
                 'sections_command': f'design sections {source}' + _file_section_args(args)})
    for key in ('created_utc', 'git_commit', 'git_dirty'):   # this file's: make_document's
        prov.pop(key, None)
    prov.update(_build_provenance())
    # the source's verify figures were made with its sections: they do not hold for these
    design = {k: v for k, v in (cf.design or {}).items() if k != 'verify'}
    doc = controller_file.make_document(name, cf.structure, case, cf.sys_c(), design=design,
                                        provenance=prov, rates=cf.rates_hz,
                                        schedule=_file_schedule(case, args),
                                        engage=_engage(args.engage_ramp, args.engage_split, case))
    controller_file.save(doc, out)
    print(f'wrote {out} (command: {new_command})')
    return 0


def cmd_fixed(args):
    from .fixed_order import Goals, design_fixed
    from slosh_controller import controller_file
    case = _case(args.case)
    ref = None
    if args.reference:
        ref = controller_file.load(controller_file.find(args.reference))
        if ref.case_name != case.name:
            raise ValueError(f'reference {ref.name} was designed for case {ref.case_name}, not '
                             f'{case.name}')
    goals = Goals(**({'zeta_cl': args.zeta_cl} if args.zeta_cl is not None else {}),
                  higher_modes=not args.no_higher_modes)
    from .mu_design import Shaping
    shaping = Shaping(washout=args.washout, washout_order=args.washout_order).tf(case.omega0)
    t0 = time.perf_counter()
    res = design_fixed(case, reference=ref.sys_c() if ref else None, goals=goals,
                       starts=args.starts, seed=args.seed, initial_set=args.initial_set,
                       shaping=shaping)
    seconds = time.perf_counter() - t0
    name = args.name or f'fixed_{case.name}'
    out = Path(args.output or f'{name}.json')
    design = res.design_data()
    design['seconds'] = seconds
    if ref is not None:
        design['reference'] = ref.name
    design['shaping'] = {'washout': args.washout, 'washout_order': args.washout_order}
    command = f'design fixed --case {args.case}' + \
        (f' --reference {args.reference}' if args.reference else '') + \
        (f' --zeta-cl {args.zeta_cl}' if args.zeta_cl is not None else '') + \
        (' --no-higher-modes' if args.no_higher_modes else '') + \
        f' --starts {args.starts} --seed {args.seed} --initial-set {args.initial_set}' + \
        _washout_args(args) + \
        _file_section_args(args)
    _write_controller(name, 'fixed', case, res.K_shaped, design, out,
                      provenance={'command': command},
                      schedule=_file_schedule(case, args),
                      engage=_engage(args.engage_ramp, args.engage_split, case))
    print(f'wrote {out}')
    print(f'RESULT worst_case_hinf={res.worst_case:.4f} mu_peak={res.mu_peak:.4f} '
          f'params={json.dumps(res.params_dict())} seconds={seconds:.1f}')
    return 0


def cmd_damper(args):
    from .damper import DamperGoals, tune
    case = _case(args.case)
    goals = DamperGoals(pole_damping=args.pole_damping, higher_mode_ratio=args.higher_mode_ratio,
                        max_iter=args.max_iter)
    t0 = time.perf_counter()
    res = tune(case, goals, say=lambda m: print(m, flush=True))
    seconds = time.perf_counter() - t0
    name = args.name or f'damper_{case.name}'
    out = Path(args.output or f'{name}.json')
    design = res.design_data()
    design['seconds'] = seconds
    command = (f'design damper --case {args.case} --pole-damping {args.pole_damping} '
               f'--higher-mode-ratio {args.higher_mode_ratio} --max-iter {args.max_iter}'
               + _file_section_args(args))
    _write_controller(name, 'fixed', case, res.K, design, out, provenance={'command': command},
                      schedule=_file_schedule(case, args),
                      engage=_engage(args.engage_ramp, args.engage_split, case))
    print(f'wrote {out}')
    print(f'RESULT worst_damping={res.worst_damping:.4f} '
          f'worst_other_damping={res.worst_other_damping:.4f} '
          f'higher_mode_decay={res.higher_mode_decay:.5f} order={res.K.nstates} '
          f'params={json.dumps(res.params)} seconds={seconds:.1f}')
    return 0


def _run_case_name(run: Path):
    """The case a bench run was made with (its metrics.json), or None."""
    d = run.parent if run.is_file() else run
    try:
        return json.loads((d / 'metrics.json').read_text()).get('case')
    except (OSError, ValueError, AttributeError):
        return None


def cmd_identify(args):
    from . import identify
    run = Path(args.run)
    data = identify.load_record(run)
    case_name = args.case or _run_case_name(run)
    if not case_name:
        raise ValueError(f'{run}: no --case given and no metrics.json naming one; the case file '
                         'needs the tank, liquid and rig of a base case (--case 600L)')
    case = _case(case_name)
    fit = identify.identify_pulse(data.t, data.acceleration, data.force, case=case,
                                  source=data.source)
    print(fit.report())
    out = Path(args.output) if args.output else (run.parent if run.is_file() else run) / \
        'identified_case.yaml'
    identify.write_case(fit, out, base=case)
    print(f'wrote {out} (base case {case.name})')
    print(f'RESULT m_r={fit.value("m_r"):.2f} k={fit.value("k"):.1f} m_s={fit.value("m_s"):.2f} '
          f'c={fit.value("c"):.3f} omega0={fit.omega0:.4f} residual_rms={fit.residual_rms:.4g}')
    return 0


def _load_files(files, case_name=None):
    """Controller files (paths or shipped names), all for one case; returns (case, [cf])."""
    from slosh_controller import controller_file
    cfs = [controller_file.load(controller_file.find(f)) for f in files]
    names = {cf.case_name for cf in cfs}
    if case_name is None and len(names) > 1:
        raise ValueError(f'the controller files are for different cases {sorted(names)}; '
                         'give --case')
    case = _case(case_name or cfs[0].case_name)
    return case, cfs


def _batch():
    try:
        from slosh_sim import batch
    except ImportError as err:
        raise RuntimeError(f'the batch simulation needs the slosh_sim package ({err})') from None
    return batch


def _fluids(text):
    fluids = tuple(f.strip() for f in text.split(',') if f.strip())
    if not fluids:
        raise ValueError(f'--fluids {text!r}: no fluid model named')
    from slosh_sim.fluid import FLUID_MODELS
    unknown = [f for f in fluids if f not in FLUID_MODELS]
    if unknown:
        raise ValueError(f'--fluids: unknown fluid models {unknown}; have {sorted(FLUID_MODELS)}')
    return fluids


def _fmt(x, digits=3):
    return 'inf' if x == float('inf') else f'{x:.{digits}f}'


def run_batches(case, files, plants, fluids, seed, amplitude, say=print, record=False):
    """The batch simulation of each controller file on the same ``plants`` random plants
    (same seed) and fluids; prints a table per controller and a RESULT line each. Returns
    name -> (controller file, results, pooled statistics)."""
    batch = _batch()
    fluids = _fluids(fluids) if isinstance(fluids, str) else tuple(fluids)
    loop = batch.LoopConfig(initial_amplitude=amplitude)
    out = {}
    for f in files:
        t0 = time.perf_counter()
        cf, results, summary = batch.run_batch(case.name, str(f), plants, fluids, seed, loop,
                                               record=record)
        st = batch.statistics(results)
        say(f'{cf.name} ({cf.structure}, order {cf.order}) on {case.name}: {plants} random '
            f'plants x {",".join(fluids)}, initial amplitude {amplitude} m, seed {seed}, '
            f'{time.perf_counter() - t0:.0f} s')
        rows = [(m, batch.statistics([r for r in results if r.fluid_model == m]))
                for m in fluids] + [('all', st)]
        for m, s in rows:
            say(f'  {m:9s} cycles to 10 % p50 {_fmt(s["cycles_p50"], 2)} p95 '
                f'{_fmt(s["cycles_p95"], 2)} max {_fmt(s["cycles_max"], 2)} | stroke p50 '
                f'{s["stroke_p50"]:.4f} p95 {s["stroke_p95"]:.4f} max {s["stroke_max"]:.4f} m | '
                f'settled {s["settled"]}/{s["runs"]}, engaged {s["engaged"]}, limit violations '
                f'{s["limit_violations"]}')
        say(f'RESULT controller={cf.name} runs={st["runs"]} cycles_p50={_fmt(st["cycles_p50"])} '
            f'cycles_p95={_fmt(st["cycles_p95"])} cycles_max={_fmt(st["cycles_max"])} '
            f'stroke_p50={st["stroke_p50"]:.4f} stroke_p95={st["stroke_p95"]:.4f} '
            f'stroke_max={st["stroke_max"]:.4f} violations={st["limit_violations"]}')
        out[cf.name] = (cf, results, st)
    return out


def _figure_runs(results):
    """Batch results with traces as analysis_plots.figure_time runs."""
    runs = []
    for r in results:
        if not r.engaged:
            continue
        tr = np.asarray(r.trace)
        runs.append({'t': tr[:, 0] - r.engage_time, 'amp': tr[:, 5] / r.amplitude_at_engage,
                     'x': tr[:, 6], 'fluid': r.fluid_model, 'period': r.period,
                     'cycles': r.cycles_to_10pct, 'stroke': r.max_stroke})
    return runs


def cmd_batch(args):
    case, cfs = _load_files(args.files, args.case)
    if args.plants < 1:
        raise ValueError(f'--plants must be >= 1, got {args.plants}')
    res = run_batches(case, [cf.path for cf in cfs], args.plants, args.fluids, args.seed,
                      args.amplitude)
    if args.json:
        import dataclasses
        import math

        def clean(v):
            return None if isinstance(v, float) and not math.isfinite(v) else v
        doc = {'case': case.name, 'plants': args.plants, 'fluids': args.fluids, 'seed': args.seed,
               'initial_amplitude': args.amplitude,
               'controllers': {n: {'statistics': {k: clean(v) for k, v in st.items()},
                                   'runs': [{k: clean(v) for k, v in dataclasses.asdict(r).items()
                                             if k != 'trace'} for r in results]}
                               for n, (cf, results, st) in res.items()}}
        Path(args.json).write_text(json.dumps(doc, indent=1))
        print(f'wrote {args.json}')
    return 0


def cmd_analyze(args):
    from . import analysis
    from .lft_model import build_design_model
    case, cfs = _load_files(args.files, args.case)
    dm = build_design_model(case, _weights(args.weight))
    controllers = {cf.name: cf.sys_c() for cf in cfs}
    if len(controllers) != len(cfs):
        raise ValueError('analyze: two controller files with the same name')
    full = None
    robust = {}
    results = {}
    for cf in cfs:
        K = controllers[cf.name]
        rb = analysis.robustness(dm, K, lower_at=3, lower_every=4 if args.figures else 0)
        robust[cf.name] = rb
        s = rb.summary()
        print(f'{cf.name} ({cf.structure}, order {K.nstates}) on case {case.name}:')
        print(f'  robust stability mu {s["mu_rs_peak"]:.4f} (lower bound {s["mu_rs_lower"]:.4f}) '
              f'at {s["mu_rs_peak_omega"]:.3g} rad/s: stability margin '
              f'{s["stability_margin"]:.3f} (the uncertainty set may grow by that factor)')
        print(f'  robust performance mu {s["mu_rp_peak"]:.4f} (lower bound '
              f'{s["mu_rp_lower"]:.4f}) at {s["mu_rp_peak_omega"]:.3g} rad/s; nominal weighted '
              f'gain {s["nominal_performance_peak"]:.4f}')
        hm = analysis.higher_mode_decay(case, K)
        if hm is not None:
            print('  ' + analysis.describe_higher_modes(hm))
        from .verify import slosh_damping_over_box
        zeta, zeta_at = slosh_damping_over_box(case, K, (5, 3, 3))
        s['zeta_min'] = zeta
        s['higher_mode_decay_min'] = hm['closed_loop_slowest_decay_1_s'] if hm else float('nan')
        s['dc_gain'] = float(np.real(np.asarray(K(0j)).ravel()[0])) if K.nstates else \
            float(K.D[0, 0])
        print(f'  slosh pole damping ratio over the box (5 x 3 x 3 grid): min {zeta:.4f} at '
              + ', '.join(f'{k}={v:.4g}' for k, v in (zeta_at or {}).items())
              + f'; DC gain {s["dc_gain"]:.3g} (m/s^2)/N')
        wc = {'gain': float('nan')}
        if not args.no_worst_case:
            wc = analysis.worst_case_gain(dm, K)
            print(f'  worst-case weighted H-infinity norm over the real parameters (searched, '
                  f'exact norm at the worst point): {wc["gain"]:.4f} at {wc["values"]}')
        results[cf.name] = (s, wc)
        fc = (cf.design or {}).get('full_controller')
        if fc and full is None:
            import control as ct
            full = ct.ss(np.array(fc['A'], dtype=float), np.array(fc['B'], dtype=float),
                         np.array(fc['C'], dtype=float), np.array(fc['D'], dtype=float))
    runs, source = None, ''
    stats = {}
    if args.sim > 0:
        res = run_batches(case, [cf.path for cf in cfs], args.sim, args.fluids, args.seed,
                          args.amplitude, record=bool(args.figures))
        for name, (cf, rr, st) in res.items():
            stats[name] = st
        if args.figures:
            runs = {name: _figure_runs(rr) for name, (cf, rr, st) in res.items()}
            source = f'batch simulation, {args.sim} plants x {args.fluids}'
    else:
        for name, K in controllers.items():
            ms = analysis.batch_linear(dm, K, analysis.random_values(dm, 20, seed=args.seed),
                                       amplitude=args.amplitude)
            st = analysis.run_statistics([m.cycles_to_10pct for m in ms], [m.stroke for m in ms])
            print(f'  {name}: linear design model, 20 random plants (A0 {args.amplitude} m): '
                  f'cycles to 10 % p50 {st["cycles_p50"]:.2f} p95 {st["cycles_p95"]:.2f} max '
                  f'{st["cycles_max"]:.2f}; stroke p95 {st["stroke_p95"]:.4f} max '
                  f'{st["stroke_max"]:.4f} m')
            stats[name] = st
    if args.figures:
        from . import analysis_plots
        for p in analysis_plots.figures(dm, controllers, args.figures, full=full, runs=runs,
                                        seed=args.seed, robust=robust, source=source):
            print(f'figure {p}')
    for name, (s, wc) in results.items():
        st = stats[name]
        print(f'RESULT controller={name} mu_rs={s["mu_rs_peak"]:.4f} '
              f'stability_margin={s["stability_margin"]:.3f} mu_rp={s["mu_rp_peak"]:.4f} '
              f'worst_case_gain={wc["gain"]:.4f} cycles_p95={_fmt(st["cycles_p95"], 2)} '
              f'stroke_p95={st["stroke_p95"]:.4f} zeta_min={s["zeta_min"]:.4f} '
              f'higher_mode_decay_min={s["higher_mode_decay_min"]:.4f} '
              f'dc_gain={s["dc_gain"]:.3g}')
    return 0


def cmd_verify(args):
    from . import verify as vf
    case, cfs = _load_files([args.file], args.case)
    cf = cfs[0]
    from slosh_controller import controller_file
    cf = controller_file.load(cf.path, expected_dt=0.005)
    if args.plants < 0:
        raise ValueError(f'--plants must be >= 0, got {args.plants}')
    plants = ([vf.parse_plant(args.plant, case)] if args.plant
              else vf.box_plants(case, args.plants, args.seed))
    fluids = _fluids(args.fluids)
    scenarios = tuple(s.strip() for s in args.scenario.split(',') if s.strip())
    bad = [s for s in scenarios if s not in vf.SCENARIOS]
    if bad or not scenarios:
        raise ValueError(f'--scenario: {bad or args.scenario!r}; have {", ".join(vf.SCENARIOS)}')
    phases = 1 if args.as_graph else args.phases
    print(f'verify {cf.name} ({cf.structure}, order {cf.order}) on {case.name}: {len(plants)} '
          f'plants x {",".join(fluids)} x {",".join(scenarios)} x '
          f'{"the graph schedule" if args.as_graph else f"{phases} engage instants"}', flush=True)
    res = vf.verify(cf, case, plants, fluids, scenarios, phases, free_motion=args.free_motion,
                    control_s=args.control_s, as_graph=args.as_graph, seed=args.seed,
                    linear_checks=not args.no_linear, metric=args.metric,
                    workers=args.workers, say=lambda m: print(m, flush=True))
    st = res.statistics()
    for fluid in fluids:
        for sc in scenarios:
            rs = [r.result for r in res.runs if r.fluid == fluid and r.scenario == sc]
            from .analysis import run_statistics
            s = run_statistics([r.cycles_to_10pct for r in rs], [r.max_stroke for r in rs])
            print(f'  {fluid:10s} {sc:8s} cycles p50 {_fmt(s["cycles_p50"], 2)} p95 '
                  f'{_fmt(s["cycles_p95"], 2)} max {_fmt(s["cycles_max"], 2)} | stroke max '
                  f'{s["stroke_max"]:.4f} m | engaged {sum(r.engaged for r in rs)}/{len(rs)}, '
                  f'violations {sum(r.limit_violations for r in rs)}')
    if len(case.modes) > 1 and args.metric != 'first_mode':
        from .analysis import higher_mode_floor
        floor = ', '.join(f'{100 * f:.1f} % at {w / case.omega0:.2f} w0'
                          for w, f in higher_mode_floor(case, 0.25))
        print(f'  for reference, an ideal first-mode damper at zeta 0.25 leaves the modes n >= 2 '
              f'at {floor} of the amplitude (analysis.higher_mode_floor)')
    if not args.no_linear:
        at = ', '.join(f'{k}={v:.4g}' for k, v in res.zeta_at.items())
        print(f'  linear loop: slosh pole damping ratio min {res.zeta_min:.4f} at {at}; '
              f'higher modes slowest decay {res.higher_mode_decay_min:.4f} 1/s')
    print('  batch speed (simulated s per wall s | per CPU s, all runs of a fluid at once): ' +
          ', '.join(f'{f} {sp:.0f} | {cpu:.0f} ({n} runs)'
                    for f, (sp, n, cpu) in res.speeds.items()) +
          f'; {res.seconds:.0f} s in all')
    if args.figures != 'none':
        from .verify_plots import figure_cycles_over_box
        path = figure_cycles_over_box(res, Path(args.figures) / f'{cf.name}_verify.png')
        print(f'figure {path}')
    if args.json:
        import math

        def clean(v):
            return None if isinstance(v, float) and not math.isfinite(v) else v
        doc = {'controller': cf.name, 'case': case.name, 'seed': args.seed, 'metric': args.metric,
               'statistics': {k: clean(v) for k, v in st.items()},
               'zeta_min': clean(res.zeta_min), 'zeta_at': res.zeta_at,
               'higher_mode_decay_min': clean(res.higher_mode_decay_min),
               'speeds': {f: {'simulated_s_per_wall_s': sp, 'simulated_s_per_cpu_s': cpu,
                              'runs': n} for f, (sp, n, cpu) in res.speeds.items()},
               'runs': [{'label': r.label, 'cycles_to_10pct': clean(r.result.cycles_to_10pct),
                         'max_stroke': r.result.max_stroke, 'engaged': r.result.engaged,
                         'engage_time': clean(r.result.engage_time),
                         'final_position_m': clean(r.result.final_position),
                         'amplitude_at_engage': clean(r.result.amplitude_at_engage)}
                        for r in res.runs]}
        Path(args.json).write_text(json.dumps(doc, indent=1))
        print(f'wrote {args.json}')
    line = res.result_line()
    if args.metric == 'first_mode':
        # the higher modes in the time domain: their amplitude at the end of the control time
        # against the one at engage, worst run (< 1: they decayed)
        ratios = [r.result.higher_mode_amplitude_final / r.result.higher_mode_amplitude_at_engage
                  for r in res.runs if r.result.engaged and r.fluid in ('two_mode', 'multimodal')
                  and r.result.higher_mode_amplitude_at_engage > 1e-4]
        hm_ratio = max(ratios) if ratios else float('nan')
        print(f'  higher modes (two_mode, multimodal; amplitude at engage > 0.1 mm): final / '
              f'engage amplitude max {hm_ratio:.3f} over {len(ratios)} runs')
        line += f' metric=first_mode higher_mode_ratio_max={hm_ratio:.3f}'
    elif args.metric == 'x_coupled':
        # the modes without a horizontal force: what no x motion reaches, in % of the energy
        # amplitude at engage (the floor under the energy metric's 10 %)
        at, final = [], []
        for r in res.runs:
            q = r.result
            if q.engaged and r.fluid == 'multimodal':
                total = np.hypot(q.amplitude_at_engage, q.higher_mode_amplitude_at_engage)
                at.append(100 * q.higher_mode_amplitude_at_engage / total)
                final.append(100 * q.higher_mode_amplitude_final / total)
        if at:
            print(f'  modes without a horizontal force (multimodal): {max(at):.1f} % of the '
                  f'energy amplitude at engage, {max(final):.1f} % at the end (max over '
                  f'{len(at)} runs)')
        nan = float('nan')
        line += (f' metric=x_coupled uncoupled_pct_at_engage_max={max(at, default=nan):.1f}'
                 f' uncoupled_pct_final_max={max(final, default=nan):.1f}')
    print(line)
    return 0


def cmd_compare_dkpy(args):
    from .compare import compare_dkpy
    compare_dkpy(_case(args.case), print, iterations=args.iterations, fit_order=args.fit_order)
    return 0


# design commands a file can be re-made by, and the design figure that must come out the same
REPRODUCIBLE = {'mu': 'mu_peak', 'fixed': 'mu_peak', 'damper': 'worst_damping'}


def cmd_reproduce(args):
    """Re-run the ``design mu`` / ``design fixed`` command a controller file records, on this
    checkout, into a temporary file; compare its mu peak (within ``--tol``) and order."""
    import shlex
    import tempfile
    from slosh_controller import controller_file
    cf = controller_file.load(controller_file.find(args.file))
    prov = cf.provenance or {}
    command = prov.get('command')
    if not command:
        raise ValueError(f'{cf.name}: the file records no design command (provenance: '
                         f'{sorted(prov)}); it cannot be reproduced')
    argv = shlex.split(command)
    if argv[:1] != ['design'] or len(argv) < 2 or argv[1] not in REPRODUCIBLE:
        raise ValueError(f'{cf.name}: recorded command {command!r} is not a design '
                         f'{" / ".join(REPRODUCIBLE)} command')
    figure = REPRODUCIBLE[argv[1]]
    recorded = (cf.design or {}).get(figure)
    if recorded is None:
        raise ValueError(f'{cf.name}: the file records no design.{figure} to compare with')
    print(f'{cf.name}: recorded command "{command}" at commit {prov.get("git_commit", "?")}'
          f'{" (uncommitted changes)" if prov.get("git_dirty") else ""}; recorded {figure} '
          f'{recorded:.4f}, order {cf.order}')
    threads_recorded = str(prov.get('blas_threads', '')).strip()
    threads = int(threads_recorded) if threads_recorded.isdigit() else None
    threads_now = blas_threads()
    if threads is None:
        print(f'  the file does not say how many BLAS threads made it; this run uses '
              f'{threads_now}, as this process')
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / f'{cf.name}.json'
        rerun = argv[1:] + ['-o', str(out), '--name', cf.name]
        if threads is None or threads == threads_now:
            code = main(rerun)
        else:
            # OpenBLAS takes its thread count at start-up: a process of its own
            print(f'  re-run in a process with {threads} BLAS threads, as recorded (this one '
                  f'has {threads_now})', flush=True)
            env = {**os.environ, 'PYTHONPATH': os.pathsep.join(p for p in sys.path if p)}
            env.update({name: str(threads) for name in BLAS_THREAD_VARIABLES})
            code = subprocess.run([sys.executable, '-c', 'import sys; from slosh_design.cli '
                                   'import main; sys.exit(main(sys.argv[1:]))', *rerun],
                                  env=env).returncode
        if code:
            raise RuntimeError(f'{cf.name}: the recorded command failed (exit {code})')
        new = controller_file.load(out)
    now = float(new.design[figure])
    ok = abs(now - float(recorded)) <= args.tol and new.order == cf.order
    label = 'mu' if figure == 'mu_peak' else figure
    print(f'RESULT reproduce={cf.name} ok={ok} {label}_recorded={float(recorded):.4f} '
          f'{label}_now={now:.4f} order_recorded={cf.order} order_now={new.order} '
          f'commit_recorded={prov.get("git_commit", "?")} '
          f'commit_now={new.provenance.get("git_commit", "?")} '
          f'blas_threads_recorded={threads_recorded or "unknown"} '
          f'blas_threads_now={new.provenance.get("blas_threads", "?")}')
    return 0 if ok else 1


def build_parser():
    p = argparse.ArgumentParser(prog='bench design', description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest='command', required=True)
    q = sub.add_parser('mu', help='mixed-mu D-K design with reduction')
    q.add_argument('--case', default='600L')
    q.add_argument('-o', '--output')
    q.add_argument('--name')
    q.add_argument('--max-iter', type=int, default=6)
    q.add_argument('--figures', help='directory for PNG figures')
    q.add_argument('--weight', action='append', metavar='NAME=VALUE',
                   help='override a weight parameter of weights.py (repeatable)')
    q.add_argument('--higher-mode-zeta', type=float, default=None, metavar='Z',
                   help='put the slosh modes n >= 2 into the design model with damping ratio Z')
    _add_washout_options(q, 'in series')
    q.add_argument('--lead', type=float, default=0.0, metavar='R',
                   help='fixed lead section centred at R omega0 in series (0: none)')
    q.add_argument('--lead-ratio', type=float, default=4.0, help='its pole/zero ratio')
    q.add_argument('--initial', metavar='FILE',
                   help='start D-K from this controller file (or shipped name) instead of the '
                   'unscaled H-infinity controller; the best controller seen is kept, so the '
                   'result is never worse than FILE on the design weights')
    q.add_argument('--notch', action='append', metavar='R:ZZ:ZP',
                   help='fixed notch at R omega0 (zero / pole damping) in series (repeatable)')
    _add_file_section_options(q)
    q.set_defaults(func=cmd_mu)
    q = sub.add_parser('damper', help='fixed-structure damper tuned for the worst-case slosh '
                       'damping over the box (slosh_design.damper)')
    q.add_argument('--case', default='600L')
    q.add_argument('-o', '--output')
    q.add_argument('--name')
    q.add_argument('--pole-damping', type=float, default=0.1,
                   help='smallest damping ratio of the other closed-loop poles above omega0/2 '
                   '(default 0.1)')
    q.add_argument('--higher-mode-ratio', type=float, default=0.1,
                   help='the modes n >= 2 decay at least at this times their own rate '
                   '(default 0.1)')
    q.add_argument('--max-iter', type=int, default=500, help='Nelder-Mead iterations per start')
    _add_file_section_options(q)
    q.set_defaults(func=cmd_damper)
    q = sub.add_parser('fixed', help='fixed-structure robust tuning')
    q.add_argument('--case', default='600L')
    q.add_argument('--reference', help='mu controller file (impulse-response goal)')
    q.add_argument('-o', '--output')
    q.add_argument('--name')
    q.add_argument('--starts', type=int, default=4, help='tuned starting shapes (default 4)')
    q.add_argument('--seed', type=int, default=0)
    q.add_argument('--zeta-cl', type=float, default=None,
                   help='closed-loop damping goal near omega0 (default: Goals.zeta_cl)')
    q.add_argument('--no-higher-modes', action='store_true',
                   help='drop the constraint that the slosh modes n >= 2 keep decaying')
    q.add_argument('--initial-set', choices=('corners', 'nominal'), default='corners',
                   help='model set of the first round (default: nominal and box corners)')
    _add_washout_options(q, 'in series with the structure')
    _add_file_section_options(q)
    q.set_defaults(func=cmd_fixed)
    q = sub.add_parser('sections', help="a controller file with other runtime sections "
                       "(schedule, engage), the controller unchanged")
    q.add_argument('file', metavar='FILE', help='controller file or shipped name')
    q.add_argument('-o', '--output')
    q.add_argument('--name')
    _add_file_section_options(q)
    q.set_defaults(func=cmd_sections)
    q = sub.add_parser('identify', help='identify m_r, k, m_s, c from a pulse record')
    q.add_argument('run', help='run directory (with an MCAP file), .mcap or .csv')
    q.add_argument('-o', '--output', help='case file to write')
    q.add_argument('--case', help='base case (tank, liquid, rig, uncertainty) of the written '
                   'file; default: the case in the run\'s metrics.json')
    q.set_defaults(func=cmd_identify)
    q = sub.add_parser('analyze', help='analyse controller files (margins, mu, worst case, '
                       'time simulations, figures)')
    q.add_argument('files', nargs='+', metavar='FILE', help='controller files or shipped names')
    q.add_argument('--case', help='case (default: the first file\'s)')
    q.add_argument('--figures', help='directory for PNG figures')
    q.add_argument('--sim', type=int, default=10, help='random plants for the batch time '
                   'simulation (per fluid); 0: linear design model only')
    q.add_argument('--fluids', default='linear,pendulum')
    q.add_argument('--amplitude', type=float, default=0.06, help='initial slosh amplitude (m)')
    q.add_argument('--seed', type=int, default=1)
    q.add_argument('--no-worst-case', action='store_true', help='skip the worst-case search')
    q.add_argument('--weight', action='append', metavar='NAME=VALUE',
                   help='performance weight of the robust-performance mu (as design mu; '
                   'default: weights.py), e.g. the weights a file was designed with')
    q.set_defaults(func=cmd_analyze)
    q = sub.add_parser('batch', help='batch closed-loop simulation on random uncertain plants')
    q.add_argument('files', nargs='+', metavar='FILE', help='controller files or shipped names')
    q.add_argument('--case', help='case (default: the first file\'s)')
    q.add_argument('--plants', type=int, default=50)
    q.add_argument('--fluids', default='linear,pendulum')
    q.add_argument('--seed', type=int, default=0)
    q.add_argument('--amplitude', type=float, default=0.06, help='initial slosh amplitude (m); '
                   'the controller engages at the next force maximum after 0.5 s')
    q.add_argument('--json', help='write statistics and runs here')
    q.set_defaults(func=cmd_batch)
    q = sub.add_parser('verify', help='time-domain verification over the uncertainty box '
                       '(vectorised batch simulation)')
    q.add_argument('file', metavar='FILE', help='controller file or shipped name')
    q.add_argument('--case', help="case (default: the file's)")
    q.add_argument('--plants', type=int, default=4, help='random plants besides the 8 box '
                   'corners and the nominal plant (default 4)')
    q.add_argument('--seed', type=int, default=0, help='seed of the random plants and the noise')
    q.add_argument('--plant', help='one given plant instead of the box: k=1.15,m_r=0.9,delay=0.03 '
                   '(k, m_r relative, delay in s)')
    q.add_argument('--fluids', '--fluid', default=','.join(
        ('linear', 'pendulum', 'two_mode', 'multimodal')), help='fluid models (comma list)')
    q.add_argument('--scenario', default='standard,large', help='standard, large or both')
    q.add_argument('--phases', type=int, default=4, help='engage instants spread over one '
                   'slosh period (default 4)')
    q.add_argument('--free-motion', type=float, default=1.0, help='s of free motion between '
                   'the excitation and the first engage instant (default 1)')
    q.add_argument('--control-s', type=float, default=8.0, help='s of control after engage')
    q.add_argument('--as-graph', action='store_true', help="the graph's schedule: the scenario "
                   "file's free motion and control time, tare, engage at the force maximum")
    q.add_argument('--no-linear', action='store_true', help='skip zeta_min and the higher-mode '
                   'check (linear loop)')
    q.add_argument('--figures', default='runs/verify', help="directory of the figure ('none': "
                   'no figure)')
    q.add_argument('--json', help='write statistics and every run here')
    q.add_argument('--metric', choices=AMPLITUDE_METRICS, default='x_coupled',
                   help="amplitude of the cycles: 'x_coupled' (default: the modes with a "
                   "horizontal force, those x motion reaches), 'energy' (all modes) or "
                   "'first_mode' (the first mode alone, the higher modes judged separately); "
                   'docs/verification.md')
    q.add_argument('--workers', type=int, help='threads sharing the runs (default: one per '
                   'core, at most 2; the results do not depend on it)')
    q.set_defaults(func=cmd_verify)
    q = sub.add_parser('compare-dkpy', help='dkpy next to ours on the same problem')
    q.add_argument('--case', default='600L')
    q.add_argument('--iterations', type=int, default=3, help="dkpy's D-K iterations")
    q.add_argument('--fit-order', type=int, default=4, help='D-scale fit order (both)')
    q.set_defaults(func=cmd_compare_dkpy)
    q = sub.add_parser('reproduce', help='re-run the design command a controller file records '
                       'and compare the result')
    q.add_argument('file', metavar='FILE', help='controller file or shipped name')
    q.add_argument('--tol', type=float, default=1e-3, help='allowed mu peak difference')
    q.set_defaults(func=cmd_reproduce)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError, RuntimeError) as err:
        print(f'design {args.command}: {err}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
