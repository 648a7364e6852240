"""The ground floor: shared types, name lists, physical defaults and atomic file writes.

Every other package of catchctl imports from here and from below only; nothing here
imports scipy, matplotlib or any other catchctl package (``tests/test_import_graph.py``).
Each module has one job:

- ``defaults``: the physical and procedural defaults (control step, sample times,
  approach speed, default material), each with its unit;
- ``names``: the closed name lists (devices, channels, force sources, kinds, θ's names);
- ``files``: atomic file writes;
- ``realtime``: the interpreter's settings while a device's clock runs;
- ``shutdown``: a command's process ends without the interpreter's last collection;
- the shared data types: ``frames`` (:class:`SensorFrame` and its :class:`GroundTruth`),
  ``layouts`` (:class:`TaxelLayout`), ``commands`` (:class:`DepthCommand`,
  :class:`ForceCommand`), ``station`` (:class:`StationInfo` and the channel names).
"""

__all__: list[str] = []
