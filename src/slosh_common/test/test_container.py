"""container: the node container's command line and what it can host."""
import pytest

from slosh_common.container import ContainerError, hosted, parse_entries


def test_entries_before_ros_args_and_the_rest_for_rclpy():
    entries, ros_args = parse_entries(['hexapod_driver/force_sensor:force_sensor',
                                       'slosh_controller/slosh_estimator', '--ros-args',
                                       '--params-file', 'a.yaml'])
    assert entries == [('hexapod_driver', 'force_sensor', 'force_sensor'),
                       ('slosh_controller', 'slosh_estimator', None)]
    assert ros_args == ['--ros-args', '--params-file', 'a.yaml']
    assert parse_entries(['benchlib.recorder:bench_recorder'])[0] == [
        (None, 'benchlib.recorder', 'bench_recorder')]


@pytest.mark.parametrize('argv, problem', [
    ([], 'no node to host'),
    (['--ros-args', '-p', 'x:=1'], 'no node to host'),
    (['force_sensor'], 'expected PACKAGE/EXECUTABLE'),
    (['a.b:'], 'expected PACKAGE/EXECUTABLE'),
    (['hexapod_driver/'], 'expected PACKAGE/EXECUTABLE'),
    (['hexapod_driver/force_sensor:'], 'expected PACKAGE/EXECUTABLE'),
    (['a/b/c'], 'expected PACKAGE/EXECUTABLE'),
    (['p/a:x', 'q/b:x'], 'named twice: x'),
    (['p/a', 'q/a'], 'named twice: a'),
])
def test_bad_command_lines_are_refused_by_name(argv, problem):
    with pytest.raises(ContainerError, match=problem):
        parse_entries(argv)


def test_an_unknown_console_script_or_module_is_named():
    with pytest.raises(ContainerError, match='no_such_package/nothing: no such console script'):
        hosted('no_such_package', 'nothing')
    with pytest.raises(ContainerError, match='no_such.module: cannot import no_such.module'):
        hosted(None, 'no_such.module')
    with pytest.raises(ContainerError, match='slosh_common.params .* has no HOSTED'):
        hosted(None, 'slosh_common.params')
