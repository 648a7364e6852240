"""The station record: what the recorder writes, a reader rebuilds (issue 12)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from catchctl.core.commands import DepthCommand, ForceCommand
from catchctl.core.layouts import TaxelLayout
from catchctl.core.station import StationInfo
from catchctl.errors import LogFormatError
from catchctl.model.grid import column_grid, disk_grid, rectangle_grid
from catchctl.recording.station_record import (
    RecordedStation,
    decode_grid,
    decode_layout,
    encode_station,
)
from catchctl.recording.writer import encode_metadata


def _through_the_log(info: StationInfo) -> dict:
    """The record as a reader gets it back: JSON text per key, as MCAP metadata holds it."""
    return {k: json.loads(v) for k, v in encode_metadata(encode_station(info)).items()}


def _layout(n: int = 7) -> TaxelLayout:
    rng = np.random.default_rng(3)
    return TaxelLayout(
        "test-pad", rng.normal(size=(n, 2)), rng.random(n), 0.5 + rng.random(n), np.arange(n) + 1
    )


@pytest.mark.parametrize(
    "grid",
    [
        rectangle_grid(10.0, 20.0, 24.0, nx=4, ny=5, nz=6),
        disk_grid(8.0, 30.0, nx=5, n_across=7),
        column_grid(12.0, nx=6),
    ],
    ids=["rectangle", "disk", "column"],
)
def test_layout_and_grid_survive_the_log(grid):
    layout = _layout()
    info = StationInfo("s", ("taxels", "field"), 100.0, layout, (DepthCommand, ForceCommand), grid)
    record = _through_the_log(info)
    back = decode_layout(record, "run.mcap")
    assert back.name == layout.name and back.count == layout.count
    for attr in ("positions_mm", "heights_mm", "areas_mm2", "indices"):
        np.testing.assert_array_equal(getattr(back, attr), getattr(layout, attr))
    rebuilt = decode_grid(record, "run.mcap")
    assert rebuilt.describe() == grid.describe()
    np.testing.assert_array_equal(rebuilt.mask, grid.mask)
    assert record["frame_rate_hz"] == 100.0
    assert record["commands"] == ["DepthCommand", "ForceCommand"]


def test_missing_parts_are_log_format_errors_naming_the_file():
    record = _through_the_log(StationInfo("s", ("taxels",), 60.0, _layout()))
    with pytest.raises(LogFormatError, match=r"^run\.mcap: the log does not describe its grid$"):
        decode_grid(record, "run.mcap")
    del record["taxels"]["heights_mm"]
    with pytest.raises(LogFormatError, match=r"^run\.mcap: .* taxel layout$"):
        decode_layout(record, "run.mcap")
    with pytest.raises(LogFormatError, match="grid"):
        decode_grid({"grid": {"cross_section": "hexagon", "depth_mm": 1, "nx": 3}}, "run.mcap")


def test_the_lenient_view_reads_a_full_record_as_written():
    layout = _layout(5)
    info = StationInfo("s", ("taxels", "resultant"), 120.0, layout, metadata={"k": 1})
    view = RecordedStation(_through_the_log(info))
    assert view.frame_rate_hz == 120.0 and view.channels == ("taxels", "resultant")
    assert view.metadata == {"k": 1} and view.taxel_count == 5
    np.testing.assert_array_equal(view.taxel_positions_mm, layout.positions_mm)
    np.testing.assert_array_equal(view.taxel_areas_mm2, layout.areas_mm2)
    np.testing.assert_array_equal(view.taxel_indices(5), layout.indices)


@pytest.mark.parametrize("record", [None, {}, {"taxels": None, "frame_rate_hz": "fast"}])
def test_the_lenient_view_of_a_missing_record_is_empty(record):
    view = RecordedStation(record)
    assert view.frame_rate_hz is None and view.channels == () and view.metadata == {}
    assert view.taxel_count == 0 and view.taxel_positions_mm.size == 0
    assert view.taxel_areas_mm2.size == 0
    np.testing.assert_array_equal(view.taxel_indices(3), [0, 1, 2])
