"""Every exit code catchctl returns is defined in catchctl/errors.py (issue 12)."""

from __future__ import annotations

import ast
from pathlib import Path

from catchctl import errors

ROOT = Path(__file__).resolve().parents[1] / "catchctl"
ERRORS = ROOT / "errors.py"
_EXITS = {"Exit", "exit", "SystemExit", "_exit"}


def _called_name(node: ast.Call) -> str:
    f = node.func
    return f.attr if isinstance(f, ast.Attribute) else f.id if isinstance(f, ast.Name) else ""


def _literal_codes(path: Path) -> list[str]:
    """Exits with a literal non-zero code, and ``exit_code`` / ``EXIT_*`` set to a literal."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Call) and _called_name(node) in _EXITS:
            args = [*node.args, *(k.value for k in node.keywords if k.arg in ("code", None))]
            if any(isinstance(a, ast.Constant) and a.value not in (0, None) for a in args):
                found.append(f"{path.relative_to(ROOT.parent)}:{node.lineno}")
        if isinstance(node, ast.Assign | ast.AnnAssign) and isinstance(node.value, ast.Constant):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            for t in targets:
                name = t.attr if isinstance(t, ast.Attribute) else getattr(t, "id", "")
                if name == "exit_code" or name.startswith("EXIT_"):
                    found.append(f"{path.relative_to(ROOT.parent)}:{node.lineno}")
    return found


def test_no_exit_code_is_written_as_a_number_outside_errors_py():
    bad = [hit for p in sorted(ROOT.rglob("*.py")) if p != ERRORS for hit in _literal_codes(p)]
    assert not bad, "exit codes belong in catchctl/errors.py: " + ", ".join(bad)


def test_the_scan_sees_the_codes_errors_py_defines():
    # errors.py itself is where the literals are; the scan must find them there
    assert len(_literal_codes(ERRORS)) >= 7


def test_each_error_class_has_its_own_documented_code():
    codes = {
        errors.InputError: 2,
        errors.LogFormatError: 3,
        errors.CalibrationError: 4,
        errors.DeviceError: 5,
        errors.SafetyStop: 6,
    }
    for cls, code in codes.items():
        assert cls.exit_code == code
    assert errors.EXIT_FAILED_RUNS == 1 and errors.EXIT_INTERRUPTED == 130
    assert errors.signal_exit_code(15) == 143 and errors.signal_exit_code(1) == 129
