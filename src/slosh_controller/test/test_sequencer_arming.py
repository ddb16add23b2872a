"""The sequencer's arming without spinning a node: a lifecycle request whose answer is lost is
given up after ANSWER_TIMEOUT_S and the state asked again (it used to wait forever, and the run
failed with 'drivers not armed after 30 s')."""
import types

import pytest

pytest.importorskip('rclpy')
from lifecycle_msgs.msg import State  # noqa: E402
from lifecycle_msgs.srv import GetState  # noqa: E402

from slosh_controller import sequencer_node  # noqa: E402


class Future:
    def __init__(self, result=None):
        self._result = result

    def done(self):
        return self._result is not None

    def result(self):
        return self._result


class Client:
    def __init__(self, answers):
        self.answers = list(answers)     # None: the answer is lost
        self.asked = 0
        self.removed = []

    def service_is_ready(self):
        return True

    def call_async(self, request):
        self.asked += 1
        return Future(self.answers.pop(0) if self.answers else None)

    def remove_pending_request(self, future):
        self.removed.append(future)


def test_a_lost_answer_is_given_up_and_the_state_asked_again(monkeypatch):
    active = GetState.Response()
    active.current_state.id = State.PRIMARY_STATE_ACTIVE
    get = Client([None, active])              # the first answer never comes
    lc = {'get': get, 'change': Client([]), 'future': None, 'state': None}
    warnings = []
    node = types.SimpleNamespace(lifecycle={'command_bridge': lc}, _now=lambda: 0.0,
                                 get_logger=lambda: types.SimpleNamespace(
                                     warning=warnings.append))
    clock = [100.0]
    monkeypatch.setattr(sequencer_node.time, 'monotonic', lambda: clock[0])
    step = lambda: sequencer_node.Sequencer._arm_step(node)   # noqa: E731
    assert step() is False and get.asked == 1
    clock[0] += 0.5 * sequencer_node.ANSWER_TIMEOUT_S
    assert step() is False and get.asked == 1             # still waiting
    clock[0] += sequencer_node.ANSWER_TIMEOUT_S
    assert step() is False and lc['lost_answers'] == 1 and get.removed
    assert 'no answer' in warnings[0]
    step()                                                  # asks again: answered
    assert get.asked == 2
    assert step() is True and lc['state'] == State.PRIMARY_STATE_ACTIVE


def test_the_run_ends_when_the_disengage_is_answered_or_its_answer_is_given_up(monkeypatch):
    """After the end hold the sequencer exits once the controller answered the disengage (it
    used to exit 0.2 s after sending it, answered or not); a lost answer holds it up for
    ANSWER_TIMEOUT_S at most."""
    clock = [50.0]
    monkeypatch.setattr(sequencer_node.time, 'monotonic', lambda: clock[0])
    warnings = []
    node = types.SimpleNamespace(disengage_future=Future(), end_since=clock[0], exit_code=None,
                                 get_logger=lambda: types.SimpleNamespace(
                                     warning=warnings.append))
    finish = lambda: sequencer_node.Sequencer._finish(node)   # noqa: E731
    finish()
    assert node.exit_code is None                         # not answered yet
    node.disengage_future = Future(result=object())
    finish()
    assert node.exit_code == 0 and not warnings
    node.exit_code, node.disengage_future = None, Future()     # the answer is lost
    clock[0] += 0.9 * sequencer_node.ANSWER_TIMEOUT_S
    finish()
    assert node.exit_code is None
    clock[0] += 0.2 * sequencer_node.ANSWER_TIMEOUT_S
    finish()
    assert node.exit_code == 0 and 'no answer' in warnings[0]
