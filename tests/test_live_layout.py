"""The shipped Foxglove layout (issue 17): every panel reads what the log really holds.

Each message path of the layout is resolved against the log's topic registry and the
message definitions (a message built from the ``.msg`` files must have the field), and
each path into the θ̂ script's output against the script's own output type, so a
renamed field or topic breaks this test rather than leaving an empty panel.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from catchctl.commands.layout import write_layout
from catchctl.errors import OutputError
from catchctl.recording import schemas
from catchctl.recording.layout_build import THETA_SCRIPT_OUTPUT, build_layout, layout_path

REPO = Path(__file__).resolve().parents[1]


def _layout() -> dict:
    return json.loads(layout_path().read_text(encoding="utf-8"))


def _panels(node: dict) -> list[dict]:
    if node.get("type") == "panel":
        return [node]
    return [p for item in node.get("items", []) for p in _panels(item["content"])]


def _paths(layout: dict) -> list[str]:
    """Every message path the panels read (plot series, raw messages, 3D topics)."""
    found = []
    for panel in _panels(layout["content"]):
        config = panel["config"]
        found += [series["value"] for series in config.get("paths", [])]
        if "topicPath" in config:
            found.append(config["topicPath"])
        found += list(config.get("topics", {}))
    return found


def _split(path: str, topics: list[str]) -> tuple[str, list[str]]:
    topic = max((t for t in topics if path == t or path.startswith(t + ".")), key=len)
    rest = path[len(topic) + 1 :]
    return topic, rest.split(".") if rest else []


def test_the_packaged_layout_is_the_one_its_builder_makes():
    assert layout_path().read_text(encoding="utf-8").strip() == build_layout().strip()


def test_every_panel_path_names_a_logged_topic_and_a_field_of_its_type():
    layout = _layout()
    script = layout["userScripts"]["catchctl-theta-interval"]["sourceCode"]
    script_fields = set(re.findall(r"(\w+): number", script))
    topics = [*schemas.TOPICS, THETA_SCRIPT_OUTPUT]
    paths = _paths(layout)
    assert len(paths) >= 15
    for path in paths:
        topic, fields = _split(path, topics)
        if topic == THETA_SCRIPT_OUTPUT:
            assert len(fields) == 1 and fields[0] in script_fields, path
            continue
        msg = schemas.message_factory(schemas.TOPICS[topic]).build({}, None)
        for name in fields:
            assert hasattr(msg, name), path
            msg = getattr(msg, name)


def test_the_layout_covers_the_issues_panels():
    paths = _paths(_layout())
    for wanted in (
        f"{schemas.TOPIC_WRENCH}.wrench.force.x",
        f"{schemas.TOPIC_REFERENCE}.target_force",
        f"{schemas.TOPIC_FRAME}.ee_depth",
        f"{schemas.TOPIC_REFERENCE}.reference_area",
        f"{schemas.TOPIC_TRUE_CONTACT}.contact_area",
        schemas.TOPIC_TAXELS,
        f"{schemas.TOPIC_THETA}.epsilon",
        f"{THETA_SCRIPT_OUTPUT}.lam_hi",
    ):
        assert wanted in paths, wanted


def test_the_script_reads_the_covariance_diagonal_of_a_row_major_4x4():
    script = _layout()["userScripts"]["catchctl-theta-interval"]["sourceCode"]
    assert "cov.length === 16" in script and "cov[5 * i]" in script
    assert f'export const inputs = ["{schemas.TOPIC_THETA}"]' in script


def test_write_layout_writes_the_packaged_bytes_and_refuses_a_folder(tmp_path):
    out = write_layout(tmp_path / "sub" / "layout.json")
    assert out.read_bytes() == layout_path().read_bytes()
    with pytest.raises(OutputError, match="is a folder"):
        write_layout(tmp_path)


def test_the_layout_command_writes_the_file(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "catchctl.cli", "layout", "--out", "x.json"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
        env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"},
    )
    assert proc.returncode == 0, proc.stderr
    assert json.loads((tmp_path / "x.json").read_text(encoding="utf-8"))["version"] == 1
