"""The plain-text table and the machine line that the nbt-bench commands print: shared by
the command line (:mod:`baselines.cli`) and the jobs that print their own results
(:mod:`baselines.jobs.run`)."""

from __future__ import annotations

import platform


def table(rows: list[dict], columns: list[tuple[str, str, str]]) -> str:
    """``rows`` as a Markdown-style table of ``columns``, each (key, header, format); a
    missing value is blank, ``None`` is ``-``, numbers are formatted, the rest ``str``."""
    head = [c[1] for c in columns]
    def cell(v, f):
        if v is None:
            return "-"
        return format(v, f) if isinstance(v, (int, float)) else str(v)

    body = [[cell(r.get(k, ""), f) for k, _, f in columns] for r in rows]
    widths = [max(len(h), *(len(b[i]) for b in body)) for i, h in enumerate(head)]

    def line(cells):
        return "| " + " | ".join(c.ljust(w) for c, w in zip(cells, widths, strict=True)) + " |"

    return "\n".join([line(head), "|" + "|".join("-" * (w + 2) for w in widths) + "|",
                      *map(line, body)])


def machine() -> str:
    """The processor, cores, Python and MuJoCo versions, for a result's provenance."""
    import os

    import mujoco
    return (f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
            f"Python {platform.python_version()}, MuJoCo {mujoco.__version__}")
