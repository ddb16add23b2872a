"""mcap's Writer with a batch of one channel's messages added in one call: the same file, byte for
byte, as ``add_message`` once per message (same records, chunk boundaries, message indexes and
statistics), at about half the Python per message (no record object, no method call per field).

It fills the chunk through the Writer's private state (mcap 1.6, pinned in
requirements/constraints.txt); with a Writer that lacks it (``BatchWriter.fast`` is False) the
batch goes through ``add_message``.
"""
import struct

from mcap.opcode import Opcode
from mcap.records import MessageIndex
from mcap.writer import Writer

# opcode, record length, channel id, sequence, log time, publish time; then the data
_HEAD = struct.Struct('<BQHIQQ')
_FIELDS = _HEAD.size - 9


class BatchWriter(Writer):

    def __init__(self, output, *, chunk_size=1024 * 1024, **options):
        super().__init__(output, chunk_size=chunk_size, **options)
        self._limit = chunk_size
        try:
            self._chunks = self._Writer__chunk_builder
            self._stats = self._Writer__statistics
            self._finalize = self._Writer__maybe_finalize_chunk
            self.fast = self._chunks is not None and hasattr(self._chunks.record_writer,
                                                               '_buffer')
        except AttributeError:
            self.fast = False

    def add_messages(self, channel_id, sequence, batch):
        """Adds ``batch`` (a list of (log_time, publish_time, data), ns) to channel
        ``channel_id``, the i-th with sequence number ``sequence + i``."""
        if not self.fast:
            for i, (log_time, publish_time, data) in enumerate(batch):
                self.add_message(channel_id, log_time, data, publish_time, sequence + i)
            return
        chunks, stats, limit, pack = self._chunks, self._stats, self._limit, _HEAD.pack
        i, n = 0, len(batch)
        while i < n:
            # one stretch per chunk: the chunk is finished where add_message would finish it
            buf = chunks.record_writer._buffer
            write, tell = buf.write, buf.tell
            index = chunks.message_indices.get(channel_id)
            if not index:
                index = chunks.message_indices[channel_id] = MessageIndex(
                    channel_id=channel_id, records=[])
            records = index.records
            start = i
            low = high = batch[i][0]
            while i < n:
                log_time, publish_time, data = batch[i]
                records.append((log_time, tell()))
                write(pack(Opcode.MESSAGE, _FIELDS + len(data), channel_id, sequence + i,
                           log_time, publish_time))
                write(data)
                if log_time < low:
                    low = log_time
                elif log_time > high:
                    high = log_time
                i += 1
                if tell() > limit:
                    break
            count = i - start
            if chunks.num_messages == 0:
                chunks.message_start_time = low
            else:
                chunks.message_start_time = min(chunks.message_start_time, low)
            chunks.message_end_time = max(chunks.message_end_time, high)
            chunks.num_messages += count
            if stats.message_count == 0:
                stats.message_start_time = low
            else:
                stats.message_start_time = min(stats.message_start_time, low)
            stats.message_end_time = max(stats.message_end_time, high)
            stats.channel_message_counts[channel_id] += count
            stats.message_count += count
            self._finalize()
