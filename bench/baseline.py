"""The "before" code of a benchmark: one mechanism for every before/after figure.

A baseline is a catchctl tree other than this checkout's: the package as it was at a git
revision (``--baseline REV``; extracted once per process with ``git archive`` into a
temporary folder, removed at exit) or a copy already on disk (``--baseline-src DIR``, a
folder holding ``catchctl/``, e.g. a ``git worktree`` of the revision). A script uses it
in one of three ways, all from the same :class:`Baseline`:

``Baseline.module(path)``
    One file of the baseline compiled as a private module (``sys.modules`` name
    ``baseline_<label>_<stem>``) that imports the rest of catchctl as it is now: the old
    plant or controller beside the new one, in one process, on the same inputs
    (``bench_plant.py``, ``bench_press.py``, through :func:`load_module` and
    :func:`baseline_modules`).
``Baseline.import_package(*names)``
    The baseline's whole catchctl, imported in this process beside this checkout's: its
    modules are taken out of ``sys.modules`` afterwards and this checkout's put back, so
    both are usable at once (``bench_plant_reading.py``). An import the old code runs
    later, inside a function (the plant imports its numba kernels when the first plant
    is built), would find this checkout's modules: run such code inside
    ``with baseline.active():``, which puts the baseline's modules back for its duration.
``Baseline.tree``
    The folder to put on ``PYTHONPATH`` of a fresh process (``bench_press_process.py``).

:func:`add_arguments` gives a script the flags ``--baseline REV``, ``--baseline-src DIR``
and ``--no-baseline`` (or another prefix, for a second baseline), :func:`from_args` the
:class:`Baseline` they name, or None.
"""

from __future__ import annotations

import argparse
import atexit
import contextlib
import importlib
import io
import re
import shutil
import subprocess
import sys
import tarfile
import tempfile
import types
from collections.abc import Iterator
from pathlib import Path

__all__ = [
    "BASELINE",
    "Baseline",
    "BaselineError",
    "add_arguments",
    "baseline_modules",
    "from_args",
    "load_module",
]

BASELINE = "e78ad5d"
"""main before issue 14's numerics (2026-12-16)."""

ROOT = Path(__file__).resolve().parent.parent

# one extraction per revision and process, whichever Baseline asks for it
_TREES: dict[str, Path] = {}


class BaselineError(RuntimeError):
    """The baseline cannot be read (not a git checkout, unknown commit, no catchctl/)."""


class Baseline:
    """The catchctl of a git revision (``rev``) or of a folder (``src``), not both.

    Parameters
    ----------
    rev : str, optional
        A commit this checkout has.
    src : path, optional
        A folder holding a ``catchctl/`` package.
    """

    def __init__(self, rev: str | None = None, src: str | Path | None = None) -> None:
        if (rev is None) == (src is None):
            raise BaselineError("a baseline is a git revision or a folder, exactly one")
        self.rev = rev
        self.src = None if src is None else Path(src).resolve()
        if self.src is not None and not (self.src / "catchctl" / "__init__.py").is_file():
            raise BaselineError(f"{self.src} holds no catchctl/ package")
        self._tree: Path | None = self.src
        self._modules: dict[str, types.ModuleType] = {}

    @property
    def label(self) -> str:
        """The revision, or the folder's name: what the tables call the "before" code."""
        return self.rev if self.rev is not None else self.src.name  # type: ignore[union-attr]

    @property
    def tree(self) -> Path:
        """The folder holding the baseline's ``catchctl/`` (for ``PYTHONPATH``)."""
        if self._tree is None:
            self._tree = _extract(self.rev)  # type: ignore[arg-type]
        return self._tree

    def read(self, path: str) -> str:
        """The text of ``path`` (repository-relative, e.g. ``catchctl/model/plant.py``).

        A revision not extracted yet is read with ``git show`` (5 ms, where extracting the
        tree takes 35 ms: ``bench_plant.py`` times a fresh process that loads the old plant).
        """
        if self._tree is None:
            try:
                return _git("show", f"{self.rev}:{path}").decode("utf-8")
            except BaselineError as exc:
                raise BaselineError(f"cannot read {path} at {self.rev}: {exc}") from None
        try:
            return (self._tree / path).read_text("utf-8")
        except OSError as exc:
            raise BaselineError(f"cannot read {path} of {self.label}: {exc}") from exc

    def _where(self, path: str) -> str:
        """``path``'s file name for tracebacks: in the tree, else ``REV:path``."""
        return f"{self.rev}:{path}" if self._tree is None else str(self._tree / path)

    def module(self, path: str, replace: dict[str, types.ModuleType] | None = None):
        """The file ``path`` of the baseline as a private module on today's catchctl.

        Parameters
        ----------
        path : str
            The file, e.g. ``catchctl/model/plant.py``.
        replace : dict, optional
            Import names to redirect while the old file runs (e.g. an old control module
            that must use the old plant): ``{"catchctl.model.plant": old_plant}``.
        """
        source = self.read(path)
        stem = re.sub(r"\W", "_", self.label)
        name = f"baseline_{stem}_{Path(path).stem}"
        module = types.ModuleType(name)
        module.__file__ = self._where(path)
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

    @contextlib.contextmanager
    def active(self) -> Iterator[None]:
        """While inside, ``catchctl`` is the baseline's (what it imports is kept for the
        next time); this checkout's modules are back afterwards."""
        saved = _take_catchctl()
        sys.modules.update(self._modules)
        sys.path.insert(0, str(self.tree))
        importlib.invalidate_caches()
        try:
            yield
        finally:
            sys.path.remove(str(self.tree))
            self._modules = _take_catchctl()
            sys.modules.update(saved)

    def import_package(self, *names: str) -> dict[str, types.ModuleType]:
        """The baseline's modules ``names`` (``catchctl.model.plant``, ...), imported
        beside this checkout's."""
        with self.active():
            mods = {n: importlib.import_module(n) for n in names}
        for n, m in mods.items():
            where = Path(getattr(m, "__file__", "") or "").resolve()
            if self.tree.resolve() not in where.parents:
                raise BaselineError(f"{n} came from {where}, not from {self.tree}")
        return mods


