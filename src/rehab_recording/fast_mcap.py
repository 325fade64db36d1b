"""A faster ``Writer.write`` for rosbags' MCAP storage (pinned to rosbags 0.11.9)."""
from __future__ import annotations

import struct

from rosbags.rosbag2 import Writer

__all__ = ['fast_mcap_writer']

_MCAP_MESSAGE = struct.Struct('<BQHIQQ')   # opcode, record length, channel, seq, 2 times
_CHUNK_LIMIT = 2 ** 20                       # rosbags' McapWriter closes chunks at 1 MiB


def fast_mcap_writer(writer: Writer):
    """``writer.write`` in a third of the time, for rosbags' MCAP storage.

    Does exactly what rosbags 0.11.9 ``Writer.write`` + ``McapWriter.write`` do for a
    bag without per-message compression (append a Message record to the pending chunk,
    index it, count it, close the chunk at 1 MiB; the chunk is compressed when it is
    closed), in one struct.pack instead of a BytesIO per message.
    Returns None (use ``writer.write``) for any other storage or version.
    """
    from importlib.metadata import version
    storage = writer.storage
    if (version('rosbags') != '0.11.9' or type(storage).__name__ != 'McapWriter'
            or getattr(storage, 'compression', None) not in ('', 'zstd')
            or not all(hasattr(storage, a) for a in ('chunk', 'channel_stats', 'close_chunk'))):
        return None
    pack = _MCAP_MESSAGE.pack
    counts = writer.counts
    stats = storage.channel_stats

    def write(connection, timestamp: int, data: bytes) -> None:
        cid = connection.id
        chunk = storage.chunk
        bio = chunk.bio
        chunk.msgs[cid].append((timestamp, bio.tell()))
        bio.write(pack(0x05, 22 + len(data), cid, 0, timestamp, timestamp))
        bio.write(data)
        if timestamp < chunk.message_start_time:
            chunk.message_start_time = timestamp
        if timestamp > chunk.message_end_time:
            chunk.message_end_time = timestamp
        if timestamp < storage.message_start_time:
            storage.message_start_time = timestamp
        if timestamp > storage.message_end_time:
            storage.message_end_time = timestamp
        if timestamp < writer.min_timestamp:
            writer.min_timestamp = timestamp
        if timestamp > writer.max_timestamp:
            writer.max_timestamp = timestamp
        stats[cid] += 1
        counts[cid] += 1
        if bio.tell() > _CHUNK_LIMIT:
            storage.close_chunk()
    return write

