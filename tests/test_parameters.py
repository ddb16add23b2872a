"""The nodes' parameter tables: docs/parameters.md is generated from them and up to date, every
key of every parameter file under src/*/config is a parameter some table knows (with a value of
its type and range, different from the default), every node declares through its table, and the
facts stated once are stated once."""
import ast
from pathlib import Path

import pytest
import yaml

from benchlib import paramdoc
from slosh_common.params import CASE, CONTROL_RATE, SHARED, ParamSpec, defaults, table

ROOT = Path(__file__).resolve().parents[1]
CONFIG_FILES = sorted(ROOT.glob('src/*/config/*.yaml'))
NODE_FILES = sorted(ROOT.glob('src/*/*/*_node.py'))


@pytest.fixture(scope='module')
def tables():
    return paramdoc.tables()


def _flat(d, prefix=''):
    for k, v in d.items():
        if isinstance(v, dict):
            yield from _flat(v, f'{prefix}{k}.')
        else:
            yield f'{prefix}{k}', v


def test_parameters_doc_is_generated_from_the_tables():
    assert paramdoc.DOC.read_text() == paramdoc.render(), (
        'docs/parameters.md is out of date: .venv/bin/python tools/benchlib/paramdoc.py')


def test_every_node_of_the_graph_has_a_table(tables):
    graph = yaml.safe_load((ROOT / 'src/slosh_bringup/config/graph.yaml').read_text())
    assert sorted(n['name'] for n in graph['nodes']) == sorted(tables)


@pytest.mark.parametrize('path', CONFIG_FILES, ids=lambda p: str(p.relative_to(ROOT)))
def test_config_keys_are_known_and_deviate_from_the_defaults(path, tables):
    doc = yaml.safe_load(path.read_text()) or {}
    problems = []
    for top, body in doc.items():
        if not isinstance(body, dict) or 'ros__parameters' not in body:
            continue                       # not a parameter section (graph.yaml)
        if top == '/**':
            # the shared file applies to every node: only shared parameters; a node's own file
            # with a wildcard: that node's table
            node = path.stem
            known = {s.name: s for s in (tables[node][2] if node in tables else SHARED)}
        elif top in tables:
            known = {s.name: s for s in tables[top][2]}
        else:
            problems.append(f'{top}: no node of that name')
            continue
        for key, value in _flat(body['ros__parameters'] or {}):
            spec = known.get(key)
            if spec is None:
                problems.append(f'{top}.{key}: no such parameter')
                continue
            try:
                value = spec.check(value)
            except ValueError as err:
                problems.append(f'{top}.{key}: {err}')
                continue
            if value == spec.default:
                problems.append(f'{top}.{key}: {value!r} is the default (files hold deviations)')
    assert not problems, f'{path.relative_to(ROOT)}: ' + '; '.join(problems)


def test_every_node_declares_through_its_table():
    """One declaration style: no node file calls declare_parameter itself."""
    found = []
    for path in NODE_FILES:
        for node in ast.walk(ast.parse(path.read_text())):
            if (isinstance(node, ast.Attribute) and node.attr in ('declare_parameter',
                                                                  'declare_parameters')):
                found.append(f'{path.relative_to(ROOT)}:{node.lineno}')
    assert not found, found


def test_shared_parameters_are_the_same_spec_in_every_table(tables):
    for node, (_, _, t) in tables.items():
        for s in t:
            if s.name == 'control_rate_hz':
                assert s is CONTROL_RATE, node
            if s.name == 'case':
                assert s is CASE, node


def test_one_stroke_envelope(tables):
    """The bridge's stroke limit is the default of everyone who needs the envelope."""
    from hexapod_driver.command_shaper import ShaperParameters
    from slosh_sim import batch
    stroke = defaults(tables['command_bridge'][2])['stroke_limit']
    rig = defaults(tables['rig_sim'][2])
    assert ShaperParameters().stroke == stroke
    assert rig['setpoint_limits.stroke'] == stroke
    assert batch.SETPOINT_LIMITS.stroke == stroke
    assert rig['rig_limits.stroke'] > stroke          # the rig's own end of travel is beyond


def test_sim_tuning_is_only_in_the_simulation_file(tables):
    """The controller's estimate watchdog defaults to the rig's value; sim_wall_clock.yaml
    loosens it for the wall clock only (a run in simulated time keeps the rig's, as the rig
    does: rig_hardware.yaml does not inherit it)."""
    wall = yaml.safe_load((ROOT / 'src/slosh_bringup/config/sim_wall_clock.yaml').read_text())
    sim = yaml.safe_load((ROOT / 'src/slosh_bringup/config/sim.yaml').read_text())
    rig = yaml.safe_load((ROOT / 'src/slosh_bringup/config/rig_hardware.yaml').read_text())
    assert defaults(tables['slosh_controller'][2])['estimate_timeout_s'] == 0.05
    assert wall['slosh_controller']['ros__parameters']['estimate_timeout_s'] == 0.25
    assert 'slosh_controller' not in sim and 'slosh_controller' not in rig
    from benchlib.graph import node_specs
    files = {clock: [Path(f).name for f in {s.name: s for s in node_specs(
        use_sim=True, sim_clock=clock == 'sim')}['slosh_controller'].param_files]
        for clock in ('wall', 'sim')}
    assert files['wall'][-2:] == ['sim.yaml', 'sim_wall_clock.yaml']
    assert files['sim'][-1] == 'sim.yaml' and 'sim_wall_clock.yaml' not in files['sim']


def test_param_spec_checks_type_and_range():
    s = ParamSpec('x', 1.0, 'm', 0.0, 2.0)
    assert s.check(2) == 2.0
    with pytest.raises(ValueError, match='outside'):
        s.check(3.0)
    with pytest.raises(ValueError, match='expected float'):
        s.check('a')
    with pytest.raises(ValueError, match='outside'):
        ParamSpec('y', 5, 'n', 0, 1)
    with pytest.raises(ValueError, match='given twice'):
        table(s, s)
    assert ParamSpec('b', True, '').check(False) is False
    with pytest.raises(ValueError):
        ParamSpec('b', True, '').check(1)
