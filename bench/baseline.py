"""The code paths issue 14 replaced, loaded from git, so before and after run side by side.

``load_module(rev, path)`` compiles the file ``path`` as it was at commit ``rev`` into a
module of its own (``sys.modules`` name ``baseline_<rev>_<stem>``); it imports the rest
of catchctl as it is now. The benchmarks use it for the plant (``catchctl/model/plant.py``)
and the control modules at ``BASELINE`` (main before issue 14's numerics, e78ad5d), so
the "before" rows are measured in the same process, on the same machine and load, as the
"after" rows.
"""

from __future__ import annotations

import subprocess
import sys
import types
from pathlib import Path

__all__ = ["BASELINE", "BaselineError", "baseline_modules", "load_module"]

BASELINE = "e78ad5d"
"""main before issue 14's numerics (2026-12-16)."""

_ROOT = Path(__file__).resolve().parent.parent


class BaselineError(RuntimeError):
    """The baseline revision or file cannot be read (not a git checkout, unknown commit)."""


def load_module(rev: str, path: str, replace: dict[str, types.ModuleType] | None = None):
    """The module ``path`` (repository-relative) as of commit ``rev``.

    Parameters
    ----------
    rev : str
        A commit the checkout has.
    path : str
        The file, e.g. ``catchctl/model/plant.py``.
    replace : dict, optional
        Import names to redirect while the old file runs (e.g. an old control module
        that must use the old plant): ``{"catchctl.model.plant": old_plant}``.
    """
    try:
        source = subprocess.run(
            ["git", "show", f"{rev}:{path}"],
            cwd=_ROOT,
            capture_output=True,
            text=True,
            check=True,
            timeout=30,
        ).stdout
    except (OSError, subprocess.SubprocessError) as exc:
        raise BaselineError(f"cannot read {path} at {rev}: {exc}") from exc
    name = f"baseline_{rev}_{Path(path).stem}"
    module = types.ModuleType(name)
    module.__file__ = f"{rev}:{path}"
    saved = {k: sys.modules.get(k) for k in (replace or {})}
    sys.modules[name] = module  # dataclasses look their module up while the class is built
    try:
        sys.modules.update(replace or {})
        exec(compile(source, module.__file__, "exec"), module.__dict__)
    finally:
        for k, v in saved.items():
            if v is None:
                sys.modules.pop(k, None)
            else:
                sys.modules[k] = v
    return module


def baseline_modules(rev: str = BASELINE) -> dict[str, types.ModuleType]:
    """The plant and the control modules at ``rev``, wired to each other.

    Returns ``{"plant", "field_observer", "planner", "press_controller"}``; the old
    controller runs on the old observer and planner, which run on the old plant.
    """
    plant = load_module(rev, "catchctl/model/plant.py")
    uses_plant = {"catchctl.model.plant": plant}
    observer = load_module(rev, "catchctl/control/field_observer.py", uses_plant)
    planner = load_module(rev, "catchctl/control/planner.py", uses_plant)
    controller = load_module(
        rev,
        "catchctl/control/press_controller.py",
        {"catchctl.control.field_observer": observer, "catchctl.control.planner": planner},
    )
    return {
        "plant": plant,
        "field_observer": observer,
        "planner": planner,
        "press_controller": controller,
    }
