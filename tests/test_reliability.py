"""Hostile and careless use: one regression test per problem found from outside, a
property-based test of every keyword and reset option, and kill faults while writing."""

import base64
import csv
import json
import os
import pickle
import subprocess
import sys
import threading
import warnings
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import nbt_envs
from nbt_envs.envs import task
from nbt_envs.model import _cache, precompute

DOOR = "nbt_envs/DoorHandle-v0"
ROOT = Path(__file__).resolve().parent.parent


class _Marker:
    """A pickle that, when loaded, creates a file: the shape of an attack."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (os.system, (f"touch {self.path}",))


def _evil_zip(tmp_path, marker) -> Path:
    from baselines.jobs.compare import model_path
    src = zipfile.ZipFile(model_path("ppo", DOOR))
    out = tmp_path / "evil.zip"
    payload = base64.b64encode(pickle.dumps(_Marker(marker))).decode()
    with zipfile.ZipFile(out, "w") as z:
        for name in src.namelist():
            data = src.read(name)
            if name == "data":
                d = json.loads(data)
                d["observation_space"] = {":type:": "x", ":serialized:": payload}
                data = json.dumps(d).encode()
            z.writestr(name, data)
    return out


def _evil_weights_zip(tmp_path, marker) -> Path:
    from baselines.jobs.compare import model_path
    src = zipfile.ZipFile(model_path("ppo", DOOR))
    out = tmp_path / "evil_weights.zip"
    with zipfile.ZipFile(out, "w") as z:
        for name in src.namelist():
            data = pickle.dumps(_Marker(marker)) if name == "policy.pth" else src.read(name)
            z.writestr(name, data)
    return out


# --- 1. model files cannot run code ----------------------------------------------------

@pytest.mark.tried("inputs", "crafted model files: code pickled in the data or the weights "
                              "(loaded by the API and the command line)")
def test_a_crafted_model_file_runs_no_code(tmp_path, tally):
    pytest.importorskip("sb3_contrib")
    from baselines.agents.learned import RLAgent
    tally(3)                    # three loads: the data, the weights, the command line
    marker = tmp_path / "pwned"
    env = gym.make(DOOR)
    agent = RLAgent(env, "ppo", _evil_zip(tmp_path, marker))   # its data is never unpickled
    assert isinstance(agent.act(env.reset(seed=0)[0]), int)
    with pytest.raises(ValueError, match="not plain tensors"):
        RLAgent(env, "ppo", _evil_weights_zip(tmp_path, marker))
    proc = subprocess.run([sys.executable, "-m", "baselines.cli", "run", "--env", DOOR,
                           "--agent", "ppo", "--episodes", "1", "--model",
                           str(_evil_weights_zip(tmp_path, marker)), "--out",
                           str(tmp_path / "r")], capture_output=True, text=True)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert not marker.exists()
    assert not (tmp_path / "r").exists()


def test_the_safe_loader_gives_the_same_policy_as_sb3s_loader():
    pytest.importorskip("sb3_contrib")
    from baselines.agents.learned import ALGOS, RLAgent
    from baselines.jobs.compare import model_path
    from nbt_envs.envs.metrics import run_episode
    env = gym.make("nbt_envs/MugCup-v0", max_touches=5)
    for algo in ALGOS:
        path = model_path(algo, "nbt_envs/MugCup-v0")
        safe, trusted = RLAgent(env, algo, path), RLAgent(env, algo, path, trusted=True)
        for seed in range(2):
            a, b = run_episode(env, safe, seed), run_episode(env, trusted, seed)
            assert (a.touches, a.error_mm, a.entropy_bits) == (b.touches, b.error_mm,
                                                               b.entropy_bits)


# --- 2, 3, 9. a cache that heals --------------------------------------------------------

def _python(code: str, timeout: float, **env) -> subprocess.CompletedProcess:
    """Run ``code`` in a fresh interpreter with ``env`` added; it must exit 0."""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=timeout, env={**os.environ, **env})
    assert proc.returncode == 0, proc.stderr[-2000:]
    return proc


def _cache_file(tmp_path, spec, spacing, action_set):
    key = (spec.name, float(spacing), action_set)
    return tmp_path / f"{spec.name}-{_cache.fingerprint(key, spec)}.npz"


@pytest.fixture
def fresh_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("NBT_ENVS_CACHE", str(tmp_path))
    monkeypatch.setattr(precompute, "_TABLES", {})
    return tmp_path


def _reference(spec, spacing, action_set, monkeypatch):
    monkeypatch.setenv("NBT_ENVS_CACHE", "off")
    precompute.clear_tables()
    ref = precompute.tables_for(spec, spacing, action_set)
    precompute.clear_tables()
    return ref


def _same_tables(a, b):
    np.testing.assert_array_equal(a.travel, b.travel)
    np.testing.assert_array_equal(a.extent, b.extent)
    assert [c.name for c in a.candidates] == [c.name for c in b.candidates]
    for x, y in zip(a.candidates, b.candidates, strict=True):
        np.testing.assert_array_equal(x.positions, y.positions)


def _corruptions(good: bytes, z):
    """Broken files of every kind: empty, truncated, bit-flipped, and well-formed ones
    whose contents do not fit the configuration."""
    flipped = bytearray(good)
    flipped[len(good) // 2] ^= 0xFF
    yield "empty", b""
    yield "truncated", good[: len(good) // 3]
    yield "bit-flipped", bytes(flipped)
    arrays = dict(z)
    import io
    for name, change in (
            ("travel's last dim", lambda a: a.update(travel=a["travel"][..., :-5])),
            ("another extent", lambda a: a.update(extent=a["extent"] + 1)),
            ("no extent", lambda a: a.pop("extent")),
            ("float travel", lambda a: a.update(travel=a["travel"].astype(np.float64))),
            ("travel out of range", lambda a: a.update(travel=a["travel"] * 0 + 30000)),
            ("positions 10 m off", lambda a: a.update(positions=a["positions"] + 10.0)),
            ("another fingerprint", lambda a: a.update(fingerprint=np.array("0" * 32))),
            ("no fingerprint", lambda a: a.pop("fingerprint"))):
        bad = {k: v.copy() for k, v in arrays.items()}
        change(bad)
        buf = io.BytesIO()
        np.savez(buf, **bad)
        yield name, buf.getvalue()


@pytest.mark.tried("inputs", "broken cache files: empty, truncated, bit-flipped, and 8 kinds "
                              "of well-formed files that do not fit")
def test_a_broken_cache_file_is_a_miss_that_heals(fresh_cache, monkeypatch, tally):
    spec = task.get("door_handle")
    ref = _reference(spec, 0.01, "paper", monkeypatch)
    monkeypatch.setenv("NBT_ENVS_CACHE", str(fresh_cache))
    precompute.tables_for(spec, 0.01, "paper")
    path = _cache_file(fresh_cache, spec, 0.01, "paper")
    good = path.read_bytes()
    with np.load(path) as z:
        cases = list(_corruptions(good, z))
    assert len(cases) == 11
    for name, data in cases:
        tally()
        path.write_bytes(data)
        precompute.clear_tables()
        with pytest.warns(UserWarning, match=str(path.name)):
            got = precompute.tables_for(spec, 0.01, "paper")
        _same_tables(got, ref)
        assert path.read_bytes() != data, name          # replaced by a good file
        precompute.clear_tables()
        with warnings.catch_warnings():
            warnings.simplefilter("error")                # healed: read back silently
            _same_tables(precompute.tables_for(spec, 0.01, "paper"), ref)


@pytest.mark.tried("inputs", "a FIFO at the cache path")
def test_a_fifo_at_the_cache_path_never_blocks(fresh_cache, monkeypatch):
    # In a subprocess with a timeout: a reader that opened the FIFO would hang forever.
    spec = task.get("door_handle")
    path = _cache_file(fresh_cache, spec, 0.01, "paper")
    os.mkfifo(path)
    code = ("import warnings, nbt_envs\nfrom nbt_envs import precompute, task\n"
            "with warnings.catch_warnings(record=True) as w:\n"
            "    warnings.simplefilter('always')\n"
            "    t = precompute.tables_for(task.get('door_handle'), 0.01, 'paper')\n"
            "print(len(t.candidates), any('not a regular file' in str(x.message) for x in w))")
    proc = _python(code, timeout=120, NBT_ENVS_CACHE=str(fresh_cache))
    assert proc.stdout.split() == ["3", "True"]
    assert path.is_file()                                 # the FIFO was replaced


@pytest.mark.tried("inputs", "4 threads writing the same cache file at once")
def test_threads_writing_the_cache_at_once_never_collide(fresh_cache, monkeypatch):
    spec = task.get("door_handle")
    ref = _reference(spec, 0.01, "paper", monkeypatch)
    monkeypatch.setenv("NBT_ENVS_CACHE", str(fresh_cache))
    key = (spec.name, 0.01, "paper")
    errors = []

    def write():
        try:
            for _ in range(5):
                _cache.store(key, spec, ref.candidates, ref.travel, ref.extent, ref.reading)
        except Exception as err:        # any failure is the bug this test looks for
            errors.append(err)

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        threads = [threading.Thread(target=write) for _ in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    assert not errors
    assert not list(fresh_cache.glob("*.tmp"))
    _cands, travel, extent, _reading = _cache.load(key, spec)
    np.testing.assert_array_equal(travel, ref.travel)
    np.testing.assert_array_equal(extent, ref.extent)


@pytest.mark.tried("inputs", "a cache over its size cap")
def test_the_cache_is_pruned_to_its_size_cap(fresh_cache, monkeypatch):
    spec = task.get("door_handle")
    ref = _reference(spec, 0.01, "paper", monkeypatch)
    monkeypatch.setenv("NBT_ENVS_CACHE", str(fresh_cache))
    size = None
    for i in range(4):
        key = (spec.name, 0.01 + i * 1e-4, "paper")
        _cache.store(key, spec, ref.candidates, ref.travel, ref.extent, ref.reading)
        size = size or next(fresh_cache.glob("*.npz")).stat().st_size
        os.utime(_cache_file(fresh_cache, spec, 0.01 + i * 1e-4, "paper"), (i, i))
    assert len(list(fresh_cache.glob("*.npz"))) == 4
    monkeypatch.setenv("NBT_ENVS_CACHE_MAX_MB", str(2.5 * size / 1e6))
    _cache.prune(fresh_cache)
    left = sorted(p.name for p in fresh_cache.glob("*.npz"))
    want = sorted(_cache_file(fresh_cache, spec, 0.01 + i * 1e-4, "paper").name for i in (2, 3))
    assert left == want                                   # the two least recently used went


# --- 4. the renderer follows the scene ---------------------------------------------------

@pytest.mark.tried("inputs", "a model change under the renderer")
def test_render_follows_the_model_of_the_episode():
    pytest.importorskip("mujoco")
    env = gym.make("nbt_envs/Screwdriver-v0", action_set="paper", render_mode="rgb_array")
    env.reset(seed=0, options={"true_state": {"position": [0, 0, 0], "model": 0}})
    before = env.render()
    env.reset(seed=0, options={"true_state": {"position": [0, 0, 0], "model": 12}})
    after = env.render()
    fresh = gym.make("nbt_envs/Screwdriver-v0", action_set="paper", render_mode="rgb_array")
    fresh.reset(seed=0, options={"true_state": {"position": [0, 0, 0], "model": 12}})
    want = fresh.render()

    def differ(a, b):
        return int(np.any(a != b, axis=2).sum())
    # A stale renderer draws model 0's handle: the frame then differs from a fresh env's
    # where the radii differ (about 3,000 pixels). One CI run saw this env's frame and a
    # fresh env's differ by an amount it did not print (never reproduced here, where they
    # are equal bit for bit), so the test asks for the fresh frame up to a tenth of what
    # the model change moves, and prints both counts when it fails.
    moved = differ(before, want)
    assert moved > 1000, moved
    assert differ(after, want) < moved / 10, (differ(after, want), moved)
    env.close()
    fresh.close()


# --- 5, 11. strict options and numbers ---------------------------------------------------

@pytest.mark.parametrize("options, word", [
    ({"true_state": {"position": [0, 0, 0], "radius": 0.014}}, "radius"),
    ({"prior": {"kind": "uniform", "model_probabilites": [1.0]}}, "model_probabilites"),
    ({"prior": {"kind": "uniform", "halfwidth": [0.01] * 3}}, "halfwidth"),
    ({"prior": {"kind": "gaussian", "mean": [0, 0, 0], "std": [0.01] * 3, "sd": 1}}, "sd"),
    ({"prior": {"kind": "uniform", "model_probabilities": [np.inf]}}, "model_probabilities"),
    ({"prior": {"kind": "gaussian", "mean": [0.001, 0, 0], "std": [1e-200] * 3}}, "gaussian"),
    ({"prior": {"kind": "gaussian", "mean": [1e200, 0, 0], "std": [0.01] * 3}}, "gaussian"),
    ({"prior": {"kind": "uniform", "half_width": ["a", "b", "c"]}}, "half_width"),
    ({"true_state": {"position": [True, 0, 0]}}, "position"),
])
@pytest.mark.tried("inputs", "hand-written bad reset options")
def test_bad_reset_options_name_the_key(options, word):
    env = gym.make(DOOR, action_set="paper").unwrapped
    with pytest.raises(ValueError, match=word):
        env.reset(seed=0, options=options)


@pytest.mark.parametrize("kwargs, word", [
    ({"sigma_p": 1e200}, "sigma_p"), ({"sigma_n": 1e200}, "sigma_n"),
    ({"alpha": "0.01"}, "alpha"), ({"alpha": False}, "alpha"), ({"beta": np.nan}, "beta"),
    ({"grid_spacing": "0.0025"}, "grid_spacing"), ({"gamma": True}, "gamma"),
    ({"max_memory_gb": 0}, "max_memory_gb"),
])
@pytest.mark.tried("inputs", "hand-written bad numeric keywords")
def test_bad_numbers_name_the_argument_and_the_range(kwargs, word):
    with pytest.raises(ValueError, match=word) as err:
        gym.make(DOOR, action_set="paper", **kwargs)
    assert "[" in str(err.value) or "(" in str(err.value) or "number" in str(err.value)


@pytest.mark.tried("inputs", "a grid too large for memory")
def test_a_grid_too_large_is_refused_with_its_estimate():
    with pytest.raises(ValueError, match=r"2,950,753 joint cells .* 11\.68 GB .*max_memory_gb"):
        gym.make("nbt_envs/Screwdriver-v0", grid_spacing=0.001)


@pytest.mark.tried("inputs", "generated constructor keywords (hypothesis examples)")
def test_every_keyword_is_valid_or_a_clear_error(tally):
    pytest.importorskip("hypothesis")
    from hypothesis import assume, given, settings
    from hypothesis import strategies as st

    junk = st.one_of(st.none(), st.booleans(), st.text(max_size=4),
                     st.floats(allow_nan=True, allow_infinity=True), st.integers(-10, 10 ** 6),
                     st.lists(st.floats(-1, 1), max_size=3))
    valid = {"alpha": st.floats(0, 0.5), "beta": st.floats(0, 0.5),
             "sigma_p": st.floats(0, 0.01), "sigma_n": st.floats(0, 0.5),
             "max_touches": st.integers(1, 20), "gamma": st.floats(0, 10),
             "threshold": st.floats(1e-4, 0.1), "model_threshold": st.floats(0.01, 1.0),
             "grid_spacing": st.sampled_from([0.01, 0.02]),
             "action_set": st.sampled_from(["paper", "generated"]),
             "render_mode": st.sampled_from([None, "rgb_array"])}
    keys = sorted(valid)

    @settings(max_examples=150, deadline=None, database=None)
    @given(st.dictionaries(st.sampled_from(keys), junk, max_size=3),
           st.fixed_dictionaries({}, optional={k: v for k, v in valid.items()}))
    def check(bad, good):
        spacing = bad.get("grid_spacing")
        # A junk value that happens to be a valid spacing would start a new precompute.
        assume(not (isinstance(spacing, (int, float)) and not isinstance(spacing, bool)
                    and 0.001 <= spacing <= 0.02))
        kwargs = {**good, **bad}
        tally()
        try:
            env = nbt_envs.DoorHandleEnv(**kwargs)        # the constructor itself
        except (ValueError, TypeError) as err:
            assert any(k in str(err) for k in bad), (kwargs, err)
            return
        env.reset(seed=0)

    check()


@pytest.mark.tried("inputs", "generated reset options (hypothesis examples)")
def test_every_reset_option_is_valid_or_a_clear_error(tally):
    pytest.importorskip("hypothesis")
    from hypothesis import given, settings
    from hypothesis import strategies as st

    env = gym.make("nbt_envs/MugCup-v0", action_set="paper", grid_spacing=0.01).unwrapped
    num = st.floats(allow_nan=True, allow_infinity=True)
    vec = st.one_of(st.lists(num, min_size=0, max_size=4), num, st.text(max_size=3),
                    st.lists(st.floats(-0.02, 0.02), min_size=3, max_size=3))
    prior = st.fixed_dictionaries(
        {"kind": st.sampled_from(["uniform", "gaussian", "array", "beta", 3])},
        optional={"half_width": vec, "centre": vec, "mean": vec, "std": vec,
                  "model_probabilities": vec, "probabilities": vec, "typo": vec})
    truth = st.fixed_dictionaries({"position": vec}, optional={
        "model": st.one_of(st.integers(-2, 3), st.sampled_from(["mug", "cup", "pot"]),
                           st.booleans()), "radius": num})
    options = st.fixed_dictionaries({}, optional={"prior": st.one_of(prior, st.none(), num),
                                                  "true_state": st.one_of(truth, st.none()),
                                                  "seed_typo": num})

    @settings(max_examples=300, deadline=None, database=None)
    @given(options)
    def check(opts):
        tally()
        try:
            env.reset(seed=0, options=opts)
        except (ValueError, TypeError) as err:
            text = str(err)
            assert "options" in text or any(k in text for k in opts), (opts, err)

    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)     # no NaN arithmetic on the way
        check()


# --- 6, 10. the command line: checked outputs, one-line errors ---------------------------

@pytest.mark.parametrize("argv, needle", [
    (["run", "--env", "DoorHandle-v0", "--seed", "-1"], "--seed: must be an integer"),
    (["run", "--env", "DoorHandle-v0", "--episodes", "99999999999999999999"], "at most"),
    (["run", "--env", "DoorHandle-v0", "--out", "{file}"], "is not a folder"),
    (["run", "--env", "DoorHandle-v0", "--out", "{file}/x"], "a file"),
    (["compare", "--out", "{file}"], "is not a folder"),
    (["train", "--algo", "ppo", "--env", "DoorHandle-v0", "--out", "{file}"], "not a folder"),
    (["figures", "--out", "{file}/y"], "a file"),
    (["bench", "decide", "--json", "{dir}"], "is a folder"),
    (["run", "--env", "DoorHandle-v0", "--agent", "nbt", "--model", "x.zip"], "takes no model"),
    (["run", "--env", "DoorHandle-v0", "--agent", "ppo", "--model", "{dqn}", "--episodes", "1",
      "--out", "{dir}/r"], "is a dqn model, not ppo"),
    (["run", "--env", "DoorHandle-v0", "--agent", "nbt", "--trust-model"], "--trust-model"),
])
@pytest.mark.tried("inputs", "bad command lines")
def test_bad_command_lines_fail_fast_with_one_line(argv, needle, tmp_path):
    from baselines.jobs.compare import model_path
    afile = tmp_path / "afile"
    afile.write_text("")
    argv = [a.format(file=afile, dir=tmp_path, dqn=model_path("dqn", DOOR)) for a in argv]
    proc = subprocess.run([sys.executable, "-m", "baselines.cli", *argv], capture_output=True,
                          text=True, timeout=300, cwd=tmp_path)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], proc.stderr
    assert afile.read_text() == ""
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]    # nothing left behind


# --- 7. results whole or absent -----------------------------------------------------------

@pytest.mark.slow                  # a compare run per interrupt point: half a minute
@pytest.mark.tried("faults", "KeyboardInterrupt while `compare` writes its files")
def test_an_interrupted_compare_leaves_the_previous_results_whole(tmp_path, monkeypatch):
    from baselines import io
    from baselines.cli import main
    from baselines.jobs import compare as cmp
    out = tmp_path / "results"
    assert main(["compare", "--quick", "--episodes", "1", "--max-touches", "1", "--tasks",
                 "DoorHandle-v0", "--out", str(out)]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    # Learned comparators trained on another env revision are marked, not silently scored.
    from nbt_envs.envs.task import ENV_REVISION
    for row in csv.DictReader(open(out / "summary.csv")):
        if row["agent"] in cmp.LEARNED:
            model = cmp.model_path(row["agent"], f"nbt_envs/{row['task']}")
            assert row["stale"] == ("yes" if cmp.trained_revision(model) != ENV_REVISION
                                    else "")
    calls = []

    def interrupted(path, rows, fieldnames=None):
        calls.append(path)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return io.write_csv(path, rows, fieldnames)

    monkeypatch.setattr(cmp, "write_csv", interrupted)
    assert main(["compare", "--quick", "--episodes", "1", "--max-touches", "1", "--seed", "5",
                 "--tasks", "DoorHandle-v0", "--out", str(out)]) == 130
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results"]


# --- 8. no writable numba cache -----------------------------------------------------------

@pytest.mark.tried("inputs", "no writable numba cache (a kernel; the package on a read-only "
                              "install with no home)")
def test_kernels_compile_without_a_writable_cache():
    from nbt_envs._jit import njit
    ns = {}
    exec("def f(x):\n    return x + 1\n", ns)       # numba finds no cache location for it
    assert njit(nogil=True)(ns["f"])(41) == 42


@pytest.mark.tried("inputs", "no writable numba cache (a kernel; the package on a read-only "
                              "install with no home)")
def test_a_read_only_install_with_an_unwritable_home_imports(tmp_path):
    # numba's cache locators all refused (as on a read-only install): the package imports
    # and steps.
    code = ("import numba.core.caching as c\n"
            "c.CacheImpl._locator_classes = []\n"
            "import gymnasium as gym, nbt_envs\n"
            "e = gym.make('nbt_envs/DoorHandle-v0', action_set='paper', grid_spacing=0.01)\n"
            "e.reset(seed=0); print(e.step(0)[1] >= 0)")
    proc = _python(code, timeout=300, HOME=str(tmp_path / "nohome"))
    assert proc.stdout.strip() == "True"


# --- 12. training never writes into the package -------------------------------------------

@pytest.mark.tried("inputs", "`compare --train` aimed at the package's model folder")
def test_compare_train_writes_models_under_the_output_folder(tmp_path, monkeypatch):
    # --train sweeps the comparators (each run trains into a temporary folder) and ships
    # them into <out>/models: never into the package.
    pytest.importorskip("sb3_contrib")
    from baselines.jobs import compare as cmp
    from baselines.jobs import sweep
    seen = []

    def fake_sweep(algos, env_ids, seeds, steps, episodes, out, **kw):
        seen.append(("sweep", Path(out), tuple(seeds), steps))
        raise KeyboardInterrupt        # stop here: only the paths matter

    monkeypatch.setattr(sweep, "sweep", fake_sweep)
    with pytest.raises(KeyboardInterrupt):
        cmp.compare(1, 0, tmp_path / "out", train=True, train_steps=10)
    assert seen == [("sweep", tmp_path / "out" / "sweep", cmp.TRAINING_SEEDS, 10)]
    assert not seen[0][1].is_relative_to(ROOT / "baselines")


def test_the_precompute_is_the_same_on_one_thread_or_several(monkeypatch):
    monkeypatch.setenv("NBT_ENVS_CACHE", "off")
    spec = task.get("door_handle")        # 68 templates: the threads split them too
    got = {}
    for threads in ("1", "3"):
        monkeypatch.setenv("NBT_ENVS_THREADS", threads)
        precompute.clear_tables()
        t = precompute.tables_for(spec, 0.01, "generated")
        got[threads] = (t.travel.copy(), t.reading.copy(), [c.name for c in t.candidates])
    precompute.clear_tables()
    np.testing.assert_array_equal(got["1"][0], got["3"][0])
    np.testing.assert_array_equal(got["1"][1], got["3"][1])
    assert got["1"][2] == got["3"][2]
    monkeypatch.setenv("NBT_ENVS_THREADS", "0")
    with pytest.raises(ValueError, match="NBT_ENVS_THREADS must be an integer >= 1, got '0'"):
        precompute.tables_for(spec, 0.01, "generated")
    precompute.clear_tables()


@pytest.mark.tried("inputs", "actions the dm_env face must refuse: floats, bools, strings, "
                             "None, arrays, out of range (hand-written and hypothesis examples)")
def test_dm_env_step_refuses_what_the_gym_env_refuses_and_keeps_its_state(tally):
    pytest.importorskip("dm_control")
    from hypothesis import given, settings
    from hypothesis import strategies as st

    from nbt_envs.envs import suite

    env = suite.load("door_handle", seed=0)
    env.reset()
    base = env.gym_env.unwrapped
    bad = [1.7, np.float64(1.2), np.array(1.9), True, np.bool_(False), "5", None,
           np.array([3]), [0], -1, 10 ** 9, np.int64(-2), complex(1, 0)]
    for action in bad:
        before = (base.steps, base.belief.log.copy())
        with pytest.raises(ValueError, match="action must be"):
            env.step(action)
        assert base.steps == before[0] and np.array_equal(base.belief.log, before[1])
    tally(len(bad))

    n = int(env.action_spec().num_values)

    @settings(max_examples=60, deadline=None)
    @given(st.one_of(st.floats(allow_nan=True), st.text(max_size=3), st.booleans(),
                     st.lists(st.integers(0, n - 1), min_size=1, max_size=2),
                     st.integers().filter(lambda i: not 0 <= i < n)))
    def refused(action):
        tally()
        steps = base.steps
        with pytest.raises(ValueError, match="action must be"):
            env.step(action)
        assert base.steps == steps

    refused()
    # A good index still steps, as an int or a 0-d integer array.
    ts = env.step(np.array(0))
    assert ts.mid() or ts.last()
    assert base.steps == 1


@pytest.mark.tried("inputs", "a refused reset: the random stream as if it was never called")
def test_a_refused_reset_does_not_reseed():
    import gymnasium as gym

    a = gym.make("nbt_envs/DoorHandle-v0", action_set="paper").unwrapped
    b = gym.make("nbt_envs/DoorHandle-v0", action_set="paper").unwrapped
    a.reset(seed=3)
    b.reset(seed=3)
    with pytest.raises(ValueError):
        a.reset(seed=99, options={"true_state": {"position": [np.nan, 0.0, 0.0]}})
    with pytest.raises(ValueError):
        a.reset(seed=98, options={"prior": {"kind": "uniform", "half_width": [-1, 0, 0]}})
    _, ia = a.reset()
    _, ib = b.reset()
    np.testing.assert_array_equal(ia["true_state"]["position"], ib["true_state"]["position"])
    # The episode refused mid-way goes on: a refused reset changed nothing.
    a.step(0)


@pytest.mark.tried("inputs", "cache settings: ~ paths, OFF in any case, an infinite cap")
def test_cache_settings_mean_what_they_say(monkeypatch, tmp_path):
    import sys
    from pathlib import Path

    from nbt_envs.model import _cache

    for off in ("off", "OFF", " Off "):
        monkeypatch.setenv("NBT_ENVS_CACHE", off)
        assert _cache.cache_dir() is None
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.setenv("NBT_ENVS_CACHE", "~/x")
    assert _cache.cache_dir() == Path(tmp_path) / "x"
    monkeypatch.setenv("NBT_ENVS_CACHE_MAX_MB", "inf")
    assert _cache.max_bytes() == sys.maxsize
    _cache.prune(tmp_path)        # an infinite cap prunes nothing and does not overflow
    monkeypatch.setenv("NBT_ENVS_CACHE_MAX_MB", "-inf")
    with pytest.warns(UserWarning, match="NBT_ENVS_CACHE_MAX_MB must be a positive number"):
        assert _cache.max_bytes() == _cache.MAX_MB_DEFAULT * 10 ** 6


@pytest.mark.tried("inputs", "outputs under umask 0022: folders 0755, files 0644, records whole")
def test_outputs_follow_the_umask(tmp_path):
    import stat as st

    from baselines import record
    from baselines.io import StagedOutput, write_file_atomically

    old = os.umask(0o022)
    try:
        with StagedOutput(tmp_path / "out") as folder:
            (folder / "x.csv").write_text("a\n")
        assert st.S_IMODE((tmp_path / "out").stat().st_mode) == 0o755
        write_file_atomically(tmp_path / "r.json", "{}")
        assert st.S_IMODE((tmp_path / "r.json").stat().st_mode) == 0o644
        path = record.write(tmp_path / "r.md", "nbt-bench x", [("t", "| a |\n|---|\n| 1 |\n")])
        assert st.S_IMODE(path.stat().st_mode) == 0o644
        assert not list(tmp_path.glob(".r.md.*"))          # no temporary left behind
    finally:
        os.umask(old)


@pytest.mark.tried("faults", "SIGTERM while `compare` runs on two worker processes")
def test_sigterm_stops_compare_and_its_workers_and_leaves_nothing(tmp_path):
    import signal
    import time

    def children(pid):
        try:
            return [int(c) for c in open(f"/proc/{pid}/task/{pid}/children").read().split()]
        except OSError:
            return []

    out = tmp_path / "results"
    proc = subprocess.Popen(
        [sys.executable, "-m", "baselines.cli", "compare", "--quick", "--episodes", "4",
         "--tasks", "DoorHandle-v0", "Screwdriver-v0", "--workers", "2", "--out", str(out)],
        cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    workers = []
    while time.time() < deadline and len(workers) < 3 and proc.poll() is None:
        # The pool's two workers and the manager that passes their progress on (spawned:
        # a resource tracker is a child too).
        workers = [c for c in children(proc.pid)
                   if "spawn_main" in open(f"/proc/{c}/cmdline").read()]
        time.sleep(0.2)
    assert proc.poll() is None and len(workers) == 3, "the workers never started"
    time.sleep(1.0)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert "terminated" in err
    time.sleep(0.5)
    for w in workers:
        assert not os.path.exists(f"/proc/{w}") or \
            open(f"/proc/{w}/stat").read().split()[2] == "Z", f"worker {w} still runs"
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir()] == []


def _model_zip(tmp_path, name, data_edit=None, member=None, member_bytes=0) -> Path:
    """The shipped door PPO zip with its data's JSON edited, or one entry replaced by
    ``member_bytes`` zero bytes (deflated: a few MB on disk for hundreds unpacked)."""
    from baselines.jobs.compare import model_path
    src = zipfile.ZipFile(model_path("ppo", DOOR))
    out = tmp_path / f"{name}.zip"
    with zipfile.ZipFile(out, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for entry in src.namelist():
            if entry == member:
                with z.open(entry, "w", force_zip64=True) as f:
                    chunk = bytes(1 << 24)
                    for _ in range(member_bytes // len(chunk)):
                        f.write(chunk)
                continue
            data = src.read(entry)
            if entry == "data" and data_edit is not None:
                d = json.loads(data)
                data_edit(d)
                data = json.dumps(d).encode()
            z.writestr(entry, data)
    return out


@pytest.mark.tried("inputs", "model files that ask for too much: huge or malformed net_arch, "
                             "LSTM sizes, oversized zip entries (hand-written and hypothesis "
                             "examples)")
def test_a_model_file_cannot_exhaust_the_machine(tmp_path, tally):
    pytest.importorskip("sb3_contrib")

    def arch(value):
        return lambda d: d.__setitem__("policy_kwargs", {"net_arch": value})

    cases = {
        "huge": (arch([60000, 60000]), "layer widths in \\[1, 4096\\]"),
        "wide": (arch([8000, 8000]), "layer widths"),
        "negative": (arch([-5]), "layer widths"),
        "text": (arch("abc"), "layer widths"),
        "deep": (arch([4096] * 8 + [4096]), "at most 8"),
        "many": (arch({"pi": [4096] * 8, "vf": [4096] * 8}), "parameters"),
        "lstm": (lambda d: d.__setitem__("policy_kwargs", {"lstm_hidden_size": 10 ** 9}),
                 "lstm_hidden_size must be an integer"),
        "flag": (lambda d: d.__setitem__("policy_kwargs", {"shared_lstm": "yes"}),
                 "shared_lstm must be true or false"),
    }
    files = {k: str(_model_zip(tmp_path, k, edit)) for k, (edit, _) in cases.items()}
    files["data_1g"] = str(_model_zip(tmp_path, "data_1g", member="data",
                                      member_bytes=1 << 30))
    files["policy_300m"] = str(_model_zip(tmp_path, "policy_300m", member="policy.pth",
                                          member_bytes=288 << 20))
    want = {k: w for k, (_, w) in cases.items()}
    want["data_1g"] = "data entry is 1,073,741,824 bytes"
    want["policy_300m"] = "policy.pth entry is 301,989,888 bytes"
    # One process loads them all, with the door's spaces and no env (its tables are not
    # the model files' memory): its peak is what loading these files costs.
    from baselines.agents.learned import features
    base = gym.make(DOOR).unwrapped
    n_in = int(np.prod(features("ppo", base).observation_space.shape))
    k = int(base.action_space.n)
    script = f"""
