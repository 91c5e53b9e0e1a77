"""Results that regenerate: a command's tables written as a Markdown *record* (the
command line, the commit, the machine and the versions, then the tables), committed
under ``docs/results/``, and held verbatim in the README and the documentation's pages
(``docs/*.md``) between markers::

    <!-- record: docs/results/compare.md -->
    ...the file's content...
    <!-- /record -->

The path in the marker is relative to the repository root, in every file.
``nbt-bench compare --record docs/results/compare.md`` writes one;
``python -m baselines.record README.md docs/*.md`` copies every record into its blocks
in the files it is given (with no arguments: :func:`documents`), and the tests check
that every block equals its file and that every record is in some block
(``tests/test_records.py``).
"""

from __future__ import annotations

import platform
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BLOCK = re.compile(r"(<!-- record: (?P<path>[^ ]+) -->\n)(?P<body>.*?)(<!-- /record -->)", re.S)
"""A record's block in a Markdown file."""
PROVENANCE = "Provenance:"
"""The first word of a record's line that names the commit (the one line a rerun at a
later commit changes)."""


CODE = ("nbt_envs", "baselines", "pyproject.toml")
"""The paths whose content the numbers depend on (the docs and the tests do not)."""


def commit() -> str:
    """The short commit of the checkout this code runs from, ``+dirty`` when a tracked
    file of :data:`CODE` differs from it, or ``unknown`` outside a git checkout."""
    def git(*args):
        return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True,
                              timeout=30)
    try:
        head = git("rev-parse", "--short=12", "HEAD")
        if head.returncode != 0:
            return "unknown"
        dirty = git("status", "--porcelain", "--untracked-files=no", "--", *CODE).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return head.stdout.strip() + ("+dirty" if dirty else "")


def versions() -> str:
    """The versions the numbers depend on, one line."""
    import importlib.metadata as md

    names = ("nbt-envs", "mujoco", "gymnasium", "numpy", "numba", "stable-baselines3",
             "sb3-contrib", "torch", "rliable")
    parts = []
    for name in names:
        try:
            parts.append(f"{name} {md.version(name)}")
        except md.PackageNotFoundError:
            continue
    return ", ".join(parts)


def machine() -> str:
    import os
    return (f"{platform.machine()}, {os.cpu_count()} cores, Python "
            f"{platform.python_version()}, {platform.system()}")


def markdown(head: list[str], rows: list[list]) -> str:
    """A compact Markdown table: the header, ``|---|`` rules, one line per row (each cell
    as ``str``)."""
    return "\n".join(["| " + " | ".join(head) + " |", "|" + "---|" * len(head),
                      *("| " + " | ".join(str(c) for c in r) + " |" for r in rows)])


def render(command: str, tables: list[tuple[str, str]]) -> str:
    """A record: ``command`` (as a user types it), provenance, versions, then each
    ``(caption, markdown table)``."""
    lines = [f"Command: `{command}`", "",
             f"{PROVENANCE} commit {commit()}; machine {machine()}", "",
             f"Versions: {versions()}", ""]
    for caption, table in tables:
        if caption:
            lines += [caption, ""]
        lines += [table.rstrip("\n"), ""]
    return "\n".join(lines)


def write(path: str | Path, command: str, tables: list[tuple[str, str]]) -> Path:
    """Write the record of ``command``'s ``tables`` to ``path``."""
    path = Path(path)
    if path.suffix != ".md":
        raise ValueError(f"a record is a Markdown file (.md), got {str(path)!r}")
    from baselines.io import write_file_atomically

    write_file_atomically(path, render(command, tables), "--record")   # whole or not at all
    return path


def blocks(text: str) -> list[tuple[str, str]]:
    """The ``(path, body)`` of every record block in a Markdown text."""
    return [(m["path"], m["body"]) for m in BLOCK.finditer(text)]


def sync(markdown: str | Path, root: str | Path = ROOT) -> list[str]:
    """Replace every record block's body in ``markdown`` with its file (relative to
    ``root``); returns the paths copied."""
    markdown, root = Path(markdown), Path(root)
    text = markdown.read_text()
    done = []

    def fill(m):
        file = root / m["path"]
        if not file.is_file():
            raise ValueError(f"{markdown.name} names the record {m['path']!r}, which does "
                             "not exist")
        done.append(m["path"])
        return m.group(1) + file.read_text() + m.group(4)

    markdown.write_text(BLOCK.sub(fill, text))
    return done


def documents(root: str | Path = ROOT) -> list[Path]:
    """The Markdown files that hold record blocks: the README and the documentation's
    pages (``docs/*.md``; the records themselves, ``docs/results/``, are not among
    them)."""
    root = Path(root)
    return [root / "README.md", *sorted((root / "docs").glob("*.md"))]


def sync_all(markdowns, root: str | Path = ROOT) -> dict[str, list[str]]:
    """:func:`sync` each of ``markdowns``; returns the paths copied, per file."""
    return {str(m): sync(m, root) for m in markdowns}


def without_provenance(text: str) -> str:
    """A record with its provenance line (commit and machine) left out."""
    return "\n".join(line for line in text.split("\n") if not line.startswith(PROVENANCE))


if __name__ == "__main__":
    for target, paths in sync_all(sys.argv[1:] or documents()).items():
        for p in paths:
            print(f"{target}: {p}")