def _take_catchctl() -> dict[str, types.ModuleType]:
    """Take every catchctl module out of ``sys.modules``; return them."""
    names = [k for k in sys.modules if k == "catchctl" or k.startswith("catchctl.")]
    return {k: sys.modules.pop(k) for k in names}


def _git(*args: str) -> bytes:
    try:
        return subprocess.run(
            ["git", *args], cwd=ROOT, capture_output=True, check=True, timeout=60
        ).stdout
    except (OSError, subprocess.SubprocessError) as exc:
        err = (getattr(exc, "stderr", b"") or b"").decode(errors="replace").strip()
        raise BaselineError(f"git {args[0]} in {ROOT} failed: {err or exc}") from exc


def _extract(rev: str) -> Path:
    """``catchctl/`` of commit ``rev`` in a temporary folder (removed at exit)."""
    try:
        sha = _git("rev-parse", "--verify", f"{rev}^{{commit}}").decode().strip()
    except BaselineError as exc:
        raise BaselineError(f"{rev!r} is not a commit of this checkout ({exc})") from None
    if sha not in _TREES:
        blob = _git("archive", "--format=tar", sha, "catchctl")
        dest = Path(tempfile.mkdtemp(prefix=f"catchctl-{sha[:10]}-"))
        atexit.register(shutil.rmtree, dest, True)
        with tarfile.open(fileobj=io.BytesIO(blob)) as tar:
            tar.extractall(dest, filter="data")
        _TREES[sha] = dest
    return _TREES[sha]


def add_arguments(
    parser: argparse.ArgumentParser,
    default: str | None = BASELINE,
    prefix: str = "baseline",
    aliases: tuple[str, ...] = (),
    what: str = "the 'before' code",
) -> None:
    """The flags of a baseline: ``--{prefix} REV`` (also spelt ``aliases``, a script's
    older name for it), ``--{prefix}-src DIR`` and (with a default revision)
    ``--no-{prefix}``."""
    parser.add_argument(
        f"--{prefix}",
        *aliases,
        dest=prefix.replace("-", "_"),
        metavar="REV",
        default=default,
        help=f"{what}: a git revision" + (f" (default {default})" if default else ""),
    )
    parser.add_argument(
        f"--{prefix}-src",
        metavar="DIR",
        default=None,
        help=f"{what}: a folder holding catchctl/ (instead of a revision)",
    )
    if default is not None:
        parser.add_argument(f"--no-{prefix}", action="store_true", help=f"without {what}")


def from_args(args: argparse.Namespace, prefix: str = "baseline") -> Baseline | None:
    """The :class:`Baseline` the flags of :func:`add_arguments` name, or None."""
    key = prefix.replace("-", "_")
    if getattr(args, f"no_{key}", False):
        return None
    src = getattr(args, f"{key}_src")
    if src is not None:
        return Baseline(src=src)
    rev = getattr(args, key)
    return None if rev is None else Baseline(rev=rev)


def load_module(rev: str, path: str, replace: dict[str, types.ModuleType] | None = None):
    """The module ``path`` (repository-relative) as of commit ``rev``
    (:meth:`Baseline.module`)."""
    return Baseline(rev=rev).module(path, replace)


def baseline_modules(rev: str | Baseline = BASELINE) -> dict[str, types.ModuleType]:
    """The plant and the control modules of a baseline, wired to each other.

    Returns ``{"plant", "field_observer", "planner", "press_controller"}``; the old
    controller runs on the old observer and planner, which run on the old plant.
    """
    base = rev if isinstance(rev, Baseline) else Baseline(rev=rev)
    plant = base.module("catchctl/model/plant.py")
    uses_plant = {"catchctl.model.plant": plant}
    observer = base.module("catchctl/control/field_observer.py", uses_plant)
    planner = base.module("catchctl/control/planner.py", uses_plant)
    controller = base.module(
        "catchctl/control/press_controller.py",
        {"catchctl.control.field_observer": observer, "catchctl.control.planner": planner},
    )
    return {
        "plant": plant,
        "field_observer": observer,
        "planner": planner,
        "press_controller": controller,
    }
