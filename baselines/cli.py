"""The ``nbt-bench`` command line.

Subcommands so far: ``bench touch``, ``bench scenes`` and ``bench envs`` (speed). Bad arguments
exit non-zero with a one-line message.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
from pathlib import Path


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, no usage dump
        self.exit(2, f"nbt-bench: error: {message}\n")


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}")
    return value


def _table(rows: list[dict], columns: list[tuple[str, str, str]]) -> str:
    head = [c[1] for c in columns]
    body = [[format(r.get(k, ""), f) if isinstance(r.get(k), (int, float)) else str(r.get(k, ""))
             for k, _, f in columns] for r in rows]
    widths = [max(len(h), *(len(b[i]) for b in body)) for i, h in enumerate(head)]

    def line(cells):
        return "| " + " | ".join(c.ljust(w) for c, w in zip(cells, widths, strict=True)) + " |"

    return "\n".join([line(head), "|" + "|".join("-" * (w + 2) for w in widths) + "|",
                      *map(line, body)])


def _machine() -> str:
    import os

    import mujoco
    return (f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
            f"Python {platform.python_version()}, MuJoCo {mujoco.__version__}")


def _progress(total: int, desc: str):
    from tqdm import tqdm

    bar = tqdm(total=total, desc=desc, unit="touch", leave=False)
    return bar, bar.update


def cmd_bench(args) -> int:
    from baselines import bench

    if args.what == "touch":
        bar, tick = _progress(args.touches * 4, "touches")
        rows = bench.bench_touch(args.touches, args.seed, progress=tick)
        bar.close()
        cols = [("scene", "scene", ""), ("touches_per_s", "touches/s", ".0f"),
                ("ms_per_touch", "ms/touch", ".2f"), ("steps_per_touch", "mj_steps/touch", ".0f"),
                ("us_per_mj_step", "us/mj_step", ".1f"),
                ("ratio_to_mj_step", "touch/raw mj_step", ".2f"), ("warnings", "warnings", "d")]
    elif args.what == "envs":
        bar, tick = _progress(args.touches * 3, "steps")
        rows = bench.bench_envs(args.touches, args.seed, progress=tick)
        bar.close()
        cols = [("env", "env", ""), ("cells", "cells", "d"), ("candidates", "K", "d"),
                ("precompute_s", "precompute cold (s)", ".2f"),
                ("from_disk_s", "from disk cache (s)", ".2f"),
                ("step_ms", "step median (ms)", ".1f"),
                ("update_ms", "belief update median (ms)", ".1f")]
    else:
        rows = bench.bench_scenes()
        cols = [("composer", "composition", ""), ("ms_per_variant", "ms", ".1f")]
    print(_table(rows, cols))
    print(f"machine: {_machine()}")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps({"machine": _machine(), "rows": rows}, indent=2))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="nbt-bench", description="nbt-envs benchmark tools")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    b = sub.add_parser("bench", help="speed benchmarks")
    b.add_argument("what", choices=["touch", "scenes", "envs"],
                   help="touch: touches/s and overhead over raw mj_step; scenes: build times; "
                        "envs: env.step, belief update and precompute times per task")
    b.add_argument("--touches", type=_positive_int, default=300,
                   help="touches per scene (touch) or steps per task (envs, try 60)")
    b.add_argument("--seed", type=int, default=0)
    b.add_argument("--json", help="also write the table as JSON to this path")
    b.set_defaults(func=cmd_bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except ValueError as err:
        print(f"nbt-bench: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
