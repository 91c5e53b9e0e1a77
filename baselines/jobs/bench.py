"""Speed benchmarks: ``nbt-bench bench touch|scenes|envs|decide``.

``touch``: guarded moves per second against raw ``mj_step``; ``scenes``: scene build
times; ``envs``: the precompute, ``env.step`` (discrete and continuous) and the belief
update per task; ``decide``: NBT's scoring of every candidate. Benchmarks measure, tests
never time. Each prints a table; ``--json`` saves it.
"""

from __future__ import annotations

import statistics
import time

import mujoco
import numpy as np

from nbt_envs.envs import task
from nbt_envs.envs.task import TaskSpec
from nbt_envs.sim.touch import Toucher
from nbt_envs.world.actions import MARGIN, TouchAction
from nbt_envs.world.hand import HandModel, orientation_for
from nbt_envs.world.scenes import Scene, build_spec, scene_parameter
from nbt_envs.world.sensors import SensorNoise

OVERSHOOT = 0.01
"""The typical poke ends this far (m) below the lowest surface the prior allows."""


TARGETS = {
    "touch": [("touches_per_s", "touches/s", {"door_handle": 2000.0}, 1000.0, "min")],
    "envs": [("step_ms", "step median (ms)", {"nbt_envs/DoorHandle-v0": 1.5,
                                              "nbt_envs/Screwdriver-v0": 4.0,
                                              "nbt_envs/MugCup-v0": 1.5,
                                              "nbt_envs/MugCupYaw-v0": 2.5}, None, "max"),
             ("precompute_s", "first env, empty disk cache (s)", {}, 1.0, "max"),
             ("gym_steps_per_s", "benchmark_step (steps/s)",
              {"nbt_envs/DoorHandle-v0": 500.0, "nbt_envs/Screwdriver-v0": 200.0}, None,
              "min")],
    "decide": [("ratio", "contact IG / numpy pass", {}, 1.5, "max")],
}
"""The speed targets the benchmarks are read against (from the issue "A benchmark you can
learn on"), per bench: (column, what, per-row targets, target of the other rows or None,
"min" or "max"). :func:`against_targets` reports each beside the measurement."""


def against_targets(what: str, rows: list[dict]) -> list[dict]:
    """One row per (benchmark row, target) of :data:`TARGETS`: the measured value, the
    target, and whether it is met, else by what factor it falls short."""
    out = []
    for column, label, per_row, other, kind in TARGETS.get(what, []):
        for r in rows:
            name = r.get("scene", r.get("env"))
            target = per_row.get(name, other)
            if target is None:
                continue
            v = float(r[column])
            ok = v >= target if kind == "min" else v <= target
            factor = target / v if kind == "min" else v / target
            out.append({"row": name, "metric": label, "measured": v, "target": target,
                        "verdict": "met" if ok else f"{factor:.1f}x short"})
    return out


def bench_scenes_of_tasks() -> list[tuple[str, TaskSpec]]:
    """Each distinct scene of the registered tasks (at its nominal parameter), with its task."""
    out = []
    for spec in task.tasks():
        for name, _ in spec.scenes:
            if name not in [n for n, _ in out]:
                out.append((name, spec))
    return out


def typical_poke(scene: Scene, spec: TaskSpec) -> TouchAction:
    """A left-fingertip poke, fingers closed, that sweeps the task's prior extent onto the
    object's top (:attr:`~nbt_envs.envs.task.TaskSpec.top`).

    It starts :data:`~nbt_envs.world.actions.MARGIN` above the highest surface the prior allows
    and ends :data:`OVERSHOOT` below the lowest, T = 40 steps.
    """
    half = spec.half_width[2]
    top = scene.nominal_position + np.array(spec.top)
    q = orientation_for("tip_left", [0, 0, -1], spec.top_roll)
    tip = -HandModel.from_model(scene.model).surface_point("tip_left", 0.0)
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, q)
    palm = top + R.reshape(3, 3) @ tip
    return TouchAction.line("typical_poke", "poke", "tip_left", palm + [0, 0, half + MARGIN],
                            palm - [0, 0, half + OVERSHOOT], q, 0.0, T=40)


def _median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def bench_touch(touches: int = 300, seed: int = 0, progress=None) -> list[dict]:
    """Touches per second of a typical poke per scene: the fast touch (the default,
    conservative advancement through free space) and the fully stepped one
    (``physics="dynamic"``) on the same touches in the same process, with their ratio;
    and the dynamic touch's time over raw ``mj_step``.

    Each touch hits the object at a random offset inside the prior box (noise as in the
    envs' defaults; both touches of an offset get the same noise draws). The raw
    baseline replays, in the same process, the dynamic touch's MuJoCo steps from the
    same start states with ``mj_step`` alone.
    """
    from nbt_envs.sim.touch import TouchConfig

    rows = []
    state_kind = mujoco.mjtState.mjSTATE_INTEGRATION
    for name, spec in bench_scenes_of_tasks():
        scene = Scene.build(name)
        fast = Toucher(scene)
        dynamic = Toucher(scene, TouchConfig(physics="dynamic"))
        action = typical_poke(scene, spec)
        rng = np.random.default_rng(seed)
        noise = SensorNoise(alpha=0.01, beta=0.05, sigma_p=0.001, sigma_n=0.05)
        half = np.array(spec.half_width)
        offsets = rng.uniform(-half, half, (touches, 3))
        seeds = rng.integers(1 << 32, size=touches)
        m, d = scene.model, scene.data
        fast.execute(action, noise, rng)       # warm-up (plan cache, allocations)
        dynamic.execute(action, noise, rng)
        t_touch = {"fast": 0.0, "dynamic": 0.0}
        nsteps = {"fast": [], "dynamic": []}
        for off, s in zip(offsets, seeds, strict=True):
            for key, toucher in (("fast", fast), ("dynamic", dynamic)):
                scene.set_object_offset(off)
                r_rng = np.random.default_rng(int(s))
                t = time.perf_counter()
                r = toucher.execute(action, noise, r_rng)
                t_touch[key] += time.perf_counter() - t
                nsteps[key].append(r.physics_steps)
            if progress:
                progress()
        # Raw physics: the dynamic touches' step counts from the same start states.
        nsub = dynamic.steps_per_segment(action)
        v = (action.positions[1] - action.positions[0]) / (nsub[0] * m.opt.timestep)
        state = np.empty(mujoco.mj_stateSize(m, state_kind))
        t_raw = 0.0
        for off, n in zip(offsets, nsteps["dynamic"], strict=True):
            scene.set_object_offset(off)
            dynamic.hand.place(d, action.positions[0], action.quat, action.openings[0], v)
            mujoco.mj_forward(m, d)
            mujoco.mj_getState(m, d, state, state_kind)
            t = time.perf_counter()
            mujoco.mj_setState(m, d, state, state_kind)
            mujoco.mj_step(m, d, n)
            t_raw += time.perf_counter() - t
        rows.append({
            "scene": scene.name,
            "touches_per_s": touches / t_touch["fast"],
            "ms_per_touch": 1e3 * t_touch["fast"] / touches,
            "steps_per_touch": float(np.mean(nsteps["fast"])),
            "dynamic_touches_per_s": touches / t_touch["dynamic"],
            "speedup": t_touch["dynamic"] / t_touch["fast"],
            "dynamic_steps_per_touch": float(np.mean(nsteps["dynamic"])),
            "us_per_mj_step": 1e6 * t_raw / max(1, sum(nsteps["dynamic"])),
            "ratio_to_mj_step": t_touch["dynamic"] / t_raw,
            "warnings": int(d.warning.number.sum()),
        })
    return rows


def bench_scenes(repeats: int = 20) -> list[dict]:
    """Time to build a screwdriver radius variant: MjSpec (used) vs dm_control.mjcf."""
    radii = np.linspace(*scene_parameter("screwdriver").range, repeats)
    it = iter(np.tile(radii, 3))
    spec_t = _median_time(lambda: build_spec("screwdriver", next(it)).compile(), repeats)
    rows = [{"composer": "mujoco.MjSpec (used)", "ms_per_variant": 1e3 * spec_t}]
    try:
        from dm_control import mjcf  # optional: only to justify the choice
    except ImportError:
        rows.append({"composer": "dm_control.mjcf", "ms_per_variant": float("nan"),
                     "note": "not installed (pip install dm-control)"})
    else:
        from nbt_envs.world.scenes import scene_path

        root = mjcf.from_path(str(scene_path("screwdriver")))

        def variant():
            r = float(next(it))
            root.find("geom", "handle").size = [r]
            root.find("body", "object").pos = [0.0, 0.0, 0.75 + r]
            mujoco.MjModel.from_xml_string(root.to_xml_string(), root.get_assets())

        rows.append({"composer": "dm_control.mjcf",
                     "ms_per_variant": 1e3 * _median_time(variant, repeats)})
    for name, _ in bench_scenes_of_tasks():
        rows.append({"composer": f"build {name} (Scene.build, incl. settling)",
                     "ms_per_variant": 1e3 * _median_time(lambda name=name: Scene.build(name), 5)})
    return rows


def bench_envs(steps: int = 60, seed: int = 0, progress=None) -> list[dict]:
    """Per task (default generated candidates, default noise): the one-time precompute
    (grid, candidates, first contact of every candidate for every cell) cold and read
    back from the disk cache (both in a temporary cache directory), and the medians of
    ``env.step`` and of the belief update alone (likelihood + Bayes update), over
    ``steps`` random touches; and Gymnasium's ``benchmark_step`` (3 s of uniformly
    sampled actions, masked ones included); and the median ``env.step`` of the same task
    made with ``continuous=True`` over ``steps`` uniform random actions, with its ratio to
    the discrete step (:func:`continuous_step_ms`). The compiled kernels are loaded first (a
    small configuration, its paper candidates on a 1 cm grid, made, reset and stepped once):
    the cold column is the tables' precompute, not numba compiling the kernels, which a
    fresh install pays once (numba keeps them on disk)."""
    import os
    import tempfile

    import gymnasium as gym

    from nbt_envs.model.precompute import clear_tables

    rows = []
    saved_env = os.environ.get("NBT_ENVS_CACHE")
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["NBT_ENVS_CACHE"] = tmp
        warm = gym.make(task.benchmark_tasks()[0].id, action_set="paper", grid_spacing=0.01)
        warm.reset(seed=seed)
        warm.step(0)
        clear_tables()
    for env_id in (t.id for t in task.benchmark_tasks()):
        with tempfile.TemporaryDirectory() as tmp:
            os.environ["NBT_ENVS_CACHE"] = tmp       # cold: nothing cached yet
            clear_tables()
            t = time.perf_counter()
            gym.make(env_id)
            t_pre = time.perf_counter() - t
            clear_tables()                           # warm: read back from disk
            t = time.perf_counter()
            env = gym.make(env_id).unwrapped
            t_disk = time.perf_counter() - t
        if saved_env is None:
            os.environ.pop("NBT_ENVS_CACHE", None)
        else:
            os.environ["NBT_ENVS_CACHE"] = saved_env
        rng = np.random.default_rng(seed)
        step_t, update_t = [], []
        _, info = env.reset(seed=seed)
        while len(step_t) < steps:
            allowed = np.flatnonzero(info["action_mask"])
            a = int(rng.choice(allowed))
            t = time.perf_counter()
            _, _, term, trunc, info = env.step(a)
            step_t.append(time.perf_counter() - t)
            z = env.last_reading.measurement()
            saved = env.belief.log, env.belief.probs
            t = time.perf_counter()
            env.inference.update(env.belief, a, z)
            update_t.append(time.perf_counter() - t)
            env.belief.assign(*saved)      # as it was after the step
            if progress is not None:
                progress(1)
            if term or trunc:
                _obs, info = env.reset(seed=int(rng.integers(1 << 30)))
        # Gymnasium's own benchmark: uniformly sampled actions (masked ones included: a
        # masked action is a documented no-op), resets when an episode ends.
        from gymnasium.utils.performance import benchmark_step

        env.action_space.seed(seed)
        gym_rate = benchmark_step(env, target_duration=3, seed=seed)
        step_ms = 1e3 * statistics.median(step_t)
        cont_ms = continuous_step_ms(env_id, steps, seed, progress)
        rows.append({
            "env": env_id, "cells": int(env.belief.n_cells), "candidates": len(env.candidates),
            "precompute_s": t_pre, "from_disk_s": t_disk, "step_ms": step_ms,
            "update_ms": 1e3 * statistics.median(update_t),
            "gym_steps_per_s": gym_rate,
            "continuous_step_ms": cont_ms, "continuous_ratio": cont_ms / step_ms,
        })
    return rows


