"""``--help`` of every command: examples, no type tag on flags, defaults, no stray text."""

from __future__ import annotations

import re

import pytest
from typer.testing import CliRunner

from catchctl.cli import app

COMMANDS = (
    (),
    ("press",),
    ("calibrate",),
    ("analyze",),
    ("batch",),
    ("materials",),
    ("simulate",),
    ("devices",),
    ("devices", "check"),
)
# the design card's usage lines must be among the examples
DESIGN_CARD = {
    (): ("catchctl calibrate", "catchctl press --material foam", "catchctl analyze results/"),
    ("calibrate",): ("catchctl calibrate",),
    ("press",): ("catchctl press --material foam",),
    ("analyze",): ("catchctl analyze results/",),
    ("batch",): ("catchctl batch protocols/table2.toml",),
}


def _help(cmd: tuple[str, ...]) -> str:
    result = CliRunner().invoke(app, [*cmd, "--help"], env={"COLUMNS": "200"}, color=False)
    assert result.exit_code == 0, result.output
    return result.output


@pytest.mark.parametrize("cmd", COMMANDS, ids=lambda c: " ".join(c) or "catchctl")
def test_help_has_examples_and_no_bool_tags_or_stray_fragments(cmd):
    text = _help(cmd)
    assert "Examples:" in text
    examples = text[text.index("Examples:") :]
    assert examples.count("catchctl ") >= 1
    for line in DESIGN_CARD.get(cmd, ()):
        assert re.search(rf"^\s*{re.escape(line)}\s*$", examples, re.M), line
    assert "<bool>" not in text
    # what rich markup leaves of a "[default: ...]" written into a help text: "N ." before
    # a space or the line's end ("preset .toml" is a file suffix, not a leftover)
    assert not re.search(r"\w \.(\s|$)", text, re.M), re.search(r".{20}\w \..{5}", text)
    assert "<list[" not in text


def test_defaults_are_shown():
    text = _help(("press",))
    for shown in ("[default: step]", "[default: 17.0]", "[default: results]", "nano-foam"):
        assert shown in text
    text = _help(("calibrate",))
    assert "[default: 3]" in text and "multisine, chirp, step, ramp" in text


def test_simulate_reading_default_is_the_librarys():
    """``--reading`` is spelled out in cli.py (help imports no numerics); it must be the
    reading the library maps for."""
    import typer.main

    from catchctl.model.material import DEFAULT_READING

    simulate = typer.main.get_command(app).commands["simulate"]  # type: ignore[attr-defined]
    reading = next(p for p in simulate.params if p.name == "reading")
    assert reading.default == DEFAULT_READING == "contact-layer"
    assert "[default: contact-layer]" in _help(("simulate",))
