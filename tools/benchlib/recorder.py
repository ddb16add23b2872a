"""Records every topic of the graph to an MCAP file that ros2 bag and Foxglove read
(profile ros2, schema encoding ros2msg, message encoding cdr: the serialized bytes as received).

    python -m benchlib.recorder OUT.mcap      (stops on SIGINT/SIGTERM and closes the file)

or hosted in a node container beside the nodes it records (``HOSTED``, parameter ``output``: the
file), as rosbag2's recorder can be composed: the messages then never leave the process.
"""
import copy
import struct
import sys
import time

from mcap.writer import CompressionType, Writer
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from rosgraph_msgs.msg import Clock

from rcl_interfaces.msg import ParameterDescriptor

from slosh_common.node_main import Hosted, run_nodes
from slosh_common.msgdefs import definition
from slosh_common import qos, topics


def _deep(profile):
    # the recorder may lag behind a burst; a deep queue keeps it from dropping samples
    profile = copy.copy(profile)
    profile.depth = RECORD_DEPTH
    return profile


RECORD_DEPTH = 1000


class Recorder(Node):
    """Opens the ``output`` file (parameter) and records every topic of slosh_common.topics,
    and any other topic the graph shows (checked once a second), to it; ``close`` finishes it."""

    def __init__(self, **node_options):
        super().__init__('bench_recorder', **node_options)
        out = self.declare_parameter('output', '', ParameterDescriptor(
            description='MCAP file to write (required)', read_only=True)).value
        if not out:
            raise ValueError('bench_recorder: parameter output (the MCAP file) is not set')
        self.file = open(out, 'wb')
        self.writer = writer = Writer(self.file, compression=CompressionType.ZSTD)
        writer.start(profile='ros2', library='slosh-bench recorder')
        self.channels, self.schemas, self.subs, self.counts = {}, {}, {}, {}
        # simulated time: the newest wrench stamp written, so the rig can wait for the recorder
        self.progress = qos.publisher(self, topics.RECORDER_PROGRESS)
        self.progress_msg = Clock()
        self._progress_slot = -1
        for topic in topics.ALL_TOPICS:
            self._subscribe(topic.name, topic.type, _deep(qos.qos_profile(topic.qos)))
        self.create_timer(1.0, self._discover)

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
        self.channels[name] = channel
        self.counts[name] = 0

        add, counts, clock = self.writer.add_message, self.counts, time.time_ns
        report = self._report_progress if name == topics.WRENCH.name else None

        def on_message(data):
            # raw=True: the serialized bytes as they arrived, never deserialised
            now = clock()
            sequence = counts[name]
            add(channel, now, data, now, sequence)
            counts[name] = sequence + 1
            if report is not None:      # the wrench: how far the recording has come
                report(data)

        self.subs[name] = self.create_subscription(cls, name, on_message, profile, raw=True)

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
        """Finishes the file (its summary and index) and says what was recorded."""
        self.writer.finish()
        self.file.close()
        print('recorded', {k: v for k, v in self.counts.items() if v}, flush=True)


_STAMP_LE, _STAMP_BE = struct.Struct('<iI'), struct.Struct('>iI')
HOSTED = Hosted(Recorder, close=lambda node: node.close())


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        raise SystemExit('usage: python -m benchlib.recorder OUT.mcap')
    # rclpy's own SIGINT/SIGTERM handlers end the spin; the file is finished after it
    run_nodes([HOSTED], ['recorder', '--ros-args', '-p', f'output:={argv[0]}'])


if __name__ == '__main__':
    main()
