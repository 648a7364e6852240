"""Read a run log back: :func:`open_run` → :class:`RunLog`.

A log closed by :class:`~catchctl.recording.writer.RunRecorder` ends with a summary and
footer; it is read through the MCAP indexes (messages in log-time order). A log whose
recorder was killed has no summary: it is read by scanning the file from the start,
record by record, up to the last record that is complete and whose CRC checks
(messages in file order, i.e. the order they were written). Either way messages are
decoded with the definitions embedded in the file, one at a time, so reading a long
log does not hold it in memory.
"""

from __future__ import annotations

import io
import json
import os
import struct
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np
import zstandard
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from rosbags.interfaces import Nodetype
from rosbags.typesys.store import Typestore

from catchctl.core.frames import SensorFrame
from catchctl.errors import InputError, LogFormatError
from catchctl.recording import schemas

__all__ = ["AttachmentInfo", "RunLog", "open_run", "point_cloud_array"]

_MAGIC = b"\x89MCAP0\r\n"
_FOOTER_RECORD_SIZE = 1 + 8 + 8 + 8 + 4  # opcode, length, summary_start, offset, crc
_READ_ERRORS = (McapError, struct.error, ValueError, EOFError, zstandard.ZstdError)
_TRUNCATED_REASON = "log truncated: the recorder never closed it (crash or kill)"

_POINTFIELD_TYPES = {code: dtype for dtype, code in schemas.POINTFIELD_CODES.items()}


def point_cloud_array(cloud: Any) -> np.ndarray:
    """The points of a decoded ``sensor_msgs/msg/PointCloud2`` as a structured array.

    The layout comes from the message's own ``fields`` (name, offset, datatype, count)
    and ``point_step``, as any PointCloud2 consumer reads it.
    """
    order = ">" if cloud.is_bigendian else "<"
    names, formats, offsets = [], [], []
    for f in cloud.fields:
        base = _POINTFIELD_TYPES[int(f.datatype)].newbyteorder(order)
        names.append(f.name)
        formats.append(base if f.count == 1 else (base, (int(f.count),)))
        offsets.append(int(f.offset))
    dtype = np.dtype(
        {"names": names, "formats": formats, "offsets": offsets, "itemsize": cloud.point_step}
    )
    return np.frombuffer(cloud.data, dtype=dtype, count=int(cloud.width * cloud.height))


@dataclass(frozen=True)
class AttachmentInfo:
    """An attachment of the log (its data: :meth:`RunLog.attachment`)."""

    name: str
    media_type: str
    size: int
    log_time_ns: int


@dataclass
class _Contents:
    complete: bool
    schemas: dict[int, Schema]
    channels: dict[int, Channel]
    metadata: list[Metadata]
    attachments: list[AttachmentInfo]
    counts: dict[int, int]


def _indexed_contents(f: IO[bytes]) -> _Contents | None:
    """The log's contents from its summary, or None if it has no intact footer."""
    size = f.seek(0, io.SEEK_END)
    if size < 2 * len(_MAGIC) + _FOOTER_RECORD_SIZE:
        return None
    f.seek(-len(_MAGIC), io.SEEK_END)
    if f.read(len(_MAGIC)) != _MAGIC:
        return None
    f.seek(-(len(_MAGIC) + _FOOTER_RECORD_SIZE), io.SEEK_END)
    if f.read(1) != bytes([Opcode.FOOTER]):
        return None
    try:
        f.seek(0)
        reader = SeekingReader(f)
        summary = reader.get_summary()
        if summary is None or summary.statistics is None:
            return None
        metadata = list(reader.iter_metadata())
    except _READ_ERRORS:
        return None
    attachments = [
        AttachmentInfo(a.name, a.media_type, a.data_size, a.log_time)
        for a in summary.attachment_indexes
    ]
    return _Contents(
        True,
        dict(summary.schemas),
        dict(summary.channels),
        metadata,
        attachments,
        dict(summary.statistics.channel_message_counts),
    )


def _scan(f: IO[bytes]) -> Iterator[Any]:
    """Every readable record from the start, stopping quietly where the file breaks off.

    Chunks are decompressed and their CRCs checked, so a chunk cut short or half
    written ends the scan instead of yielding garbage.
    """
    f.seek(0)
    records = StreamReader(f, validate_crcs=True).records
    while True:
        try:
            record = next(records)
        except StopIteration:
            return
        except _READ_ERRORS:
            return
        yield record


