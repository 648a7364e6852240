"""The fingertip's tactile sensing: the taxel layout and the sensor model.

:mod:`catchctl.sensing.layout` turns the vendor's 3-D taxel coordinates (PX6AX-GEN3-DP-M2826,
shipped in ``data/`` with its attribution) into a
:class:`~catchctl.core.layouts.TaxelLayout`; :mod:`catchctl.sensing.sensor_model`
samples the plant's contact face at the taxels and produces
:class:`~catchctl.core.frames.SensorFrame` objects (model.md §2). Import the
submodules directly.
"""

__all__: list[str] = []
