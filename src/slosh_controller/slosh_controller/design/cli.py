"""Command line of the design toolchain: ``./bench design <command> ...`` calls ``main(argv)``.

    mu --case 600L -o FILE            mixed-mu D-K design, reduced; prints RESULT mu_peak=...
    fixed --case 600L --reference MU_FILE -o FILE
                                      fixed-structure robust tuning (paper's structure)
    identify RUN [-o CASE_FILE] [--case 600L]
                                      m_r, k, m_s, c from an acceleration-pulse record
    analyze FILE [--figures DIR]      margins, worst-case gain, linear engage statistics, PNGs
    compare-dkpy [--case 600L]        dkpy's D-K (complex blocks only) next to ours, same problem
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

__all__ = ['main']


def _case(name):
    from slosh_controller.plant_case import load_case
    return load_case(name)


def _write_controller(name, structure, case, K, design, path, provenance=None):
    """Through slosh_controller.controller_file (continuous + Tustin at 200 and 500 Hz)."""
    from slosh_controller import controller_file
    doc = controller_file.make_document(name, structure, case, K, design=design,
                                        provenance={'tool': 'slosh_controller.design.cli',
                                                    **(provenance or {})})
    controller_file.save(doc, path)
    return doc


def cmd_mu(args):
    from .mu_design import design_mu
    case = _case(args.case)
    t0 = time.perf_counter()
    d = design_mu(case, max_iter=args.max_iter)
    seconds = time.perf_counter() - t0
    name = args.name or f'mu_{case.name}'
    out = Path(args.output or f'{name}.json')
    design = d.design_data()
    design['seconds'] = seconds
    _write_controller(name, 'mu', case, d.K, design, out,
                      provenance={'command': 'design mu --case ' + args.case})
    print(f'wrote {out}')
    if args.figures:
        from . import analysis
        for p in analysis.figures(d.model, {name: d.K}, args.figures, full=d.K_full):
            print(f'figure {p}')
    print(f'RESULT mu_peak={d.mu_peak:.4f} order={d.order} seconds={seconds:.1f}')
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
    t0 = time.perf_counter()
    res = design_fixed(case, reference=ref.sys_c() if ref else None, goals=goals,
                       starts=args.starts, seed=args.seed, initial_set=args.initial_set)
    seconds = time.perf_counter() - t0
    name = args.name or f'fixed_{case.name}'
    out = Path(args.output or f'{name}.json')
    design = res.design_data()
    design['seconds'] = seconds
    if ref is not None:
        design['reference'] = ref.name
    command = f'design fixed --case {args.case}' + \
        (f' --reference {args.reference}' if args.reference else '') + \
        (f' --zeta-cl {args.zeta_cl}' if args.zeta_cl is not None else '') + \
        (' --no-higher-modes' if args.no_higher_modes else '') + \
        f' --starts {args.starts} --seed {args.seed} --initial-set {args.initial_set}'
    _write_controller(name, 'fixed', case, res.K, design, out, provenance={'command': command})
    print(f'wrote {out}')
    print(f'RESULT worst_case_hinf={res.worst_case:.4f} mu_peak={res.mu_peak:.4f} '
          f'params={json.dumps(res.params_dict())} seconds={seconds:.1f}')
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


def cmd_analyze(args):
    from slosh_controller import controller_file
    from . import analysis
    from .lft_model import build_design_model
    cf = controller_file.load(controller_file.find(args.file))
    case = _case(args.case or cf.case_name)
    K = cf.sys_c()
    dm = build_design_model(case)
    rb = analysis.robustness(dm, K)
    s = rb.summary()
    print(f'{cf.name} ({cf.structure}, order {K.nstates}) on case {case.name}:')
    print(f'  robust stability mu {s["mu_rs_peak"]:.4f} (lower {s["mu_rs_lower"]:.4f}) at '
          f'{s["mu_rs_peak_omega"]:.3g} rad/s: stability margin {s["stability_margin"]:.3f}')
    print(f'  robust performance mu {s["mu_rp_peak"]:.4f} (lower {s["mu_rp_lower"]:.4f}) at '
          f'{s["mu_rp_peak_omega"]:.3g} rad/s; nominal weighted gain '
          f'{s["nominal_performance_peak"]:.4f}')
    wc = analysis.worst_case_gain(dm, K)
    print(f'  worst-case weighted H-infinity norm over the real parameters (searched): '
          f'{wc["gain"]:.4f} at {wc["values"]}')
    vals = analysis.random_values(dm, args.plants, seed=args.seed)
    ms = analysis.batch_linear(dm, K, vals, amplitude=args.amplitude)
    cyc = np.array([m.cycles_to_10pct for m in ms])
    st = np.array([m.stroke for m in ms])
    print(f'  linear engage response on {len(ms)} random plants (A0 {args.amplitude} m, with '
          f'the stroke loop): cycles to 10 % median {np.median(cyc):.2f} p95 '
          f'{np.percentile(cyc, 95):.2f} max {cyc.max():.2f}; stroke median {np.median(st):.4f} '
          f'p95 {np.percentile(st, 95):.4f} max {st.max():.4f} m')
    if args.figures:
        for p in analysis.figures(dm, {cf.name: K}, args.figures):
            print(f'  figure {p}')
    print(f'RESULT mu_rs={s["mu_rs_peak"]:.4f} mu_rp={s["mu_rp_peak"]:.4f} '
          f'cycles_p95={np.percentile(cyc, 95):.2f} stroke_p95={np.percentile(st, 95):.4f}')
    return 0


def cmd_compare_dkpy(args):
    from .compare import compare_dkpy
    compare_dkpy(_case(args.case), print)
    return 0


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
    q.set_defaults(func=cmd_mu)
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
    q.set_defaults(func=cmd_fixed)
    q = sub.add_parser('identify', help='identify m_r, k, m_s, c from a pulse record')
    q.add_argument('run', help='run directory (with an MCAP file), .mcap or .csv')
    q.add_argument('-o', '--output', help='case file to write')
    q.add_argument('--case', help='base case (tank, liquid, rig, uncertainty) of the written '
                   'file; default: the case in the run\'s metrics.json')
    q.set_defaults(func=cmd_identify)
    q = sub.add_parser('analyze', help='analyse a controller file')
    q.add_argument('file')
    q.add_argument('--case')
    q.add_argument('--figures')
    q.add_argument('--plants', type=int, default=10)
    q.add_argument('--amplitude', type=float, default=0.055)
    q.add_argument('--seed', type=int, default=1)
    q.set_defaults(func=cmd_analyze)
    q = sub.add_parser('compare-dkpy', help='dkpy next to ours on the same problem')
    q.add_argument('--case', default='600L')
    q.set_defaults(func=cmd_compare_dkpy)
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