def _scanned_contents(f: IO[bytes]) -> _Contents:
    contents = _Contents(False, {}, {}, [], [], {})
    for record in _scan(f):
        if isinstance(record, Message):
            contents.counts[record.channel_id] = contents.counts.get(record.channel_id, 0) + 1
        elif isinstance(record, Schema):
            contents.schemas[record.id] = record
        elif isinstance(record, Channel):
            contents.channels[record.id] = record
        elif isinstance(record, Metadata):
            contents.metadata.append(record)
        elif isinstance(record, Attachment):
            contents.attachments.append(
                AttachmentInfo(record.name, record.media_type, len(record.data), record.log_time)
            )
    return contents


def _decode_metadata(path: Path, record: Metadata) -> dict[str, Any]:
    """Values of a metadata record decoded from JSON (catchctl's records must be JSON)."""
    decoded: dict[str, Any] = {}
    for key, value in record.metadata.items():
        try:
            decoded[key] = json.loads(value)
        except json.JSONDecodeError:
            if record.name.startswith("catchctl."):
                raise LogFormatError(
                    f"{path}: metadata record {record.name!r} is not catchctl's (not JSON)"
                ) from None
            decoded[key] = value  # another tool's record: keep its text
    return decoded


class RunLog:
    """A run log opened by :func:`open_run`.

    Attributes
    ----------
    path : Path
        The file.
    metadata : dict
        Metadata records by name, values decoded from JSON (``catchctl.run``,
        ``catchctl.station``, ``catchctl.end`` and any added by the run).
    is_complete : bool
        The recorder closed the file (summary, footer and ``catchctl.end`` present).
        False for a log recovered after a crash.
    topics : dict
        Topic → message type of the channels in the file.
    message_counts : dict
        Topic → number of readable messages.
    attachments : list of AttachmentInfo
        The file's attachments.
    """

    def __init__(self, path: Path, contents: _Contents) -> None:
        self.path = path
        self._contents = contents
        self.metadata: dict[str, dict[str, Any]] = {
            record.name: _decode_metadata(path, record) for record in contents.metadata
        }
        self.is_complete = contents.complete and schemas.METADATA_END in self.metadata
        self.topics = {
            ch.topic: contents.schemas[ch.schema_id].name
            for ch in contents.channels.values()
            if ch.schema_id in contents.schemas
        }
        self.message_counts = {
            ch.topic: contents.counts.get(ch.id, 0) for ch in contents.channels.values()
        }
        self.attachments = list(contents.attachments)
        self._store: Typestore | None = None

    # -- what the run was ------------------------------------------------------------

    @property
    def run(self) -> dict[str, Any]:
        """The ``catchctl.run`` record: what the run is."""
        return self.metadata[schemas.METADATA_RUN]

    @property
    def station(self) -> dict[str, Any] | None:
        """The ``catchctl.station`` record, if the run recorded its station."""
        return self.metadata.get(schemas.METADATA_STATION)

    @property
    def end(self) -> dict[str, Any] | None:
        """The ``catchctl.end`` record, or None if the recorder never closed the log."""
        return self.metadata.get(schemas.METADATA_END)

    @property
    def schema_version(self) -> int:
        """Version of the log layout (:data:`schemas.SCHEMA_VERSION` for logs read here)."""
        return int(self.run["schema_version"])

    @property
    def start_ns(self) -> int:
        """Run-start epoch, ns since the Unix epoch (station time 0)."""
        return int(self.run["start_ns"])

    @property
    def completed(self) -> bool:
        """The run ran to its end: closed without a stop reason."""
        return bool(self.end and self.end.get("completed"))

    @property
    def stop_reason(self) -> str | None:
        """Why the run ended early; None if it completed.

        A log the recorder never closed reports that it was truncated.
        """
        if self.end is None:
            return _TRUNCATED_REASON
        return None if self.end.get("completed") else self.end.get("stop_reason")

    # -- messages --------------------------------------------------------------------

    def _typestore(self) -> Typestore:
        if self._store is None:
            self._store = schemas.typestore_from_definitions(
                (s.name, s.data.decode()) for s in self._contents.schemas.values()
            )
        return self._store

    def _raw(self, topics: Sequence[str]) -> Iterator[tuple[Channel, Message]]:
        """(channel, message) of the given topics: log-time order if indexed, else file order."""
        wanted = {cid: ch for cid, ch in self._contents.channels.items() if ch.topic in topics}
        if not wanted:
            return
        with open(self.path, "rb") as f:
            if self._contents.complete:
                try:
                    for _, channel, message in SeekingReader(f).iter_messages(
                        topics=list(topics), log_time_order=True
                    ):
                        yield channel, message
                except _READ_ERRORS as err:
                    raise LogFormatError(f"{self.path}: corrupt log ({err})") from None
            else:
                for record in _scan(f):
                    if isinstance(record, Message) and record.channel_id in wanted:
                        yield wanted[record.channel_id], record

    def _check_topic(self, topic: str) -> None:
        if topic not in self.topics and topic not in schemas.TOPICS:
            known = ", ".join(sorted(self.topics)) or "none"
            raise InputError(f"{self.path}: no topic {topic!r} in this log (topics: {known})")

    def _t(self, log_time: int) -> float:
        return (log_time - self.start_ns) / 1e9

    def iter(self, topic: str) -> Iterator[tuple[float, Any]]:
        """Yield ``(t, message)`` for every message on ``topic``, decoded one at a time.

        ``t`` is station time, s. Messages are rosbags message objects (attributes as in
        the ``.msg`` files; numeric arrays as NumPy arrays). A catchctl topic that the
        run did not record yields nothing.

        Raises
        ------
        InputError
            A topic that is neither in the log nor a catchctl topic.
        """
        self._check_topic(topic)
        typename = self.topics.get(topic)
        if typename is None:
            return
        deserialize = self._typestore().deserialize_cdr
        for _, message in self._raw([topic]):
            yield self._t(message.log_time), deserialize(message.data, typename)

    def _check_field(self, typename: str, path: str) -> None:
        fielddefs = self._typestore().fielddefs
        if typename not in fielddefs:  # a catchctl topic this run did not record
            fielddefs = schemas.typestore().fielddefs
        current = typename
        for depth, name in enumerate(path.split(".")):
            fields = dict(fielddefs[current][1])
            if name not in fields:
                raise InputError(f"{current} has no field {path!r}")
            nodetype, spec = fields[name]
            if nodetype == Nodetype.NAME:
                current = spec
            elif depth != len(path.split(".")) - 1:
                raise InputError(f"{typename}: field {path!r} does not lead to a value")

    def read_topic_arrays(self, topic: str, fields: Sequence[str]) -> dict[str, np.ndarray]:
        """Columns of ``topic``: one array per field, one row per message.

        Parameters
        ----------
        topic : str
            E.g. :data:`schemas.TOPIC_THETA`.
        fields : sequence of str
            Field paths, dotted into nested messages (``"wrench.force.x"``); ``"t"`` is
            the station time of each message, s.

        Returns
        -------
        dict of str to ndarray
            Scalars give shape (m,); fixed-length arrays (m, k); arrays whose length
            varies give an object array of m arrays.
        """
        self._check_topic(topic)
        typename = self.topics.get(topic) or schemas.TOPICS[topic]
        for field in fields:
            if field != "t":
                self._check_field(typename, field)
        paths = [(field, field.split(".")) for field in fields]
        columns: dict[str, list[Any]] = {field: [] for field in fields}
        for t, msg in self.iter(topic):
            for field, path in paths:
                if field == "t":
                    columns[field].append(t)
                    continue
                value = msg
                for name in path:
                    value = getattr(value, name)
                columns[field].append(value)
        return {field: _stack(values) for field, values in columns.items()}

    def frames(self, *, with_field: bool = True) -> Iterator[SensorFrame]:
        """The recorded sensor frames, rebuilt as :class:`SensorFrame` objects.

        Parts of a frame (wrench, taxels, frame info, field) share a stamp; a frame
        is yielded once all its parts were read, so a frame cut by a crash is left out.
        ``field_phi`` has shape (nx, ny, nz); ``field_force`` (ny, nz) when it holds
        ny·nz values. With ``with_field=False`` the field is not decoded.
        """
        required = (schemas.TOPIC_WRENCH, schemas.TOPIC_TAXELS, schemas.TOPIC_FRAME)
        topics = list(required)
        if with_field and schemas.TOPIC_FIELD in self.topics:
            topics.append(schemas.TOPIC_FIELD)
        store = self._typestore()
        # a frame's parts were written one after the other with one stamp and sequence,
        # so they arrive together in either reading order
        key: tuple[int, int] | None = None
        parts: dict[str, Any] = {}
        for channel, message in self._raw(topics):
            if (message.log_time, message.sequence) != key:
                if all(topic in parts for topic in required):
                    yield self._frame(parts)
                key, parts = (message.log_time, message.sequence), {}
            parts[channel.topic] = store.deserialize_cdr(message.data, self.topics[channel.topic])
            parts["log_time"] = message.log_time
        if all(topic in parts for topic in required):
            yield self._frame(parts)

    def _frame(self, parts: dict[str, Any]) -> SensorFrame:
        cloud = point_cloud_array(parts[schemas.TOPIC_TAXELS])
        info = parts[schemas.TOPIC_FRAME]
        field = parts.get(schemas.TOPIC_FIELD)
        phi = face = None
        if field is not None:
            phi = np.asarray(field.phi).reshape(field.nx, field.ny, field.nz)
            face = np.asarray(field.face_force)
            if face.size == field.ny * field.nz:
                face = face.reshape(field.ny, field.nz)
        return SensorFrame(
            t=self._t(parts["log_time"]),
            seq=int(info.seq),
            taxel_force=cloud["force"].astype(float),
            taxel_displacement=cloud["deformation"].astype(float),
            activated=cloud["activated"].astype(bool),
            resultant_force=float(parts[schemas.TOPIC_WRENCH].wrench.force.x),
            ee_depth=float(info.ee_depth),
            field_phi=phi,
            field_force=face,
        )

    def frame_arrays(self) -> dict[str, np.ndarray]:
        """All frames as columns (field left out).

        Returns
        -------
        dict of str to ndarray
            ``t``, ``seq``, ``resultant_force``, ``ee_depth`` of shape (m,), and
            ``taxel_force``, ``taxel_displacement``, ``activated`` of shape (m, n).
        """
        columns: dict[str, list[Any]] = {
            "t": [],
            "seq": [],
            "resultant_force": [],
            "ee_depth": [],
            "taxel_force": [],
            "taxel_displacement": [],
            "activated": [],
        }
        for frame in self.frames(with_field=False):
            for name, values in columns.items():
                values.append(getattr(frame, name))
        return {name: _stack(values) for name, values in columns.items()}

    def attachment(self, name: str) -> bytes:
        """The data of the attachment called ``name`` (e.g. ``"report.png"``)."""
        if not any(a.name == name for a in self.attachments):
            names = ", ".join(a.name for a in self.attachments) or "none"
            raise InputError(f"{self.path}: no attachment {name!r} (attachments: {names})")
        with open(self.path, "rb") as f:
            if self._contents.complete:
                records: Iterator[Any] = SeekingReader(f).iter_attachments()
            else:
                records = _scan(f)
            for record in records:
                if isinstance(record, Attachment) and record.name == name:
                    return bytes(record.data)
        raise LogFormatError(f"{self.path}: attachment {name!r} is unreadable")


