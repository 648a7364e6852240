"""The run log: one MCAP file per run (ROS 2 profile, CDR messages, zstd chunks).

:mod:`catchctl.recording.schemas` holds the message definitions and the topic
registry, :mod:`catchctl.recording.writer` the recorder the run loop feeds
(:class:`~catchctl.recording.writer.RunRecorder`), and
:mod:`catchctl.recording.reader` reads a log back, recovering one that a crash left
without its summary (:func:`~catchctl.recording.reader.open_run`);
:mod:`catchctl.recording.station_record` encodes the station record and rebuilds its
taxel layout and grid. The format is described in ``docs/logs.md``.
"""

__all__: list[str] = []
