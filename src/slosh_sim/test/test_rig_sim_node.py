"""The rig simulator node's run-time fault parameters, without spinning a node: the callback
as the parameter service drives it."""
import types

import pytest

pytest.importorskip('rclpy')
from slosh_sim import rig_sim_node  # noqa: E402


def _node(sim, stored):
    calls = []
    quiet = types.SimpleNamespace(warning=lambda *_: None, info=lambda *_: None)
    node = types.SimpleNamespace(
        sim=sim, server=types.SimpleNamespace(
            set_fault=lambda name, value, start=None: calls.append((name, value, start))),
        get_parameter=lambda name: types.SimpleNamespace(value=stored[name]),
        get_logger=lambda: quiet)
    return node, calls


def _service(node, stored, request):
    """rclpy's set_parameters service: one callback per parameter, each stored when accepted."""
    for name, value in request:
        result = rig_sim_node.RigSim._on_set_parameters(
            node, [types.SimpleNamespace(name=name, value=value)])
        assert result.successful, result.reason
        stored[name] = value


def test_a_start_time_set_in_the_same_request_schedules_its_fault():
    """The fault campaign sends [fault.start_time, fault.nan_burst] in one set_parameters
    request; the service hands them over one by one, and the burst must still start at the
    simulated instant, not at once (it did, 2 s early: the controller faded out at engage)."""
    stored = {rig_sim_node.FAULT_START: 0.0}
    node, calls = _node(True, stored)
    _service(node, stored, [(rig_sim_node.FAULT_START, 30.375), ('fault.nan_burst', 0.5)])
    assert calls == [('nan_burst', 0.5, 30.375)]
    # in one atomic call the same
    stored = {rig_sim_node.FAULT_START: 0.0}
    node, calls = _node(True, stored)
    result = rig_sim_node.RigSim._on_set_parameters(node, [
        types.SimpleNamespace(name=rig_sim_node.FAULT_START, value=12.0),
        types.SimpleNamespace(name='fault.frozen_sensor', value=1.0)])
    assert result.successful and calls == [('frozen_sensor', 1.0, 12.0)]


def test_on_the_wall_clock_a_fault_acts_at_once_and_other_parameters_are_refused():
    stored = {rig_sim_node.FAULT_START: 30.0}
    node, calls = _node(False, stored)
    _service(node, stored, [('fault.feedback_loss', 2.0)])
    assert calls == [('feedback_loss', 2.0, None)]
    result = rig_sim_node.RigSim._on_set_parameters(
        node, [types.SimpleNamespace(name='rate_hz', value=500.0)])
    assert not result.successful and 'read at start only' in result.reason
