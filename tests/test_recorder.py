"""The bench recorder's file read back: every message published on the recorded topics is in the
MCAP, per topic in publishing order, its bytes those published (CDR, never re-encoded); the file
is what ros2 bag and Foxglove read (profile ros2, ros2msg schemas, cdr) and what the bench's
evaluation decodes; messages still queued when the recorder closes are written; in simulated
time the recorder reports the newest wrench stamp it wrote."""
import threading
import time

import pytest

rclpy = pytest.importorskip('rclpy')
from mcap.reader import make_reader  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402

from slosh_common import qos, topics  # noqa: E402
from slosh_common.executor import WaitSetExecutor  # noqa: E402

from benchlib import evaluate  # noqa: E402
from benchlib.recorder import Recorder  # noqa: E402

DEADLINE_S = 30.0   # only a hang fails, never a slow machine
N = 300
RECORDED = (topics.WRENCH, topics.ACCELERATION_COMMAND, topics.EXPERIMENT_EVENTS)


def wait_for(predicate, seconds=DEADLINE_S):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.01)
    return predicate()


def message(topic, i):
    """The i-th message of a topic, different from every other (stamp i ms, a field i)."""
    msg = qos.message_class(topic.type)()
    msg.header.stamp.sec, msg.header.stamp.nanosec = i // 1000, (i % 1000) * 1_000_000
    if topic is topics.WRENCH:
        msg.wrench.force.x = float(i)
    elif topic is topics.ACCELERATION_COMMAND:
        msg.acceleration = i * 1e-3
    else:
        msg.detail = f'event {i}'
    return msg


@pytest.fixture
def graph(tmp_path):
    context = Context()
    rclpy.init(context=context)
    out = tmp_path / 'recording.mcap'
    recorder = Recorder(context=context, parameter_overrides=[
        rclpy.parameter.Parameter('output', value=str(out)),
        rclpy.parameter.Parameter('poll_period_s', value=0.005)])
    source = rclpy.create_node('recorder_test_source', context=context)
    pubs = {t.name: qos.publisher(source, t) for t in RECORDED}
    progress = []
    qos.subscription(source, topics.RECORDER_PROGRESS, progress.append)
    executor = WaitSetExecutor(context=context)
    executor.add_node(recorder)
    executor.add_node(source)
    stop = threading.Event()

    def spin():
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.05)

    thread = threading.Thread(target=spin, daemon=True)
    yield dict(recorder=recorder, pubs=pubs, out=out, progress=progress, thread=thread,
               stop=stop)
    stop.set()
    if thread.is_alive():
        thread.join(DEADLINE_S)
    executor.shutdown()
    source.destroy_node()
    recorder.destroy_node()
    rclpy.try_shutdown(context=context)


def matched(g):
    """Every publisher sees the recorder's subscription (discovery done)."""
    return all(p.get_subscription_count() >= 1 for p in g['pubs'].values())


def publish_all(g):
    sent = {t.name: [] for t in RECORDED}
    for i in range(N):
        for t in RECORDED:
            # published serialized: the bytes on the wire are these, padding included
            data = serialize_message(message(t, i))
            g['pubs'][t.name].publish(data)
            sent[t.name].append(data)
        if i % 10 == 9:
            time.sleep(0.002)    # a stream, not one burst
    return sent


def read_back(path):
    with open(path, 'rb') as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
        got = {}
        for schema, channel, msg in reader.iter_messages(log_time_order=False):
            got.setdefault(channel.topic, []).append((msg.sequence, msg.log_time, bytes(msg.data)))
    return header, summary, got


def test_every_message_is_written_in_order_with_its_published_bytes(graph):
    g = graph
    g['thread'].start()
    assert wait_for(lambda: matched(g))
    sent = publish_all(g)
    assert wait_for(lambda: all(g['recorder'].counts[t.name] >= N for t in RECORDED))
    assert wait_for(lambda: g['progress'] and g['progress'][-1].clock.sec * 1000
                    + g['progress'][-1].clock.nanosec // 1_000_000 == N - 1)
    g['stop'].set()
    g['thread'].join(DEADLINE_S)
    g['recorder'].close()
    header, summary, got = read_back(g['out'])
    assert header.profile == 'ros2'
    for t in RECORDED:
        records = got[t.name]
        assert [data for _, _, data in records] == sent[t.name]
        assert [seq for seq, _, _ in records] == list(range(N))
        log_times = [lt for _, lt, _ in records]
        assert log_times == sorted(log_times)       # the arrival order
        channel = next(c for c in summary.channels.values() if c.topic == t.name)
        assert channel.message_encoding == 'cdr'
        schema = summary.schemas[channel.schema_id]
        assert (schema.name, schema.encoding) == (t.type, 'ros2msg')
    # the bench's own reader decodes it
    run = evaluate.read_run(g['out'], [topics.WRENCH.name])
    assert [m.wrench.force.x for _, m in run[topics.WRENCH.name]] == [float(i) for i in range(N)]


def test_what_is_queued_at_close_is_written(graph):
    g = graph
    # never spun: discovery inside the process needs no executor, the poll never ran
    assert wait_for(lambda: matched(g))
    sent = publish_all(g)
    time.sleep(0.1)       # the last samples reach the readers' queues
    g['recorder'].close()
    _, _, got = read_back(g['out'])
    for t in RECORDED:
        assert [data for _, _, data in got[t.name]] == sent[t.name]
