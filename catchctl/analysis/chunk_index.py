"""The messages of a few channels of an MCAP log, found by its chunks' message indexes.

``mcap``'s reader parses every record of every chunk in Python (~12 000 per press log)
to hand back the third of them that ``analyze`` asks for. Each chunk of an indexed log
is followed by one message index per channel: the log time and the offset of every
message of that channel inside the decompressed chunk. :func:`indexed_messages` reads
those indexes as arrays and points at the wanted messages only, so a log costs its
chunks' decompression plus a few array operations (about 6× less than the record
parser here). Nothing is decoded: each message comes back as its place in the
decompressed chunk, in the order of the file (the order ``mcap``'s reader gives in file
order), and the caller slices out what it decodes.

A log that cannot be read this way (no chunk index, a compression this module does not
know, a message index that does not point at a message of its channel) raises
:class:`NotIndexed`, and the caller reads it with ``mcap``'s reader instead.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import IO, Any

import numpy as np
import zstandard

__all__ = ["ChunkMessages", "NotIndexed", "indexed_messages"]

_OP_CHUNK = 0x06
_OP_MESSAGE = 0x05
_OP_MESSAGE_INDEX = 0x07
# a record: opcode (u8), length of the rest (u64); a message's rest starts with channel
# id (u16), sequence (u32), log time (u64) and publish time (u64), then its data
_HEAD = 9
_MESSAGE_PREFIX = 2 + 4 + 8 + 8
_INDEX_HEAD = struct.Struct("<BQHI")  # opcode, length, channel id, byte length of entries
_LE8 = 256 ** np.arange(8, dtype=np.uint64)
_LE2 = 256 ** np.arange(2, dtype=np.uint64)


class NotIndexed(Exception):
    """The log's chunks cannot be read by their message indexes."""


@dataclass(frozen=True)
class ChunkMessages:
    """The wanted messages of one chunk, in file order.

    Attributes
    ----------
    records : bytes
        The chunk's decompressed records.
    channel_ids : numpy.ndarray
        Channel of each message (int).
    log_times : list of int
        Log time of each message, ns (Python ints, as ``mcap`` gives them).
    starts, ends : numpy.ndarray
        Where each message's data lies in ``records``: ``records[start:end]``.
    """

    records: bytes
    channel_ids: np.ndarray
    log_times: list[int]
    starts: np.ndarray
    ends: np.ndarray


def _decompress(payload: bytes, compression: str, size: int) -> bytes:
    if compression == "zstd":
        return zstandard.ZstdDecompressor().decompress(payload, max_output_size=size)
    if compression == "":
        return bytes(payload)
    if compression == "lz4":
        import lz4.frame  # mcap's own optional dependency for lz4 chunks

        return lz4.frame.decompress(payload)
    raise NotIndexed(f"chunk compression {compression!r}")


def _index_entries(raw: bytes, at: int, channel_id: int) -> np.ndarray:
    """(log time, offset) rows of the message index record at ``raw[at:]``."""
    if at < 0 or at + _INDEX_HEAD.size > len(raw):
        raise NotIndexed("a message index lies outside its chunk's index block")
    opcode, _, cid, nbytes = _INDEX_HEAD.unpack_from(raw, at)
    start = at + _INDEX_HEAD.size
    if opcode != _OP_MESSAGE_INDEX or cid != channel_id or nbytes % 16 or start + nbytes > len(raw):
        raise NotIndexed("a message index record is not where the chunk index says")
    return np.frombuffer(raw, dtype="<u8", count=nbytes // 8, offset=start).reshape(-1, 2)


def _little_endian(octets: np.ndarray, offsets: np.ndarray, width: int) -> np.ndarray:
    """The unsigned little-endian integers of ``width`` bytes at ``offsets``."""
    cols = octets[offsets[:, None] + np.arange(width)].astype(np.uint64)
    return cols @ (_LE8 if width == 8 else _LE2)


def _locate(records: bytes, offsets: np.ndarray, channels: np.ndarray) -> tuple[np.ndarray, ...]:
    """Data start and end of the messages at ``offsets``, checked against ``channels``."""
    octets = np.frombuffer(records, dtype=np.uint8)
    if offsets.size and int(offsets.max()) + _HEAD + _MESSAGE_PREFIX > octets.size:
        raise NotIndexed("a message index points past its chunk")
    if not np.all(octets[offsets] == _OP_MESSAGE):
        raise NotIndexed("a message index points at a record that is not a message")
    if not np.array_equal(_little_endian(octets, offsets + _HEAD, 2), channels):
        raise NotIndexed("a message index points at another channel's message")
    lengths = _little_endian(octets, offsets + 1, 8)
    ends = offsets + _HEAD + lengths.astype(np.int64)
    if lengths.size and (lengths.min() < _MESSAGE_PREFIX or ends.max() > octets.size):
        raise NotIndexed("a message record runs past its chunk")
    return offsets + _HEAD + _MESSAGE_PREFIX, ends


def _chunk(f: IO[bytes], index: Any, wanted: Mapping[int, str]) -> ChunkMessages | None:
    """The wanted messages of the chunk that ``index`` (a ``ChunkIndex``) describes."""
    ids = [c for c in wanted if c in index.message_index_offsets]
    if not ids:
        return None
    f.seek(index.chunk_start_offset)
    raw = f.read(index.chunk_length + index.message_index_length)
    if len(raw) < index.chunk_length or raw[0] != _OP_CHUNK:
        raise NotIndexed("a chunk is not where the chunk index says")
    payload = raw[index.chunk_length - index.compressed_size : index.chunk_length]
    records = _decompress(payload, index.compression, index.uncompressed_size)
    rows = [
        _index_entries(raw, index.message_index_offsets[c] - index.chunk_start_offset, c)
        for c in ids
    ]
    channels = np.concatenate(
        [np.full(len(r), c, dtype=np.uint64) for c, r in zip(ids, rows, strict=True)]
    )
    table = np.concatenate(rows)
    order = np.argsort(table[:, 1], kind="stable")  # file order, as mcap's reader gives
    offsets, channels = table[order, 1].astype(np.int64), channels[order]
    starts, ends = _locate(records, offsets, channels)
    return ChunkMessages(
        records=records,
        channel_ids=channels.astype(np.int64),
        log_times=table[order, 0].tolist(),
        starts=starts,
        ends=ends,
    )


def indexed_messages(
    f: IO[bytes], summary: Any, wanted: Mapping[int, str]
) -> Iterator[ChunkMessages]:
    """The messages of the channels ``wanted`` (id → topic), chunk by chunk in file order.

    Parameters
    ----------
    f : binary file
        The open MCAP log (seekable).
    summary : mcap.records.Summary
        Its summary (``SeekingReader.get_summary()``), with the chunk indexes.
    wanted : mapping
        Channel id → topic of the channels to read.

    Raises
    ------
    NotIndexed
        The log has no chunk indexes, or they do not match its chunks: read it otherwise.
    """
    chunks = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    if not chunks:
        raise NotIndexed("no chunk index")
    for index in chunks:
        part = _chunk(f, index, wanted)
        if part is not None:
            yield part
