"""How the ``nbt-bench`` commands show what they did: progress bars, a benchmark's report
(its tables, the machine, ``--json`` and the ``--record`` Markdown record) and the check of
``--record`` before a command starts. The tables themselves: :mod:`baselines.tables`."""

from __future__ import annotations

import json

from baselines.io import check_writable_file, write_file_atomically
from baselines.tables import machine, table


def progress(total: int, desc: str, unit: str = "touch"):
    """A progress bar of ``total`` ``unit``s and its ``update``, the jobs' ``progress``."""
    from tqdm import tqdm

    bar = tqdm(total=total, desc=desc, unit=unit, leave=False)
    return bar, bar.update


def write_record(args, tables: list[tuple[str, str]]) -> None:
    """Write ``tables`` as the Markdown record ``args.record``, headed by the command."""
    from baselines import record
    path = record.write(args.record, "nbt-bench " + " ".join(args.argv), tables)
    print(f"wrote the record {path}")


def report(rows: list[dict], cols, json_path: str | None, args=None, extra=()) -> int:
    """Print a benchmark's table (and the ``extra`` (title, text) tables after it) and the
    machine; also write them as JSON, and as a Markdown record (``--record``), if asked."""
    text = table(rows, cols)
    print(text)
    for title, t in extra:
        print(f"\n{title}\n\n{t}")
    print(f"machine: {machine()}")
    if json_path:
        write_file_atomically(json_path, json.dumps({"machine": machine(), "rows": rows},
                                                    indent=2))
    if args is not None and getattr(args, "record", None):
        write_record(args, [("", text), *extra])
    return 0


def check_record(args) -> None:
    """Refuse a ``--record`` that is not a writable ``.md`` file, before the work starts."""
    if getattr(args, "record", None) is not None:
        if not args.record.endswith(".md"):
            raise ValueError(f"--record must name a Markdown file (.md), got {args.record!r}")
        check_writable_file(args.record, "--record")
