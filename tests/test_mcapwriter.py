"""BatchWriter against mcap's own Writer: the same messages, added a batch per channel through
``add_messages`` or one at a time through ``add_message``, give the same file byte for byte
(records, chunk boundaries inside a batch, message indexes, statistics), and mcap's reader
reads every message back."""
import io
import random

import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from benchlib.mcapwriter import BatchWriter


def batches(seed, n_batches=400, channels=5):
    """(channel index, first sequence, [(log_time, publish_time, data)]) with times out of
    order across channels, as a poll of several topics gives them."""
    rng = random.Random(seed)
    sequence = [0] * channels
    out = []
    t = 1_700_000_000_000_000_000
    for _ in range(n_batches):
        c = rng.randrange(channels)
        batch = []
        for _ in range(rng.randint(1, 6)):
            t += rng.randint(-3_000_000, 5_000_000)
            batch.append((t, t - rng.randint(0, 900_000), rng.randbytes(rng.randint(8, 400))))
        out.append((c, sequence[c], batch))
        sequence[c] += len(batch)
    return out


def write(cls, data, chunk_size, compression, batched):
    f = io.BytesIO()
    w = cls(f, chunk_size=chunk_size, compression=compression)
    w.start(profile='ros2', library='test')
    schema = w.register_schema(name='pkg/msg/T', encoding='ros2msg', data=b'float64 x')
    ids = [w.register_channel(topic=f'/t{i}', message_encoding='cdr', schema_id=schema)
           for i in range(5)]
    for c, first, batch in data:
        if batched:
            w.add_messages(ids[c], first, batch)
        else:
            for i, (log_time, publish_time, payload) in enumerate(batch):
                w.add_message(ids[c], log_time, payload, publish_time, first + i)
    w.finish()
    return f.getvalue()


@pytest.mark.parametrize('chunk_size', [2048, 64 * 1024, 1024 * 1024])
@pytest.mark.parametrize('compression', [CompressionType.ZSTD, CompressionType.NONE])
def test_the_batch_path_writes_the_file_add_message_writes(chunk_size, compression):
    data = batches(seed=chunk_size)
    reference = write(Writer, data, chunk_size, compression, batched=False)
    assert write(BatchWriter, data, chunk_size, compression, batched=True) == reference


def test_the_fast_path_is_the_one_in_use_and_reads_back():
    data = batches(seed=3)
    f = io.BytesIO()
    w = BatchWriter(f, chunk_size=4096)
    assert w.fast        # mcap's private state is where this version expects it
    w.start(profile='ros2', library='test')
    schema = w.register_schema(name='pkg/msg/T', encoding='ros2msg', data=b'float64 x')
    ids = [w.register_channel(topic=f'/t{i}', message_encoding='cdr', schema_id=schema)
           for i in range(5)]
    for c, first, batch in data:
        w.add_messages(ids[c], first, batch)
    w.finish()
    f.seek(0)
    reader = make_reader(f)
    got = {}
    for _, channel, msg in reader.iter_messages(log_time_order=False):
        got.setdefault(channel.topic, []).append((msg.log_time, msg.publish_time, msg.sequence,
                                                  bytes(msg.data)))
    want = {}
    for c, first, batch in data:
        want.setdefault(f'/t{c}', []).extend(
            (log_time, publish_time, first + i, payload)
            for i, (log_time, publish_time, payload) in enumerate(batch))
    assert got == want
    assert reader.get_summary().statistics.message_count == sum(len(b) for _, _, b in data)
