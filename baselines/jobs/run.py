"""``nbt-bench run``: one agent on one task for N episodes, with its metrics.

Episode ``i`` is reset with seed ``seed + i``; the agent is any of the registry's
(:mod:`baselines.agents`), on the discrete candidates or, with ``continuous``, on the
continuous touches; a learned one without a model runs the shipped comparator. Prints the
metrics' table (mean, median, 95% CI) and writes ``episodes.csv`` (one row per episode)
and ``summary.json`` (the settings, the machine, the summary and every episode) into the
output folder; ``video`` also records the first episode as an MP4 (:class:`MotionVideo`).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym

from baselines.agents import CONTINUOUS, CONTINUOUS_LEARNED, LEARNED, make_agent
from baselines.tables import machine, table

SUMMARY_COLUMNS = [("metric", "metric", ""), ("mean", "mean", ".3f"),
                   ("median", "median", ".3f"), ("ci95_low", "95% CI low", ".3f"),
                   ("ci95_high", "95% CI high", ".3f"), ("n", "n", "d")]
"""The columns of the printed summary: (key, header, format)."""


class MotionVideo(gym.Wrapper):
    """The first episode as an MP4 of every frame the ``rgb_array_list`` render returns:
    each touch's motion (the hand moving and stopping) and its posterior, at ``fps``.
    Hand-written: Gymnasium's ``RecordVideo`` keeps only the last frame of such a list per
    step. Needs moviepy (the video extra)."""

    def __init__(self, env, path: str | Path, fps: int = 6):
        super().__init__(env)
        if env.render_mode != "rgb_array_list":
            raise ValueError(f"MotionVideo needs render_mode='rgb_array_list', got "
                             f"{env.render_mode!r}")
        self.path, self.fps = Path(path), int(fps)
        self.frames: list = []
        self.episode = -1

    def reset(self, **kwargs):
        self._write()
        out = self.env.reset(**kwargs)
        self.episode += 1
        self._grab()
        return out

    def step(self, action):
        out = self.env.step(action)
        self._grab()
        return out

    def _grab(self):
        frames = self.env.render()
        if self.episode == 0:
            self.frames.extend(frames)

    def _write(self):
        if self.episode == 0 and self.frames:
            from moviepy import ImageSequenceClip
            self.path.parent.mkdir(parents=True, exist_ok=True)
            ImageSequenceClip(self.frames, fps=self.fps).write_videofile(str(self.path),
                                                                         logger=None)
        self.frames = []

    def close(self):
        self._write()
        self.episode = -1
        super().close()


def run(env_id: str, agent: str, episodes: int, seed: int, out: Path, *,
        action_set: str = "generated", max_touches: int | None = None, reaim: bool = True,
        path_share: float | None = None, continuous: bool = False, video: bool = False,
        model: str | None = None, trusted: bool = False, reading: str = "task",
        log: Callable[[str], None] = print) -> list[dict]:
    """Run ``agent`` on ``env_id`` for ``episodes`` episodes from ``seed``, log the
    metrics' table and write ``episodes.csv`` and ``summary.json`` into ``out``; returns
    the summary. ``model``: a learned agent's zip (default: the shipped one, on the
    generated candidates), loaded as weights unless ``trusted``; ``reading``: what NBT
    scores (``task``, ``contact``, ``whole`` or ``update``)."""
    from tqdm import tqdm

    from baselines.io import write_csv
    from nbt_envs.envs.metrics import run_episode, summarize

    kwargs = {} if max_touches is None else {"max_touches": max_touches}
    if not reaim:
        kwargs["reaim"] = False
    if path_share is not None:
        kwargs["path_share"] = path_share
    name = _agent_name(agent, continuous)
    if continuous:
        kwargs["continuous"] = True
    if video:
        try:
            import moviepy  # noqa: F401
        except ImportError:
            raise ValueError('--video needs moviepy: pip install ".[video]"') from None
        kwargs["render_mode"] = "rgb_array_list"
    env = gym.make(env_id, action_set=action_set, **kwargs)
    if video:
        env = MotionVideo(env, out / "video" / f"{agent}-{env_id.split('/')[1]}.mp4")
    model = _model(agent, name, env_id, action_set, model, log)
    if trusted and agent not in (*LEARNED, *CONTINUOUS_LEARNED):
        raise ValueError(f"--trust-model is for the learned agents, not {agent!r}")
    if reading != "task" and name not in ("nbt", "nbt-continuous"):
        raise ValueError(f"--reading / --whole-reading are for the nbt agent, not "
                         f"{agent!r}")
    player = make_agent(name, env, seed, model, trusted=trusted, reading=reading)
    played = []
    for i in tqdm(range(episodes), desc=f"{agent} on {env_id}", unit="episode",
                  leave=False):
        played.append(run_episode(env, player, seed + i, env_id, name))
    summary = summarize(played, seed)
    log(table(summary, SUMMARY_COLUMNS))
    env.close()
    write_csv(out / "episodes.csv", [e.row() for e in played])
    (out / "summary.json").write_text(json.dumps({
        "env": env_id, "agent": agent, "episodes": episodes, "seed": seed,
        "action_set": action_set, "reaim": reaim,
        "continuous": continuous, "path_share": path_share,
        "ig": getattr(player, "reading", None) if agent == "nbt" else None,
        "machine": machine(),
        "summary": summary,
        "per_episode": [vars(e) for e in played]}, indent=2))
    return summary


def _agent_name(agent: str, continuous: bool) -> str:
    # The registry's name of ``agent``: nbt and random have a continuous version.
    if continuous:
        name = {"nbt": "nbt-continuous", "random": "random-continuous"}.get(agent, agent)
        if name not in CONTINUOUS:
            raise ValueError(f"--continuous runs nbt, random or "
                             f"{', '.join(CONTINUOUS_LEARNED)}, not {agent!r}")
        return name
    if agent in CONTINUOUS:
        raise ValueError(f"agent {agent!r} acts on the continuous touches: add "
                         "--continuous")
    return agent


def _model(agent: str, name: str, env_id: str, action_set: str, model: str | None,
           log: Callable[[str], None]) -> str | None:
    # The model a learned agent loads: the one given, else the shipped comparator
    # (trained on the generated candidates, default settings).
    if model is not None or name not in (*LEARNED, *CONTINUOUS_LEARNED):
        return model
    from baselines.jobs.compare import model_path
    if action_set != "generated":
        raise ValueError(f"agent {agent!r} needs --model PATH: the shipped models "
                         "are for the generated action set")
    path = model_path(name, env_id)
    if not path.is_file():
        raise ValueError(f"agent {agent!r} needs --model PATH (a zip from nbt-bench "
                         f"train): none is shipped for {env_id}")
    log(f"using the shipped model {path}")
    return str(path)
