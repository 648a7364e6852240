"""The ground floor: shared types, name lists, physical defaults and atomic file writes.

Every other package of catchctl imports from here and from below only; nothing here
imports scipy, matplotlib or any other catchctl package (``tests/test_import_graph.py``).
Each module has one job:

- ``defaults``: the physical and procedural defaults (control step, sample times,
  approach speed, default material), each with its unit;
- ``names``: the closed name lists (devices, channels, force sources, kinds, θ's names);
- ``files``: atomic file writes;
- the shared data types (frames, layouts, station information, commands).
"""

__all__: list[str] = []
