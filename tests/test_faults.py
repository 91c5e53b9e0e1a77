"""Kill faults: a process SIGKILLed at a random point while it writes the cache or a
command's results never leaves a file that a later run accepts half-written."""

import csv
import json
import multiprocessing
import os
import signal
import subprocess
import sys
import time
import warnings

import numpy as np
import pytest

import nbt_envs  # noqa: F401  (registers the tasks)
from nbt_envs.envs import task
from nbt_envs.model import _cache, precompute

TRIALS = 20
CTX = multiprocessing.get_context("fork")     # the children start warm, in milliseconds


def _kill_at_random(target, args, rng, ready, window: float):
    """Start ``target(*args)`` in a child, wait until it is busy, SIGKILL it after a random
    delay in [0, window) s."""
    child = CTX.Process(target=target, args=args, daemon=True)
    child.start()
    assert ready.wait(60), "the child never started writing"
    time.sleep(float(rng.uniform(0.0, window)))
    os.kill(child.pid, signal.SIGKILL)
    child.join(10)
    assert child.exitcode == -signal.SIGKILL
    ready.clear()


def _store_forever(key, spec, cands, travel, extent, reading, ready):
    ready.set()
    while True:
        _cache.store(key, spec, cands, travel, extent, reading)


@pytest.mark.tried("faults", "SIGKILL while writing the precompute cache")
def test_killed_cache_writers_never_leave_a_file_that_is_accepted(tmp_path, monkeypatch,
                                                                   tally):
    monkeypatch.setenv("NBT_ENVS_CACHE", "off")
    spec = task.get("door_handle")
    precompute.clear_tables()
    ref = precompute.tables_for(spec, 0.01, "paper")
    precompute.clear_tables()
    monkeypatch.setenv("NBT_ENVS_CACHE", str(tmp_path))
    key = (spec.name, 0.01, "paper")
    rng = np.random.default_rng(0)
    ready = CTX.Event()
    for _ in range(TRIALS):
        tally()
        _kill_at_random(_store_forever, (key, spec, ref.candidates, ref.travel, ref.extent, ref.reading, ready), rng,
                        ready, 0.05)
        # The next run: whatever the kill left, it reads a whole file or recomputes.
        precompute.clear_tables()
        with warnings.catch_warnings():
            warnings.simplefilter("error")        # never a half-written file to warn about
            got = precompute.tables_for(spec, 0.01, "paper")
        np.testing.assert_array_equal(got.travel, ref.travel)
        assert [c.name for c in got.candidates] == [c.name for c in ref.candidates]
    assert len(list(tmp_path.glob("*.npz"))) == 1


_RUN_FOREVER = """
import contextlib, io, sys
from baselines.cli import main
seed = 0
while True:
    with contextlib.redirect_stdout(io.StringIO()):
        main(["run", "--env", "DoorHandle-v0", "--agent", "random", "--episodes", "2",
              "--action-set", "paper", "--max-touches", "2", "--seed", str(seed),
              "--out", sys.argv[1]])
    print("ran", flush=True)
    seed += 1
"""


def _one_whole_run(out):
    """The folder holds exactly the files of one run, and they agree with each other."""
    assert sorted(p.name for p in out.iterdir()) == ["episodes.csv", "summary.json"]
    seed = json.loads((out / "summary.json").read_text())["seed"]
    rows = list(csv.DictReader(open(out / "episodes.csv")))
    assert [int(r["seed"]) for r in rows] == [seed, seed + 1]
    return seed


@pytest.mark.slow                  # 20 processes started and killed: about a minute
@pytest.mark.tried("faults", "SIGKILL while `nbt-bench run` writes its results")
def test_killed_commands_leave_their_results_whole_or_absent(tmp_path, tally):
    # Real processes (a forked child would share tqdm's lock and could die holding it).
    out = tmp_path / "results"
    rng = np.random.default_rng(1)
    from baselines.cli import main
    for _ in range(TRIALS):
        tally()
        child = subprocess.Popen([sys.executable, "-c", _RUN_FOREVER, str(out)],
                                 stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        assert child.stdout.readline().strip() == "ran"      # warm: it writes in a loop now
        time.sleep(float(rng.uniform(0.0, 0.3)))
        child.send_signal(signal.SIGKILL)
        child.wait(10)
        child.stdout.close()
        if out.exists():
            _one_whole_run(out)                   # whole ...
        # ... or absent; and the next run leaves exactly one run.
        assert main(["run", "--env", "DoorHandle-v0", "--agent", "random", "--episodes", "2",
                     "--action-set", "paper", "--max-touches", "2", "--seed", "1000",
                     "--out", str(out)]) == 0
        assert _one_whole_run(out) == 1000
        assert sorted(p.name for p in tmp_path.iterdir()) == ["results"]


@pytest.mark.tried("faults", "a command failing inside its output folder")
def test_a_staged_output_that_fails_leaves_the_old_one(tmp_path, tally):
    from baselines.io import StagedOutput
    out = tmp_path / "r"
    with StagedOutput(out) as d:
        (d / "a.txt").write_text("old")
    for _ in range(3):
        tally()
        with pytest.raises(RuntimeError), StagedOutput(out) as d:
            (d / "a.txt").write_text("new")
            raise RuntimeError("the command failed")
    assert (out / "a.txt").read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]


@pytest.mark.tried("faults", "SIGTERM while `nbt-bench run` writes its results")
def test_terminated_commands_leave_their_results_whole_or_absent_and_nothing_else(tmp_path,
                                                                                   tally):
    # SIGTERM (timeout, kill, schedulers) unwinds like Ctrl-C: the command returns 143 and
    # its staged folder is gone at once (a SIGKILLed one is cleaned by the next run).
    import threading

    from baselines.cli import main
    out = tmp_path / "results"
    rng = np.random.default_rng(2)
    between, hit = [], []
    previous = signal.signal(signal.SIGTERM, lambda *_: between.append(1))
    argv = ["run", "--env", "DoorHandle-v0", "--agent", "random", "--episodes", "2",
            "--action-set", "paper", "--max-touches", "2", "--out", str(out)]
    try:
        assert main([*argv, "--seed", "7"]) == 0        # warm, and a previous run to keep
        for _ in range(TRIALS):
            tally()
            timer = threading.Timer(float(rng.uniform(0.0, 0.4)), os.kill,
                                    (os.getpid(), signal.SIGTERM))
            timer.start()
            codes = []
            while not codes or (codes[-1] == 0 and timer.is_alive()):
                codes.append(main([*argv, "--seed", str(100 + len(codes))]))
            timer.join()
            assert set(codes) <= {0, 143}
            hit.append(codes[-1] == 143)
            _one_whole_run(out)                            # the last whole run's files
            assert sorted(p.name for p in tmp_path.iterdir()) == ["results"]
        assert sum(hit) >= TRIALS // 2, hit         # most signals landed inside a run
    finally:
        signal.signal(signal.SIGTERM, previous)


@pytest.mark.tried("faults", "SIGKILL between moving the previous results aside and the new in")
def test_results_moved_aside_by_a_killed_run_come_back(tmp_path):
    from baselines.io import StagedOutput
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()
    aside = tmp_path / f".results.nbt-{dead}-abcd1234-old"
    aside.mkdir()
    (aside / "summary.json").write_text("{}")
    staged = StagedOutput(tmp_path / "results")     # the next run finds them
    assert (tmp_path / "results" / "summary.json").read_text() == "{}"
    staged.abort()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results"]
