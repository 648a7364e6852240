"""Output folders and run ids, checked before any work is done.

A command that writes results first asks :func:`check_output_dir` whether its folder can
be created and written; the answer comes from trying (a probe folder and file, removed
at once), because permission bits say nothing of a read-only file system or of a root
user. Run ids become folder names: :func:`check_run_id` accepts only one plain path
component, so that no run writes outside ``--out``.
"""

from __future__ import annotations

import contextlib
import os
import re
import tempfile
from pathlib import Path

from catchctl.errors import InputError, OutputError

__all__ = ["RUN_ID_RULE", "check_output_dir", "check_run_id"]

_RUN_ID_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._+-]{0,199}$")
RUN_ID_RULE = (
    "one folder name: letters, digits and . _ + - , starting with a letter or digit, "
    "at most 200 characters"
)


def check_run_id(run_id: str, option: str = "--run-id") -> str:
    """Return ``run_id`` if it is a single safe path component, else raise.

    Raises
    ------
    InputError
        Empty, ``.``/``..``, a separator, an absolute path, or other characters.
    """
    if not isinstance(run_id, str) or not _RUN_ID_RE.match(run_id) or run_id in (".", ".."):
        raise InputError(f"{option} {run_id!r} is not allowed ({RUN_ID_RULE})")
    return run_id


def _nearest_existing(path: Path) -> Path:
    p = path
    while not os.path.lexists(p):
        parent = p.parent
        if parent == p:
            break
        p = parent
    return p


def check_output_dir(path: str | Path, option: str = "--out") -> Path:
    """Check that ``path`` is, or can be made, a folder this process can write in.

    Nothing is left behind: the probe folder and file are removed at once.

    Parameters
    ----------
    path : path-like
        The output folder.
    option : str
        The option that named it, for the message.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    OutputError
        One line naming the path and the reason (a file in the way, a read-only file
        system, no permission, ...).
    """
    target = Path(path)
    if target.exists() and not target.is_dir():
        raise OutputError(f"{option} {target}: exists and is not a folder")
    base = _nearest_existing(target.absolute())
    if not base.is_dir():
        raise OutputError(f"{option} {target}: cannot create it: {base} is a file, not a folder")
    try:
        probe_dir = tempfile.mkdtemp(prefix=".catchctl-probe-", dir=base)
    except OSError as exc:
        verb = "write in" if base == target.absolute() else "create"
        raise OutputError(
            f"{option} {target}: cannot {verb} it ({exc.strerror or exc})"
            + ("" if verb == "write in" else f" in {base}")
        ) from None
    try:
        fd, probe = tempfile.mkstemp(dir=probe_dir)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise OutputError(
            f"{option} {target}: cannot write in it ({exc.strerror or exc})"
        ) from None
    finally:
        with contextlib.suppress(OSError):
            os.rmdir(probe_dir)
    return target
