"""The package's conventions: one version, the licence and citation files, typed
markers, help with defaults on every option, and the README's first snippet running as
written."""

import argparse
import importlib.metadata
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import nbt_envs
from baselines.cli import build_parser, main

ROOT = Path(__file__).resolve().parents[1]


def test_one_version_everywhere(capsys):
    assert importlib.metadata.version("nbt-envs") == nbt_envs.__version__
    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert done.value.code == 0
    assert capsys.readouterr().out.strip() == f"nbt-bench {nbt_envs.__version__}"
    cff = (ROOT / "CITATION.cff").read_text()
    assert re.search(r"^version: (\S+)$", cff, re.M).group(1) == nbt_envs.__version__
    assert 'dynamic = ["version"]' in (ROOT / "pyproject.toml").read_text()


def test_licence_citation_and_typed_markers_ship():
    assert (ROOT / "LICENSE").read_text().startswith("MIT License")
    cff = (ROOT / "CITATION.cff").read_text()
    assert "The Next Best Touch for Model-Based Localization" in cff and "Hebert" in cff
    for package in ("nbt_envs", "baselines"):
        assert (ROOT / package / "py.typed").is_file()
    meta = importlib.metadata.metadata("nbt-envs")
    assert "Typing :: Typed" in meta.get_all("Classifier")


def _subparsers(parser):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            yield from action.choices.items()


def test_every_option_has_help_that_states_its_default():
    for name, sub in _subparsers(build_parser()):
        for action in sub._actions:
            if not action.option_strings or action.dest == "help":
                continue
            text = sub.formatter_class("x")._get_help_string(action)
            assert action.help, f"{name} {action.option_strings[0]} has no help"
            if not any(action.default is v for v in (None, False)):
                assert "default" in text, f"{name} {action.option_strings[0]}: {text!r}"


def test_the_readmes_first_snippet_runs_as_written():
    readme = (ROOT / "README.md").read_text()
    code = re.search(r"```python\n(.*?)```", readme, re.S).group(1)
    assert "action_mask" in code
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300, cwd=ROOT)
    assert done.returncode == 0, done.stderr[-2000:]
    lines = done.stdout.strip().splitlines()
    assert lines and [int(x.split()[0]) for x in lines] == list(range(1, len(lines) + 1))


def test_the_module_id_form_needs_no_import():
    code = ("import gymnasium as gym, sys\n"
            "env = gym.make('nbt_envs:nbt_envs/DoorHandle-v0')\n"
            "assert 'nbt_envs' in sys.modules\n"
            "print(env.unwrapped.spec.id)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300, cwd=ROOT)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip() == "nbt_envs/DoorHandle-v0"


@pytest.mark.slow
def test_the_wheel_with_the_shipped_models_is_under_32_mb(tmp_path):
    # 14.2 MB before QR-DQN; its four models add 15 MB (25 quantiles per candidate in the
    # output layer, and Adam's moments of them in each zip). 27.0 MiB with the 200,000-step
    # caps' models, their learning_curve.png left to the repository (32.2 MiB with them).
    done = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w",
                           str(tmp_path), str(ROOT)], capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    (wheel,) = tmp_path.glob("nbt_envs-*.whl")
    assert wheel.stat().st_size < 32 * 2 ** 20, wheel.stat().st_size
    import zipfile
    names = zipfile.ZipFile(wheel).namelist()
    # 5 discrete comparators x 4 tasks, and the 3 continuous learners on the door and the
    # mug.
    assert sum(n.endswith("/model.zip") for n in names) == 20 + 6
    assert not [n for n in names if n.endswith(".png")]
    assert any(n.endswith("baselines/models/sac-DoorHandle-v0/model.zip") for n in names)
    assert any(n.endswith("baselines/models/crossq-MugCup-v0/model.zip") for n in names)
    assert any(n.endswith("baselines/zoo/ppo_mask.yml") for n in names)
    assert "nbt_envs/py.typed" in names


def test_the_first_precompute_shows_each_of_its_steps(monkeypatch):
    # issue 15, item 5: the two long steps of a first env (the clear starts, then the
    # first contacts) each show a bar, with a description short enough to leave the
    # count visible in an 80-column terminal.
    from nbt_envs.envs import task
    from nbt_envs.model import precompute

    seen = []

    def recording(items, total=None, desc="", **kw):
        items = list(items)
        seen.append((desc, len(items) if total is None else total, kw.get("disable")))
        return iter(items)

    monkeypatch.setenv("NBT_ENVS_CACHE", "off")
    monkeypatch.setattr(precompute, "tqdm", recording)
    precompute.clear_tables()
    t = precompute.tables_for(task.get("door_handle"), 0.02, "generated")
    precompute.clear_tables()
    assert [d for d, _, _ in seen] == ["nbt_envs DoorHandle-v0 clear starts (once)",
                                      "nbt_envs DoorHandle-v0 first contacts (once)"]
    assert seen[1][1] >= len(t.candidates) > 10      # every template counted
    assert all(disable is None for _, _, disable in seen)   # shown at a terminal only
    assert max(len(d) for d, _, _ in seen) <= 45


def test_the_readmes_physics_snippet_prints_what_its_comment_says():
    readme = (ROOT / "docs" / "physics.md").read_text()
    code = re.findall(r"```python\n(.*?)```", readme, re.S)[0]
    assert "Toucher" in code
    said = re.search(r"# (\d+) \[([0-9. ]+)\] \[([-0-9. ]+)\]", code)
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300, cwd=ROOT)
    assert done.returncode == 0, done.stderr[-2000:]
    got = re.match(r"(\d+) \[([0-9. ]+)\] \[([-0-9.e ]+)\]", done.stdout.strip())
    assert got, done.stdout
    assert int(got[1]) == int(said[1])
    assert [float(x) for x in got[2].split()] == [float(x) for x in said[2].split()]
    np.testing.assert_allclose([float(x) for x in got[3].split()],
                               [float(x) for x in said[3].split()], atol=1e-4)
