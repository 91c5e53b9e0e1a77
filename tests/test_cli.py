"""The nbt-bench command line: benchmarks run and print tables; bad input exits cleanly."""

import json
import subprocess
import sys

import pytest

from baselines.cli import main


def test_bench_touch_prints_a_table_and_writes_json(tmp_path, capsys):
    out = tmp_path / "touch.json"
    assert main(["bench", "touch", "--touches", "3", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "touch/raw mj_step" in text and "door_handle" in text and "machine:" in text
    rows = json.loads(out.read_text())["rows"]
    assert [r["scene"] for r in rows] == ["door_handle", "screwdriver", "mug", "cup"]
    for r in rows:
        assert r["touches_per_s"] > 0 and r["ratio_to_mj_step"] > 0 and r["warnings"] == 0


@pytest.mark.parametrize("argv, needle", [
    (["bench", "kettle"], "invalid choice: 'kettle'"),
    (["bench", "touch", "--touches", "-3"], "must be a positive integer, got '-3'"),
    (["fly"], "invalid choice: 'fly'"),
])
def test_bad_arguments_exit_nonzero_with_one_line(argv, needle):
    proc = subprocess.run([sys.executable, "-m", "baselines.cli", *argv], capture_output=True,
                          text=True)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr
