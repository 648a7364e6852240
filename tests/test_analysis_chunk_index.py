"""The analyze reader's fast path: messages found by the chunks' message indexes.

:mod:`catchctl.analysis.chunk_index` must hand back exactly what ``mcap``'s reader gives
in file order (the same messages, times and bytes), ``read_run`` must compute the same
record either way, and a log whose indexes cannot be used must be read the old way.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from mcap.reader import SeekingReader
from mcap.writer import CompressionType, IndexType, Writer

from catchctl.analysis import logs
from catchctl.analysis.chunk_index import NotIndexed, indexed_messages
from catchctl.core.frames import SensorFrame
from catchctl.recording import schemas
from catchctl.recording.reader import open_run
from catchctl.recording.writer import RunRecorder

YZ = np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 2.0], [-2.0, 0.0], [0.0, -2.0], [2.0, 2.0]])
META = {
    "kind": "press", "run_id": "synthetic", "material": "nano-foam", "profile": "step",
    "target_force_n": 8.0, "gains": {"lambda1": 0.2, "lambda2": 0.5}, "seed": 1,
}  # fmt: skip
TIMES = (0.5, 1.0, 1.5, 2.0)
TOPICS = (*logs._TOPICS, schemas.TOPIC_DEPTH_COMMAND)


def _write_press_log(path, seed: int, chunk_size: int = 4096) -> None:
    """Frames, references and a 100 Hz controller topic, spread over many small chunks."""
    rng = np.random.default_rng(seed)
    t = np.arange(151) / 60.0
    with RunRecorder(path, META, chunk_size=chunk_size) as rec:
        for k in range(t.size):
            defo = rng.uniform(0.0, 0.3, YZ.shape[0]).astype(np.float32)
            frame = SensorFrame(float(t[k]), k, defo * 2.0, defo, defo > 0.1, 8 + rng.normal(), 1.0)
            rec.write_frame(frame, positions_mm=YZ)
            rec.write(
                schemas.TOPIC_REFERENCE, float(t[k]), target_force=8.0,
                point_y=YZ[:, 0], point_z=YZ[:, 1],
                point_deformation=np.full(YZ.shape[0], 0.2, np.float32),
                point_index=np.arange(YZ.shape[0]), point_activated=np.ones(6, bool),
            )  # fmt: skip
            for j in range(2):
                rec.write(schemas.TOPIC_DEPTH_COMMAND, float(t[k]) + j / 120, depth=0.01 * k)


@pytest.fixture
def log_path(tmp_path):
    path = tmp_path / "run.mcap"
    _write_press_log(path, seed=5)
    return path


def _decoded(stream) -> list[tuple[str, float, str]]:
    return [(topic, t, repr(decode())) for topic, t, decode in stream]


def test_the_index_path_gives_what_mcaps_reader_gives_in_file_order(log_path):
    log = open_run(log_path)
    with open(log_path, "rb") as f:
        assert len(SeekingReader(f).get_summary().chunk_indexes) > 5  # many chunks
    assert logs._index_parts(log, TOPICS) is not None  # the fast path is taken
    fast = _decoded(logs._chunked_stream(log, TOPICS, ordered=False))
    slow = _decoded(logs._indexed_stream(log, TOPICS, ordered=False))
    assert len(fast) == sum(log.message_counts[t] for t in TOPICS)
    assert fast == slow


def test_read_run_gives_the_same_record_with_and_without_the_index_path(log_path, monkeypatch):
    fast = logs.read_run(log_path, TIMES)
    monkeypatch.setattr(logs, "_index_parts", lambda log, topics: None)
    slow = logs.read_run(log_path, TIMES)
    assert isinstance(fast, logs.RunRecord), fast
    assert fast.samples == slow.samples and len(fast.samples) == len(TIMES)
    for name in ("t", "force_n", "target_force_n", "contact_area_mm2", "reference_area_mm2"):
        np.testing.assert_array_equal(getattr(fast.trace, name), getattr(slow.trace, name))
    assert (fast.n_frames, fast.t_end, fast.notes) == (slow.n_frames, slow.t_end, slow.notes)


def test_a_log_without_message_indexes_is_read_record_by_record(tmp_path):
    """Chunk indexes but no message indexes: the counts do not add up, mcap reads it."""
    src = tmp_path / "indexed.mcap"
    _write_press_log(src, seed=6)
    dst = tmp_path / "unindexed.mcap"
    with open(src, "rb") as f_in, open(dst, "wb") as f_out:
        reader = SeekingReader(f_in)
        w = Writer(f_out, compression=CompressionType.ZSTD, chunk_size=4096,
                   index_types=IndexType.ALL & ~IndexType.MESSAGE)  # fmt: skip
        w.start(profile="ros2", library="test")
        for name, meta in ((m.name, m.metadata) for m in reader.iter_metadata()):
            w.add_metadata(name, meta)
        schema_ids, channel_ids = {}, {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if schema.id not in schema_ids:
                schema_ids[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channel_ids:
                channel_ids[channel.id] = w.register_channel(
                    channel.topic, channel.message_encoding, schema_ids[schema.id]
                )
            w.add_message(channel_ids[channel.id], message.log_time, message.data,
                          message.publish_time, message.sequence)  # fmt: skip
        w.finish()
    log = open_run(dst)
    assert log.is_complete
    assert logs._index_parts(log, TOPICS) is None
    record, reference = logs.read_run(dst, TIMES), logs.read_run(src, TIMES)
    assert record.samples == reference.samples


def test_an_index_that_points_elsewhere_is_refused(log_path):
    with open(log_path, "rb") as f:
        summary = SeekingReader(f).get_summary()
        wanted = {c: ch.topic for c, ch in summary.channels.items() if ch.topic in TOPICS}
        first = summary.chunk_indexes[0]
        offsets = {c: o + 1 for c, o in first.message_index_offsets.items()}
        summary.chunk_indexes[0] = dataclasses.replace(first, message_index_offsets=offsets)
        with pytest.raises(NotIndexed):
            list(indexed_messages(f, summary, wanted))