import json
import numpy as np
from gymnasium import spaces
import torch, stable_baselines3, sb3_contrib.common.maskable.policies  # noqa: F401
from baselines.agents.learned import load_policy

def status(key):
    for line in open("/proc/self/status"):
        if line.startswith(key + ":"):
            return int(line.split()[1])

obs = spaces.Box(-np.inf, np.inf, ({n_in},), np.float32)
# The peak from here on: Linux resets the high-water mark to the current use.
with open("/proc/self/clear_refs", "w") as f:
    f.write("5")
base = status("VmRSS")
out = {{}}
for key, path in {files!r}.items():
    try:
        load_policy("ppo", path, obs, spaces.Discrete({k}))
        out[key] = None
    except ValueError as err:
        out[key] = str(err)
out["growth_kb"] = status("VmHWM") - base
print(json.dumps(out))
"""
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    import re
    for key, needle in want.items():
        assert got[key] is not None and re.search(needle, got[key]), (key, got[key])
        assert "\n" not in got[key] and files[key] in got[key]
    assert got["growth_kb"] < 1 << 20, got["growth_kb"]      # under 1 GB for all of them
    tally(len(want))

    # Generated keywords: every one is taken or refused with a message, never a crash.
    from hypothesis import given, settings
    from hypothesis import strategies as st

    from baselines.agents.learned import _check_policy_kwargs

    widths = st.one_of(st.integers(-10, 10_000), st.text(max_size=2), st.none(), st.booleans())
    value = st.one_of(st.lists(widths, max_size=10), widths,
                      st.dictionaries(st.sampled_from(["pi", "vf", "qf", "x"]),
                                      st.lists(widths, max_size=4), max_size=3))

    @settings(max_examples=150, deadline=None)
    @given(st.dictionaries(st.sampled_from(["net_arch", "lstm_hidden_size", "n_lstm_layers",
                                            "shared_lstm", "enable_critic_lstm"]), value,
                           max_size=3))
    def taken_or_refused(kwargs):
        tally()
        try:
            _check_policy_kwargs(Path("m.zip"), kwargs, 40, 68)
        except ValueError as err:
            assert "m.zip" in str(err)

    taken_or_refused()


@pytest.mark.tried("inputs", "model probabilities whose sum overflows, a folder as --model")
def test_overflowing_weights_normalize_and_a_folder_is_named(tmp_path):
    env = gym.make("nbt_envs/Screwdriver-v0", action_set="paper").unwrapped
    n = env.n_models
    _, big = env.reset(seed=0, options={"prior": {"kind": "uniform",
                                                   "model_probabilities": [1e308] * n}})
    _, one = env.reset(seed=0, options={"prior": {"kind": "uniform",
                                                   "model_probabilities": [1.0] * n}})
    np.testing.assert_allclose(big["entropy_bits"], one["entropy_bits"], rtol=1e-12)
    env.reset(seed=0, options={
        "prior": {"kind": "uniform", "model_probabilities": [1e308] * n},
        "true_state": {"position": [0.0, 0.0, 0.0], "model": 3}})
    from baselines.agents.learned import RLAgent
    pytest.importorskip("sb3_contrib")
    with pytest.raises(ValueError, match="is a folder, not a model zip"):
        RLAgent(gym.make(DOOR), "ppo", tmp_path)


@pytest.mark.tried("inputs", "rendering from a second thread, then the first again")
def test_a_second_thread_can_render_and_the_first_still_can():
    os.environ.setdefault("MUJOCO_GL", "egl")
    env = gym.make("nbt_envs/DoorHandle-v0", render_mode="rgb_array", action_set="paper")
    env.reset(seed=0)
    first = env.render()
    out = {}

    def other():
        try:
            out["frame"] = env.render()
        except Exception as err:
            out["error"] = repr(err)

    t = threading.Thread(target=other)
    t.start()
    t.join()
    assert "error" not in out, out.get("error")
    np.testing.assert_array_equal(out["frame"], first)     # the same picture
    np.testing.assert_array_equal(env.render(), first)
    env.step(0)
    assert env.render().shape == first.shape
    env.close()


@pytest.mark.tried("inputs", "the disk cache listed, announced at a terminal, cleared")
def test_the_cache_says_what_it_holds(fresh_cache, monkeypatch, capsys):
    from baselines.cli import main
    spec = nbt_envs.DoorHandleEnv.spec_task
    monkeypatch.setattr(precompute, "_TABLES", {})
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)
    precompute.tables_for(spec, 0.01, "paper")
    err = capsys.readouterr().err
    assert "nbt_envs: kept DoorHandle-v0's precompute" in err and str(fresh_cache) in err
    assert main(["cache"]) == 0
    out = capsys.readouterr().out
    assert "door_handle-" in out and "1 files" in out and "cap 1,024 MB" in out
    assert main(["cache", "--clear"]) == 0
    assert "removed 1 files" in capsys.readouterr().out
    assert not list(fresh_cache.glob("*.npz"))
    monkeypatch.setenv("NBT_ENVS_CACHE", "off")
    assert main(["cache"]) == 0 and "off" in capsys.readouterr().out


@pytest.mark.tried("inputs", "a refused first reset under gym.make's checker, then an "
                             "episode (single env, sync and async vector envs)")
def test_a_refused_first_reset_leaves_the_checked_env_usable(tally):
    bad = {"true_state": {"position": [float("nan"), 0.0, 0.0]}}
    env = gym.make(DOOR, action_set="paper")
    with pytest.raises(ValueError, match="true_state"):
        env.reset(seed=0, options=bad)
    env.reset(seed=0)
    result = env.step(0)
    assert len(result) == 5 and env.unwrapped.steps == 1
    # The same as a run that never saw the refused reset.
    fresh = gym.make(DOOR, action_set="paper")
    fresh.reset(seed=0)
    np.testing.assert_array_equal(fresh.step(0)[0]["tactile"], result[0]["tactile"])
    tally(2)
    vec = gym.make_vec(DOOR, num_envs=2, vectorization_mode="sync", action_set="paper")
    try:
        with pytest.raises(ValueError, match="true_state"):
            vec.reset(seed=0, options=bad)
        vec.reset(seed=0)
        _, reward, *_ = vec.step(np.array([0, 1]))
        assert reward.shape == (2,)
    finally:
        vec.close()
    # Gymnasium's async vector env closes itself on any worker's error (its rule): the
    # error reaches the caller with its message, and a new one works.
    vec = gym.make_vec(DOOR, num_envs=2, vectorization_mode="async", action_set="paper")
    try:
        with pytest.raises(ValueError, match="true_state"):
            vec.reset(seed=0, options=bad)
    finally:
        vec.close()
    vec = gym.make_vec(DOOR, num_envs=2, vectorization_mode="async", action_set="paper")
    try:
        vec.reset(seed=0)
        _, reward, *_ = vec.step(np.array([0, 1]))
        assert reward.shape == (2,)
    finally:
        vec.close()
    tally(2)
