"""The parameter tables of every node of the graph, and docs/parameters.md generated from them.

    source install/setup.bash; .venv/bin/python tools/benchlib/paramdoc.py [--check]
    (--check: exit 1 if the file is not what the tables give)
"""
import argparse
from pathlib import Path
import sys

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / 'docs' / 'parameters.md'


def tables():
    """{node name: (package, module of the table, table)} of every node in the graph."""
    from hexapod_driver import bridge_params, load_cell_pipeline
    from slosh_controller import controller_core, estimator, stroke_loop, sequencer_node
    from slosh_sim import rig_sim_node
    return {
        'force_sensor': ('hexapod_driver', 'hexapod_driver.load_cell_pipeline',
                         load_cell_pipeline.PARAMETERS),
        'command_bridge': ('hexapod_driver', 'hexapod_driver.bridge_params',
                           bridge_params.PARAMETERS),
        'slosh_estimator': ('slosh_controller', 'slosh_controller.estimator',
                            estimator.PARAMETERS),
        'slosh_controller': ('slosh_controller', 'slosh_controller.controller_core',
                             controller_core.PARAMETERS),
        'stroke_loop': ('slosh_controller', 'slosh_controller.stroke_loop', stroke_loop.PARAMETERS),
        'sequencer': ('slosh_controller', 'slosh_controller.sequencer_node',
                      sequencer_node.PARAMETERS),
        'rig_sim': ('slosh_sim', 'slosh_sim.rig_sim_node',
                    rig_sim_node.PARAMETERS + rig_sim_node.FAULT_SPECS),
    }


def _value(v):
    if isinstance(v, str):
        return f"`'{v}'`" if v == '' else f'`{v}`'
    if isinstance(v, bool):
        return f'`{str(v).lower()}`'
    return f'`{v!r}`'


def _range(s):
    return '' if s.low is None else f'{s.low:g} .. {s.high:g}'


def _rows(table, shared_names=()):
    out = ['| name | default | range | run time | description |', '|---|---|---|---|---|']
    for s in table:
        if s.name in shared_names:
            continue
        out.append(f'| `{s.name}` | {_value(s.default)} | {_range(s)} | '
                   f'{"" if s.read_only else "yes"} | {s.description} |')
    return out


def render():
    from slosh_common.params import SHARED
    shared = {s.name for s in SHARED}
    lines = ['# Parameters of the bench nodes', '',
             'Generated from the nodes\' parameter tables (`slosh_common.params.ParamSpec`) by '
             '`tools/benchlib/paramdoc.py`; do not edit by hand (`tests/test_parameters.py` '
             'fails when this file is out of date).', '',
             'Parameter files hold only deviations from these defaults, loaded in this order: '
             '`slosh_bringup/config/bench.yaml` (shared, `/**`), the node\'s own '
             '`<package>/config/<node>.yaml`, then `slosh_bringup/config/sim.yaml` (simulation; '
             'on the wall clock also `sim_wall_clock.yaml`, looser time-outs) '
             'or `slosh_bringup/config/rig_hardware.yaml` (the rig), then overrides. '
             '"run time": may be set while the node runs (`ros2 param set`); the others are read '
             'at start.', '',
             '## Shared by every node', '', *_rows(SHARED), '']
    for node, (package, module, table) in tables().items():
        shared_here = [s.name for s in table if s.name in shared]
        lines += [f'## {node} ({package})', '',
                  f'Table: `{module}.PARAMETERS`' + (
                      f'; also takes the shared {", ".join(f"`{n}`" for n in shared_here)}.'
                      if shared_here else '.'), '',
                  *_rows(table, shared), '']
    return '\n'.join(lines).rstrip('\n') + '\n'


def main(argv=None):
    for package in ('slosh_common', 'slosh_model', 'hexapod_driver', 'slosh_controller',
                    'slosh_sim'):
        if str(ROOT / 'src' / package) not in sys.path:
            sys.path.insert(0, str(ROOT / 'src' / package))
    parser = argparse.ArgumentParser(prog='benchlib.paramdoc', description=__doc__.split('\n')[0])
    parser.add_argument('--check', action='store_true')
    args = parser.parse_args(argv)
    text = render()
    if args.check:
        current = DOC.read_text() if DOC.exists() else ''
        if current != text:
            print(f'{DOC} is out of date: python -m benchlib.paramdoc', file=sys.stderr)
            return 1
        return 0
    DOC.write_text(text)
    print(f'wrote {DOC}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
