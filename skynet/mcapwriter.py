"""mcap's Writer with a cheaper ``add_message``: the same file, byte for byte.

``mcap.writer.Writer.add_message`` builds a Message record object and writes
it field by field (a dozen Python calls, four ``struct.pack``), and the chunk's
message indexes are written entry by entry. :class:`Writer` does the same
bookkeeping (statistics, the chunk's time range and message index) and packs
each message's header in one call, and each message index in one call.

It reaches into the writer's and chunk builder's private state, as mcap 1.x
lays it out (checked on construction: with another layout every message goes
through the package's own ``add_message``). tests/test_mcapwriter.py checks
that the files are identical to the package's.
"""

from __future__ import annotations

import itertools
import struct
from typing import Any

from mcap import writer as _mcap_writer
from mcap.opcode import Opcode
from mcap.records import MessageIndex

#: a Message record up to its data: opcode, record length, channel id, sequence, log time, publish time
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")
_MESSAGE_FIELDS = _MESSAGE_HEAD.size - 9   # the record length counts what follows opcode and length


class _MessageIndex(MessageIndex):
    """A chunk's message index of one channel, packed in one call."""

    def write(self, stream: Any) -> None:
        recs = self.records
        stream.start_record(Opcode.MESSAGE_INDEX)
        stream.write(struct.pack(f"<HI{2 * len(recs)}Q", self.channel_id, 16 * len(recs),
                                 *itertools.chain.from_iterable(recs)))
        stream.finish_record()


class Writer(_mcap_writer.Writer):
    """``mcap.writer.Writer``; see the module docstring."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        cb = getattr(self, "_Writer__chunk_builder", None)
        stats = getattr(self, "_Writer__statistics", None)
        self._fast = (cb is not None and stats is not None
                      and all(hasattr(cb, a) for a in ("record_writer", "message_indices", "num_messages",
                                                       "message_start_time", "message_end_time"))
                      and hasattr(cb.record_writer, "_buffer")
                      and all(hasattr(stats, a) for a in ("message_count", "message_start_time",
                                                          "message_end_time", "channel_message_counts"))
                      and isinstance(getattr(self, "_Writer__chunk_size", None), int)
                      and callable(getattr(self, "_Writer__finalize_chunk", None)))
        if self._fast:
            self._cb = cb
            self._stats = stats
            self._chunk_size: int = self._Writer__chunk_size  # type: ignore[attr-defined]
            self._finalize_chunk = self._Writer__finalize_chunk  # type: ignore[attr-defined]

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int,
                    sequence: int = 0) -> None:
        if not self._fast:
            super().add_message(channel_id=channel_id, log_time=log_time, data=data,
                                publish_time=publish_time, sequence=sequence)
            return
        st = self._stats
        if st.message_count == 0 or log_time < st.message_start_time:
            st.message_start_time = log_time
        if log_time > st.message_end_time:
            st.message_end_time = log_time
        st.channel_message_counts[channel_id] += 1
        st.message_count += 1
        cb = self._cb
        if cb.num_messages == 0 or log_time < cb.message_start_time:
            cb.message_start_time = log_time
        if log_time > cb.message_end_time:
            cb.message_end_time = log_time
        buf = cb.record_writer._buffer   # a new BytesIO after every chunk
        index = cb.message_indices.get(channel_id)
        if index is None:
            index = cb.message_indices[channel_id] = _MessageIndex(channel_id=channel_id, records=[])
        index.records.append((log_time, buf.tell()))
        cb.num_messages += 1
        buf.write(_MESSAGE_HEAD.pack(Opcode.MESSAGE, _MESSAGE_FIELDS + len(data), channel_id, sequence,
                                     log_time, publish_time))
        buf.write(data)
        if buf.tell() > self._chunk_size:
            self._finalize_chunk()
