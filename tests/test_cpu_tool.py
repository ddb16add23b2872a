"""./bench cpu's pieces that need no running graph: /proc/<pid>/stat parsing (proc(5): utime and
stime are fields 14 and 15, after a parenthesised name that may hold spaces and parentheses),
the twins' traffic plan from a census, and the profile's split of sampled stacks."""
import pytest

from benchlib import cpu


def stat_text(name, utime, stime):
    # pid (comm) state ppid pgrp session tty_nr tpgid flags minflt cminflt majflt cmajflt
    # utime stime ...
    return f'4242 ({name}) S 1 4242 4242 0 -1 4194304 10 0 0 0 {utime} {stime} 0 0 20 0 9 0\n'


def test_stat_seconds_reads_fields_14_and_15_whatever_the_name(tmp_path):
    path = tmp_path / 'stat'
    path.write_text(stat_text('odd) (name x', 250, 50))
    assert cpu._stat_seconds(path) == pytest.approx(300 / cpu.TICK)


def test_stat_seconds_of_a_gone_process_is_none(tmp_path):
    assert cpu._stat_seconds(tmp_path / 'missing') is None


def census(table, node_rates, topic_rates):
    samples = {n: {t: '00' for t in rates} for n, rates in node_rates.items()}
    return {'table': table, 'node_rates': node_rates, 'topic_rates': topic_rates,
            'samples': samples}


def test_twins_relay_from_the_input_that_drives_them_and_time_the_rest():
    table = {
        'source': {'pubs': ['/a', '/diag'], 'subs': []},
        'relay': {'pubs': ['/b', '/diag'], 'subs': ['/a']},
        'every4': {'pubs': ['/c'], 'subs': ['/b']},
        'odd': {'pubs': ['/d'], 'subs': ['/a']},
    }
    node_rates = {'source': {'/a': 200.0, '/diag': 1.0}, 'relay': {'/b': 198.0, '/diag': 1.0},
                  'every4': {'/c': 50.0}, 'odd': {'/d': 140.0}}
    topic_rates = {'/a': 200.0, '/b': 198.0, '/c': 50.0, '/d': 140.0, '/diag': 2.0}
    specs = cpu.twin_specs(census(table, node_rates, topic_rates))
    by = {n: {p['topic']: (p['trigger'], p['every']) for p in s['pubs']} for n, s in specs.items()}
    assert by['source'] == {'/a': (None, 0), '/diag': (None, 0)}    # no input: timers
    assert by['relay']['/b'] == ('/a', 1)          # 200 in, 198 out: one out per message in
    assert by['relay']['/diag'] == (None, 0)       # slow outputs come from timers
    assert by['every4']['/c'] == ('/b', 4)         # 198 / 4 = 49.5, within 10 % of 50
    assert by['odd']['/d'] == (None, 0)            # 200 / 140 fits no whole decimation
    assert specs['relay']['subs'] == ['/a']


def write_profile(path, stacks):
    path.write_text(''.join(f'thread (1): MainThread;{";".join(s)} {n}\n' for s, n in stacks))


def test_profile_split_by_innermost_frame(tmp_path, monkeypatch):
    monkeypatch.setattr(cpu, '_source_line', lambda f: 'x = 1')   # no frame at a blocking call
    spin = 'Executor.spin (rclpy/executors.py:308)'
    node = 'EstimatorNode._on_wrench (slosh_controller/estimator_node.py:184)'
    stacks = [
        ([spin, node], 5),                                                   # own Python
        ([spin, node, 'publish (rclpy/publisher.py:70)', '0x1 (libfastrtps.so.2.14)'], 3),
        ([spin, node, '0x2 (libslosh_msgs__rosidl_generator_py.so)'], 2),    # conversion
        ([spin, '0x3 (libpython3.11.so.1.0)'], 4),                           # rclpy's Python
        (['sock_recv (socketmodule.c:1)'], 1),                               # interpreter root
    ]
    path = tmp_path / 'p.collapsed'
    write_profile(path, stacks)
    split = cpu.summarize_profile(path)['MainThread']
    assert split == {'node': 5, 'middleware': 3, 'conversion': 2, 'rclpy': 4, 'other': 1}


def test_a_sample_at_a_wait_is_idle(tmp_path, monkeypatch):
    monkeypatch.setattr(cpu, '_source_line', lambda f: '        ws.wait(timeout_ns)'
                        if 'spin_once' in f else 'x = 1')
    path = tmp_path / 'p.collapsed'
    write_profile(path, [(['spin_once (slosh_common/executor.py:9)', '0x1 (libc.so.6)'], 7),
                         (['spin_once (slosh_common/executor.py:9)',
                           'cb (slosh_controller/x.py:3)'], 2)])
    split = cpu.summarize_profile(path)['MainThread']
    assert split == {'idle': 7, 'node': 2}
