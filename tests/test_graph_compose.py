"""benchlib.graph: graph.yaml's process groups as node containers. Each node must load its files
in the order it loads them in a process of its own (shared, own, simulation file, overrides);
the reference is the node's own command line."""
import pytest

from benchlib.graph import ContainerSpec, node_names, node_specs


def _files(cmd):
    return [cmd[i + 1] for i, arg in enumerate(cmd) if arg == '--params-file']


def test_a_process_group_becomes_one_container_in_the_place_of_its_first_member(tmp_path):
    alone = node_specs(use_sim=True, experiment=True)
    composed = node_specs(use_sim=True, experiment=True, composed=True)
    assert node_names(composed) == [s.name for s in alone]
    containers = [s for s in composed if isinstance(s, ContainerSpec)]
    assert [c.name for c in containers] == ['runtime']
    assert [s.name for s in composed] == ['rig_sim', 'runtime', 'sequencer']


def test_every_member_loads_its_files_in_its_own_order(tmp_path):
    overrides = {'*': {'case': '1100L'}, 'slosh_controller': {'controller': 'mu_1100L'}}
    alone = {s.name: s for s in node_specs(use_sim=True, overrides=overrides)}
    container = [s for s in node_specs(use_sim=True, overrides=overrides, composed=True)
                 if isinstance(s, ContainerSpec)][0]
    cmd = container.command(tmp_path)
    assert cmd[0].endswith('slosh_common/lib/slosh_common/node_container')
    assert cmd[1:cmd.index('--ros-args')] == [f'{m.package}/{m.executable}:{m.name}'
                                              for m in container.members]
    files = _files(cmd)
    for m in container.members:
        own = _files(alone[m.name].command(tmp_path))
        positions = [files.index(f) for f in own]
        assert positions == sorted(positions), m.name


def test_a_member_that_remaps_topics_is_refused(tmp_path):
    specs = node_specs(use_sim=True, composed=True,
                       remaps={'slosh_estimator': {'/force_sensor/wrench': '/faulty/wrench'}})
    container = [s for s in specs if isinstance(s, ContainerSpec)][0]
    with pytest.raises(ValueError, match='slosh_estimator remap topics'):
        container.command(tmp_path)
