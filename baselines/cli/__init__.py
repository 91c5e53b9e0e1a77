"""The ``nbt-bench`` command line: :func:`main`, parsing and dispatch only.

Subcommands: ``compare`` (every agent on every task: the main job), ``run`` (one agent,
one task, N episodes, metrics; ``--video``), ``train`` (an SB3 comparator), ``figures``
(the papers' results), ``bench touch|scenes|envs|decide`` (speed), ``diagnose
tactile|truth`` (does the measurement model keep the truth). Bad arguments exit
non-zero with a one-line message.

The parser is :mod:`.parser` (its shared types and options :mod:`.options`), the handlers
:mod:`.commands` (their tables :mod:`.columns`, their reports :mod:`.report`); the jobs
they run are :mod:`baselines.jobs`.
"""

from __future__ import annotations

import os
import sys

from baselines.cli.commands import (
    cmd_bench,
    cmd_cache,
    cmd_compare,
    cmd_diagnose,
    cmd_evaluate,
    cmd_figures,
    cmd_run,
    cmd_sweep,
    cmd_train,
)
from baselines.cli.options import MAX_COUNT, MAX_SEED
from baselines.cli.parser import build_parser
from baselines.jobs.run import MotionVideo

__all__ = ["MAX_COUNT", "MAX_SEED", "MotionVideo", "build_parser", "cmd_bench", "cmd_cache",
           "cmd_compare", "cmd_diagnose", "cmd_evaluate", "cmd_figures", "cmd_run",
           "cmd_sweep", "cmd_train", "main"]


def main(argv: list[str] | None = None) -> int:
    """Run ``nbt-bench`` with ``argv`` (default: the command line's); returns the exit
    code: 0, 2 for bad arguments, 1 for a file error, 130 / 143 when interrupted."""
    os.environ.setdefault("MUJOCO_GL", "egl")       # headless rendering (before mujoco loads)
    args = build_parser().parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    previous = _on_sigterm()
    try:
        return args.func(args)
    except _Terminated:
        _abort_unfinished()
        print("nbt-bench: terminated (no results written)", file=sys.stderr)
        return 143
    except ValueError as err:
        print(f"nbt-bench: error: {err}", file=sys.stderr)
        return 2
    except OSError as err:
        print(f"nbt-bench: error: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        _abort_unfinished()
        print("nbt-bench: interrupted (no results written)", file=sys.stderr)
        return 130
    finally:
        if previous is not None:
            import signal
            signal.signal(signal.SIGTERM, previous)


def _abort_unfinished() -> None:
    from baselines.io import abort_unfinished
    abort_unfinished()


class _Terminated(BaseException):
    """SIGTERM (what ``timeout``, ``kill`` and schedulers send), raised where the command
    is, so it unwinds as Ctrl-C does: staged outputs removed, pool workers stopped."""


def _on_sigterm():
    # In the main thread only (signal handlers can be set nowhere else); returns the
    # handler it replaced, or None.
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return None

    def raise_terminated(signum, frame):
        raise _Terminated()

    return signal.signal(signal.SIGTERM, raise_terminated)