def _stack(values: list[Any]) -> np.ndarray:
    if not values:
        return np.empty(0)
    first = np.shape(values[0])
    if all(np.shape(v) == first for v in values):
        return np.asarray(values)
    out = np.empty(len(values), dtype=object)
    out[:] = [np.asarray(v) for v in values]
    return out


def open_run(path: str | os.PathLike[str]) -> RunLog:
    """Open a catchctl run log, recovering it by a scan if it has no summary.

    Raises
    ------
    LogFormatError
        Missing file, not an MCAP file, not a catchctl log (no ``catchctl.run``
        record), or a schema version this catchctl does not read.
    """
    path = Path(path)
    if not path.is_file():
        raise LogFormatError(f"{path}: no such log file")
    try:
        f = open(path, "rb")
    except OSError as err:
        raise LogFormatError(f"{path}: cannot open ({err.strerror})") from None
    with f:
        if f.read(len(_MAGIC)) != _MAGIC:
            raise LogFormatError(f"{path}: not an MCAP file")
        contents = _indexed_contents(f) or _scanned_contents(f)
    log = RunLog(path, contents)
    if schemas.METADATA_RUN not in log.metadata:
        hint = "" if contents.complete else "; the file is truncated"
        raise LogFormatError(f"{path}: not a catchctl log (no catchctl.run metadata{hint})")
    try:
        version, _ = log.schema_version, log.start_ns
    except (KeyError, TypeError, ValueError):
        raise LogFormatError(f"{path}: catchctl.run lacks schema_version or start_ns") from None
    if version != schemas.SCHEMA_VERSION:
        raise LogFormatError(
            f"{path}: log schema version {version}; this catchctl reads version "
            f"{schemas.SCHEMA_VERSION}"
        )
    return log
