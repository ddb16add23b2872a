"""Records every topic of the graph to an MCAP file that ros2 bag and Foxglove read
(profile ros2, schema encoding ros2msg, message encoding cdr: the serialized bytes as received).

    python -m benchlib.recorder OUT.mcap [--ros-args -p poll_period_s:=S]
                                          (stops on SIGINT/SIGTERM and closes the file)

or hosted in a node container beside the nodes it records (``HOSTED``, parameter ``output``: the
file), as rosbag2's recorder can be composed: the messages then never leave the process.

The recorder needs no low latency, so it does not wake per message: its subscriptions belong to
a second node that no executor waits on, and a timer on the steady clock (``poll_period_s``)
takes everything they queued (depth ``RECORD_DEPTH``). A message's log time is when the
middleware received it, its publish time the publisher's send stamp, so the poll's delay does
not show in the file; per topic, messages are written in the order they arrived.
"""
import copy
import struct
import sys

from mcap.writer import CompressionType, Writer
from rclpy.clock import Clock as RosClock, ClockType
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from rosgraph_msgs.msg import Clock

from slosh_common.node_main import Hosted, run_nodes
from slosh_common.msgdefs import definition
from slosh_common.params import ParamSpec, declare_all, table
from slosh_common import qos, topics

RECORD_DEPTH = 1000
PARAMS = table(
    ParamSpec('output', '', 'MCAP file to write (required)', read_only=True),
    ParamSpec('poll_period_s', 0.01, 's (steady clock) between two takes of everything the '
              'subscriptions queued; in simulated time the rig waits for the recorder, so a '
              'period near the lockstep source window slows the run', 0.001, 1.0,
              read_only=True),
)


def _deep(profile):
    # the recorder takes in batches and may lag behind a burst; a deep queue drops nothing
    profile = copy.copy(profile)
    profile.depth = RECORD_DEPTH
    return profile


class Recorder(Node):
    """Opens the ``output`` file (parameter) and records every topic of slosh_common.topics,
    and any other topic the graph shows (checked once a second), to it; ``close`` finishes it."""

    def __init__(self, **node_options):
        super().__init__('bench_recorder', **node_options)
        p = declare_all(self, PARAMS)
        if not p['output']:
            raise ValueError('bench_recorder: parameter output (the MCAP file) is not set')
        self.file = open(p['output'], 'wb')
        self.writer = writer = Writer(self.file, compression=CompressionType.ZSTD)
        writer.start(profile='ros2', library='slosh-bench recorder')
        self.schemas, self.subs, self.counts = {}, {}, {}
        # (take, message type, channel, topic) per subscription, in creation order
        self._takes = []
        # the subscriptions' node: in no executor, so an arriving message wakes nothing
        self._inbox = Node(self.get_name() + '_inbox', namespace=self.get_namespace(),
                           context=self.context, start_parameter_services=False,
                           enable_rosout=False)
        # simulated time: the newest wrench stamp written, so the rig can wait for the recorder
        self.progress = qos.publisher(self, topics.RECORDER_PROGRESS)
        self.progress_msg = Clock()
        self._progress_slot = -1
        for topic in topics.ALL_TOPICS:
            self._subscribe(topic.name, topic.type, _deep(qos.qos_profile(topic.qos)))
        self.create_timer(1.0, self._discover)
        self.create_timer(p['poll_period_s'], self.poll,
                          clock=RosClock(clock_type=ClockType.STEADY_TIME))

    def _discover(self):
        for name, types in self.get_topic_names_and_types():
            if name not in self.subs and name not in ('/rosout', '/parameter_events'):
                # best effort, volatile: compatible with every publisher
                self._subscribe(name, types[0], _deep(qos_profile_sensor_data))

    def _subscribe(self, name, type_name, profile):
        try:
            cls = qos.message_class(type_name)
            if type_name not in self.schemas:
                self.schemas[type_name] = self.writer.register_schema(
                    name=type_name, encoding='ros2msg', data=definition(type_name).encode())
        except (ImportError, AttributeError, FileNotFoundError) as err:
            self.get_logger().warning(f'not recording {name}: {err}')
            self.subs[name] = None
            return
        channel = self.writer.register_channel(topic=name, message_encoding='cdr',
                                               schema_id=self.schemas[type_name])
        self.counts[name] = 0
        # raw=True: the serialized bytes as they arrived, never deserialised
        sub = self._inbox.create_subscription(cls, name, _never_called, profile, raw=True)
        self.subs[name] = sub
        self._takes.append((sub.handle.take_message, cls, channel, name))

    def poll(self, report=True):
        """Writes everything the subscriptions have queued, then (``report``) publishes the
        newest wrench stamp."""
        add, counts = self.writer.add_message, self.counts
        wrench = None
        for take, cls, channel, name in self._takes:
            taken = take(cls, True)
            if taken is None:
                continue
            sequence = counts[name]
            while taken is not None:
                data, info = taken
                add(channel, info['received_timestamp'], data, info['source_timestamp'],
                    sequence)
                sequence += 1
                taken = take(cls, True)
            counts[name] = sequence
            if name == _WRENCH:
                wrench = data
        if report and wrench is not None:      # how far the recording has come
            self._report_progress(wrench)

    def _report_progress(self, data):
        """The wrench's header stamp (CDR: 4-byte encapsulation whose second byte says the byte
        order, then int32 sec, uint32 nanosec), published every 10 ms of it."""
        if len(data) < 12:
            return
        sec, nanosec = (_STAMP_LE if data[1] & 1 else _STAMP_BE).unpack_from(data, 4)
        slot = (sec * 1_000_000_000 + nanosec) // 10_000_000
        if slot <= self._progress_slot:
            return
        self._progress_slot = slot
        self.progress_msg.clock.sec, self.progress_msg.clock.nanosec = sec, nanosec
        self.progress.publish(self.progress_msg)

    def close(self):
        """Writes what is still queued, finishes the file (its summary and index) and says what
        was recorded. The context may be shutting down meanwhile (a signal): nothing is
        published then, and the file is finished whatever the last take did."""
        try:
            self.poll(report=False)
        except Exception as err:  # noqa: BLE001 - the file must be finished; said below
            print(f'recorder: the last take failed: {err}', flush=True)
        finally:
            self.writer.finish()
            self.file.close()
            self._inbox.destroy_node()
        print('recorded', {k: v for k, v in self.counts.items() if v}, flush=True)


def _never_called(_data):
    raise AssertionError('the recorder takes its messages itself (Recorder.poll)')


_WRENCH = topics.WRENCH.name
_STAMP_LE, _STAMP_BE = struct.Struct('<iI'), struct.Struct('>iI')
HOSTED = Hosted(Recorder, close=lambda node: node.close())


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0].startswith('-') or argv[1:2] not in ([], ['--ros-args']):
        raise SystemExit('usage: python -m benchlib.recorder OUT.mcap [--ros-args ...]')
    # rclpy's own SIGINT/SIGTERM handlers end the spin; the file is finished after it
    run_nodes([HOSTED], ['recorder', '--ros-args', '-p', f'output:={argv[0]}'] + argv[2:])


if __name__ == '__main__':
    main()