def continuous_step_ms(env_id: str, steps: int = 60, seed: int = 0, progress=None) -> float:
    """The median ``env.step`` (ms) of ``env_id`` made with ``continuous=True`` over
    ``steps`` actions drawn uniformly from its ``Box`` (a seeded generator), resetting when
    an episode ends: each touch's model is computed on demand unless the pose cache holds
    it (:class:`nbt_envs.model.ondemand.TouchModels`), which random touches rarely do."""
    import gymnasium as gym

    env = gym.make(env_id, continuous=True).unwrapped
    rng = np.random.default_rng(seed)
    times = []
    env.reset(seed=seed)
    while len(times) < steps:
        a = rng.uniform(-1.0, 1.0, env.action_space.shape)
        t = time.perf_counter()
        _, _, term, trunc, _ = env.step(a)
        times.append(time.perf_counter() - t)
        if progress is not None:
            progress(1)
        if term or trunc:
            env.reset(seed=int(rng.integers(1 << 30)))
    env.close()
    return 1e3 * statistics.median(times)


def bench_decide(repeats: int = 30, seed: int = 0, progress=None) -> list[dict]:
    """Decision latency of NBT per task: scoring all K candidates (exact IG of the contact
    outcome, and of the whole reading, ``--reading whole``) on the default
    belief after the per-episode precompute, median over ``repeats``; and, in the same
    process, one numpy pass (sum) over a float64 array of cells x K, the memory-bound
    limit, with the ratio of the contact IG's time to it. NBT's whole decision on the
    update's information (its default, :class:`baselines.agents.nbt.NBTAgent`, sampled on its
    shortlist) at the prior and after its first two touches (median of ``min(repeats,
    3)`` each). Beside them the planner's whole
    decision (:class:`baselines.agents.planning.PlannerAgent`, two touches ahead) on the same
    belief, the broadest it sees in an episode (median of ``min(repeats, 5)``); and
    continuous NBT's (:class:`baselines.agents.nbt.ContinuousNBTAgent`, on the env made with
    ``continuous=True``) at the prior and after its first two touches (median of
    ``min(repeats, 3)`` each)."""
    import gymnasium as gym

    from baselines.agents.nbt import ContinuousNBTAgent, NBTAgent
    from baselines.agents.planning import PlannerAgent
    from nbt_envs.model.information import InformationGain

    rows = []
    for env_id in (t.id for t in task.benchmark_tasks()):
        env = gym.make(env_id).unwrapped
        env.reset(seed=seed)
        ig = InformationGain(env.inference)
        ig.scores(env.belief)                         # warm-up (compiled code loaded)
        score_ms = 1e3 * _median_time(lambda ig=ig, b=env.belief: ig.scores(b), repeats)
        whole = InformationGain(env.inference, tactile=True)
        whole.scores(env.belief)
        whole_ms = 1e3 * _median_time(lambda ig=whole, b=env.belief: ig.scores(b), repeats)
        planner = PlannerAgent(env)
        planner.act()
        plan_ms = 1e3 * _median_time(planner.act, min(repeats, 5))
        block = np.random.default_rng(seed).random((len(env.candidates), env.belief.n_cells))
        block.sum()
        sum_ms = 1e3 * _median_time(block.sum, repeats)
        nbt = NBTAgent(env, seed=seed, reading="update")
        sampled_prior_ms = 1e3 * _median_time(nbt.act, min(repeats, 3))
        walk = gym.make(env_id).unwrapped
        walk.reset(seed=seed)
        walker = NBTAgent(walk, seed=seed, reading="update")
        for _ in range(2):
            if any(walk.step(walker.act())[2:4]):
                break
        sampled_later_ms = 1e3 * _median_time(walker.act, min(repeats, 3))
        cont = gym.make(env_id, continuous=True).unwrapped
        cont.reset(seed=seed)
        agent = ContinuousNBTAgent(cont, seed=seed)
        prior_ms = 1e3 * _median_time(agent.act, min(repeats, 3))
        for _ in range(2):                  # (a door may resolve in two: its last belief)
            if any(cont.step(agent.act())[2:4]):
                break
        later_ms = 1e3 * _median_time(agent.act, min(repeats, 3))
        rows.append({"env": env_id, "cells": int(env.belief.n_cells),
                     "candidates": len(env.candidates), "score_ms": score_ms,
                     "whole_reading_ms": whole_ms, "planner_ms": plan_ms,
                     "sum_pass_ms": sum_ms, "ratio": score_ms / sum_ms,
                     "sampled_prior_ms": sampled_prior_ms,
                     "sampled_later_ms": sampled_later_ms,
                     "continuous_prior_ms": prior_ms, "continuous_later_ms": later_ms})
        if progress is not None:
            progress(1)
    return rows
