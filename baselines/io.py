"""Small output helpers shared by the nbt-bench commands: results written whole or not at
all (:class:`StagedOutput`), CSV tables, saved figures, moving means of learning curves."""

from __future__ import annotations

import contextlib
import csv
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np


def write_csv(path: str | Path, rows: list[dict], fieldnames=None) -> None:
    """Write ``rows`` (dicts) as a CSV with a header: ``fieldnames`` or the first row's keys."""
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(fieldnames if fieldnames is not None else rows[0]))
        w.writeheader()
        w.writerows(rows)


def save_figure(fig, path: str | Path, dpi: int = 200, pdf: bool = False) -> None:
    """Lay out, save (PNG at ``dpi``; ``pdf``: a PDF beside it) and close a figure."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    if pdf:
        fig.savefig(Path(path).with_suffix(".pdf"))
    plt.close(fig)


def moving_mean(t: np.ndarray, v: np.ndarray, parts: int) -> tuple[np.ndarray, np.ndarray]:
    """The moving mean of ``v`` over 1/``parts`` of its length, with the matching ``t``."""
    n = max(1, len(v) // parts)
    return t[n - 1:], np.convolve(v, np.ones(n) / n, mode="valid")


def _under_a_file(path: Path, what: str) -> None:
    for p in path.absolute().parents:
        if p.exists():
            if not p.is_dir():
                raise ValueError(f"{what} {str(path)!r} lies under {str(p)!r}, a file")
            return


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:
        return True
    return True


_UNFINISHED: set = set()
"""The staged outputs of this process neither committed nor aborted yet."""


def abort_unfinished() -> None:
    """Abort every staged output of this process still unfinished (an interrupted command:
    whatever point the signal reached, nothing it staged stays behind)."""
    for staged in list(_UNFINISHED):
        staged.abort()


class StagedOutput:
    """A command's output folder, written whole or not at all.

    Created before any work starts, so a path that cannot be written fails at once (an
    existing file, a path under a file, a read-only place: ``ValueError`` naming it). The
    command writes into :attr:`path`, a fresh hidden sibling of ``target``;
    :meth:`commit` moves it into place (the previous run's folder, if any, is replaced),
    and :meth:`abort` (or an exception inside ``with``) removes it, leaving ``target`` as
    it was. Leftovers of a killed run are removed by the next one.
    """

    def __init__(self, target: str | Path, what: str = "--out"):
        self.target = Path(target)
        if self.target.exists() and not self.target.is_dir():
            raise ValueError(f"{what} {str(self.target)!r} exists and is not a folder")
        _under_a_file(self.target, what)
        parent = self.target.absolute().parent
        self._prefix = f".{self.target.name}.nbt-"
        self._made = [p for p in (parent, *parent.parents) if not p.exists()]
        try:
            parent.mkdir(parents=True, exist_ok=True)
            self._clean(parent)
            with _signals_held():       # made and known together, or not at all
                self.path = Path(tempfile.mkdtemp(dir=parent,
                                                  prefix=f"{self._prefix}{os.getpid()}-"))
                _UNFINISHED.add(self)
            # mkdtemp makes it private (0700): the folder a user gets follows the umask.
            os.chmod(self.path, 0o777 & ~_umask())
        except OSError as err:
            raise ValueError(f"{what} {str(self.target)!r} cannot be written: "
                             f"{err.strerror or err}") from None

    def _clean(self, parent: Path) -> None:
        for p in sorted(parent.glob(f"{self._prefix}*")):
            pid = p.name[len(self._prefix):].split("-", 1)[0]
            if pid.isdigit() and not _alive(int(pid)):
                if p.name.endswith("-old") and not self.target.exists():
                    # Killed between moving the previous results aside and the new ones
                    # in: the previous ones go back.
                    with contextlib.suppress(OSError):
                        os.rename(p, self.target)
                        continue
                shutil.rmtree(p, ignore_errors=True)

    def commit(self) -> Path:
        """Move the finished output into place; returns the target. Ctrl-C and SIGTERM
        wait until the moves and the removal of the previous results are done (a SIGKILL
        between the moves is undone by the next run: the previous results go back)."""
        old = None
        with _signals_held():
            if self.target.exists():
                old = self.path.with_name(self.path.name + "-old")
                os.rename(self.target, old)
            os.rename(self.path, self.target)
            _UNFINISHED.discard(self)
            if old is not None:
                shutil.rmtree(old, ignore_errors=True)
        return self.target

    def abort(self) -> None:
        """Remove the unfinished output, and the folders made for it if they stay empty."""
        _UNFINISHED.discard(self)
        shutil.rmtree(self.path, ignore_errors=True)
        for p in self._made:
            with contextlib.suppress(OSError):
                p.rmdir()

    def __enter__(self) -> Path:
        return self.path

    def __exit__(self, kind, value, tb) -> None:
        if kind is None:
            self.commit()
        else:
            self.abort()


@contextlib.contextmanager
def _signals_held():
    """SIGINT and SIGTERM wait (their handlers run on leaving) in the main thread: Python
    runs signal handlers there whichever thread the signal reached, so they are deferred
    at Python's level, not masked."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending: list[int] = []
    sigs = (signal.SIGINT, signal.SIGTERM)
    before = {s: signal.signal(s, lambda signum, _frame: pending.append(signum)) for s in sigs}
    try:
        yield
    finally:
        for s, handler in before.items():
            signal.signal(s, handler)
        for signum in dict.fromkeys(pending):
            handler = before[signum]
            if callable(handler):
                handler(signum, None)
            elif handler == signal.SIG_DFL:
                os.kill(os.getpid(), signum)


def _umask() -> int:
    mask = os.umask(0o22)
    os.umask(mask)
    return mask


def write_file_atomically(path: str | Path, text: str, what: str = "--json") -> None:
    """Write ``text`` to ``path`` through a temporary file renamed into place."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{what} {str(path)!r} is a folder")
    try:
        path.absolute().parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.absolute().parent, prefix=f".{path.name}.")
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.chmod(tmp, 0o666 & ~_umask())          # mkstemp's 0600, as a plain file gets
        os.replace(tmp, path)
    except OSError as err:
        with contextlib.suppress(NameError, OSError):
            os.unlink(tmp)
        raise ValueError(f"{what} {str(path)!r} cannot be written: {err.strerror or err}") \
            from None


def check_writable_file(path: str | Path, what: str = "--json") -> None:
    """A ``ValueError`` now, before any work, if ``path`` could not be written later."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{what} {str(path)!r} is a folder")
    _under_a_file(path, what)
    parent = path.absolute().parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=parent, prefix=f".{path.name}.")
        os.close(fd)
        os.unlink(tmp)
    except OSError as err:
        raise ValueError(f"{what} {str(path)!r} cannot be written: {err.strerror or err}") \
            from None
