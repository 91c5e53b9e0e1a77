"""``nbt-bench diagnose``: does the belief's measurement model keep the truth?

* ``tactile``: over simulated touches from random states of the prior, the share of
  real contacts (a flagged surface touching the object) where the true cell's tactile
  factor (Eqs. 10-11) is at its floor: the model could not explain a reading the
  simulator produced.
* ``truth``: over NBT episodes, the share whose true cell ends in the posterior's far
  tail (less mass below it than a small quantile): the belief is confident and wrong.
* ``motion``: how far each touch moves the object (its actual pose, before and after),
  under NBT and under random touches: DESIGN.md's limit is 1 mm.
* ``calibration``: the information NBT's touches were promised against what the update
  delivered (:mod:`baselines.jobs.calibration`).
* ``physics``: the fast touch (conservative advancement through free space) against
  the fully stepped one, MuJoCo itself the reference (:func:`physics_agreement`).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from nbt_envs.envs import task
from nbt_envs.envs.base import as_touch_env
from nbt_envs.world.sensors import Measurement

TAIL = 1e-6
"""The posterior quantile below which a true cell counts as lost."""


def true_cell(env) -> int:
    """The flat joint index of the cell holding the true state."""
    base = as_touch_env(env)
    inf = base.inference
    idx = [int(np.argmin(np.abs(a - v))) for a, v in zip(inf.axes, base.true_position,
                                                          strict=True)]
    return int(np.ravel_multi_index((base.true_model, *idx), inf.shape))


def tactile_floor_share(env_id: str, touches: int = 300, seed: int = 0,
                        progress=None) -> dict:
    """Random unmasked touches from random prior states (a new state every few touches):
    per real contact of a flagged surface, whether the true cell's tactile factor is at
    the floor (within a relative 1e-9)."""
    env = gym.make(env_id).unwrapped
    rng = np.random.default_rng(seed)
    floor = np.exp(env.inference.measurement.tactile_floor)
    contacts = at_floor = 0
    log_ratio = []
    _, info = env.reset(seed=seed)
    done = 0
    while done < touches:
        allowed = np.flatnonzero(info["action_mask"])
        a = int(rng.choice(allowed))
        _, _, term, trunc, info = env.step(a)
        done += 1
        if progress is not None:
            progress(1)
        r = env.last_reading
        if r.stopped and not r.start_blocked:
            z = r.measurement()
            c = true_cell(env)
            flagged = np.flatnonzero(r.contact)
            for j, s in enumerate(flagged):
                if r.touched_geoms[s] < 0:
                    continue            # a false positive: no surface to explain
                one = Measurement(z.stop_index, True, z.points[j:j + 1], z.normals[j:j + 1])
                R, _ = env.inference.tactile_factor(one)
                contacts += 1
                at_floor += bool(R[c] <= floor * (1 + 1e-9))
                log_ratio.append(float(np.log(R[c] / floor)))
        if term or trunc or done % 4 == 0:
            _, info = env.reset(seed=int(rng.integers(1 << 31)))
    return {"env": env_id, "touches": touches, "contacts": contacts,
            "at_floor": at_floor, "at_floor_share": at_floor / max(contacts, 1),
            "median_log_ratio": float(np.median(log_ratio)) if log_ratio else float("nan")}


def truth_in_tail_share(env_id: str, episodes: int = 50, seed: int = 0,
                        progress=None) -> dict:
    """NBT episodes (seeds ``seed``...): the share whose true cell ends with less posterior
    mass below its own probability than :data:`TAIL`."""
    from baselines.agents.nbt import NBTAgent
    from nbt_envs.envs.metrics import run_episode

    env = gym.make(env_id)
    base = env.unwrapped
    agent = NBTAgent(env)
    lost = 0
    masses = []
    for i in range(episodes):
        run_episode(env, agent, seed + i)
        p = base.belief.probs.ravel()
        below = float(p[p < p[true_cell(env)]].sum())
        masses.append(below)
        lost += below < TAIL
        if progress is not None:
            progress(1)
    return {"env": env_id, "episodes": episodes, "lost": lost, "lost_share": lost / episodes,
            "min_mass_below": float(min(masses))}


MOTION_LIMIT_MM = 1.0
"""DESIGN.md section 2: a touch must not displace a free object by more than this."""


def touch_motion(env_id: str, episodes: int = 50, seed: int = 0, progress=None,
                 reading: str | None = None) -> list[dict]:
    """Per agent (NBT, random): how far (mm) each touch moved the object, over
    ``episodes`` episodes (seeds ``seed``...; random touches run to ``max_touches``), and
    the RMS displacement per axis (Eq. 1's diffusion is calibrated from it). ``reading``:
    what NBT scores (:class:`baselines.agents.nbt.NBTAgent`; None: its default)."""
    from baselines.agents.nbt import NBTAgent

    env = gym.make(env_id)
    base = env.unwrapped
    rows = []
    for name in ("nbt", "random"):
        rng = np.random.default_rng(seed)
        agent = NBTAgent(env, reading=reading) if name == "nbt" else None
        moved = []
        for i in range(episodes):
            obs, info = env.reset(seed=seed + i)
            done = False
            while not done:
                a = (agent.act(obs, info) if agent is not None
                     else int(rng.choice(np.flatnonzero(info["action_mask"]))))
                before = info["true_state"]["position"].copy()
                obs, _, term, trunc, info = env.step(a)
                done = term or trunc
                if info["action_valid"]:
                    moved.append(1e3 * (info["true_state"]["position"] - before))
            if progress is not None:
                progress(1)
        v = np.array(moved).reshape(-1, 3)
        m = np.linalg.norm(v, axis=1)
        rms = np.sqrt((v ** 2).mean(axis=0))
        rows.append({"env": env_id, "agent": name, "touches": len(m),
                     "rms_xyz_mm": " / ".join(f"{r:.3f}" for r in rms),
                     "median_mm": float(np.median(m)), "p99_mm": float(np.percentile(m, 99)),
                     "max_mm": float(m.max()), "over_limit": int((m > MOTION_LIMIT_MM).sum())})
    base.close()
    return rows


PERTURBATION = 1e-9
"""Offset (m) of the reference's twin: how far MuJoCo's own outcome moves for a
nanometre, the floor any comparison of two simulations sits on."""


def physics_agreement(env_id: str, touches: int = 1000, seed: int = 0, progress=None,
                      run: int = 5) -> dict:
    """The fast touch (``physics="fast"``) against the dynamic one (every MuJoCo step), on
    twin scenes from the same states with the same noise draws: the env's candidates at
    their prior aim, in runs of ``run`` touches from a random offset in the prior box (the
    object left where the touches put it, so later touches of a run start with it
    moving, as in an episode), the task's model drawn by its prior. Beside it, the same
    comparison between the dynamic touch and a twin whose object starts
    :data:`PERTURBATION` away: MuJoCo's own sensitivity (a contact point at a tie between
    two geoms, say, flips either way).

    Returns, for fast and for the perturbed twin against the dynamic touch: the share of
    touches with the same stop step; over the contacts both read (same stop), the share
    whose reported points agree within the sensor's ``sigma_p`` and normals within
    ``sigma_n`` (rad), and the largest point difference (mm); the object's displacement
    per touch (median, mm), the largest paired difference (mm) and the two-sample
    Kolmogorov-Smirnov p-value of the displacements on a 1 um lattice (finer is the
    solver's rounding); MuJoCo steps per touch; and the MuJoCo warnings raised."""
    env = gym.make(env_id).unwrapped
    spec = env.spec_task
    sigma_p, sigma_n = env.noise.sigma_p, env.noise.sigma_n
    worlds, touchers = _twin_scenes(spec)
    cands = env.candidates
    rng = np.random.default_rng(seed)
    half = np.asarray(spec.half_width)
    prior = None if spec.model_prior is None else np.asarray(spec.model_prior, float)
    same, agree, compared, worst = [0, 0], [0, 0], [0, 0], [0.0, 0.0]
    moved, steps = ([], [], []), ([], [], [])
    for i in range(touches):
        if i % run == 0:
            m = int(rng.choice(len(worlds), p=None if prior is None else prior / prior.sum()))
            offset = rng.uniform(-half, half)
            for j, scene in enumerate(worlds[m]):
                scene.set_object_offset(offset + [PERTURBATION if j == 2 else 0.0, 0.0, 0.0])
        action = cands[int(rng.integers(len(cands)))]
        noise_seed = int(rng.integers(1 << 32))
        out = []
        for j, (scene, toucher) in enumerate(zip(worlds[m], touchers[m], strict=True)):
            before = scene.object_position()
            r = toucher.execute(action, env.noise, np.random.default_rng(noise_seed))
            moved[j].append(1e3 * float(np.linalg.norm(scene.object_position() - before)))
            steps[j].append(r.physics_steps)
            out.append(r)
        _tally(out, sigma_p, sigma_n, same, agree, compared, worst)
        if progress is not None:
            progress(1)
    warnings = sum(int(s.data.warning.number.sum()) for w in worlds for s in w)
    env.close()
    return _agreement_row(env_id, touches, warnings, moved, steps,
                          (same, agree, compared, worst))


def _twin_scenes(spec) -> tuple[list, list]:
    """Per model of the task, three twin scenes and their touchers: the reference (every
    MuJoCo step), the fast touch, and the perturbed twin (every step too)."""
    from nbt_envs.sim.touch import TouchConfig, Toucher
    from nbt_envs.world.scenes import Scene

    physics = ("dynamic", "fast", "dynamic")        # the reference, fast, perturbed
    worlds = [[Scene.build(name, value) for _ in physics] for name, value in spec.scenes]
    touchers = [[Toucher(sc, TouchConfig(physics=p)) for sc, p in zip(w, physics, strict=True)]
                for w in worlds]
    return worlds, touchers


def _tally(readings: list, sigma_p: float, sigma_n: float, same: list, agree: list,
           compared: list, worst: list) -> None:
    """Add one touch's twin ``readings`` (the reference first) to the counts of
    :func:`physics_agreement`, per twin: the same stop step, the contacts both read, those
    of them that agree within ``sigma_p`` and ``sigma_n``, and the largest point difference
    (mm)."""
    ref = readings[0]
    for j, r in enumerate(readings[1:]):
        if r.stop_index != ref.stop_index:
            continue
        same[j] += 1
        for s in np.flatnonzero(r.contact * ref.contact):
            compared[j] += 1
            dp = float(np.linalg.norm(r.position[s] - ref.position[s]))
            c = float(np.clip(r.normal[s] @ ref.normal[s], -1.0, 1.0))
            agree[j] += dp <= sigma_p and np.arccos(c) <= sigma_n
            worst[j] = max(worst[j], 1e3 * dp)


def _agreement_row(env_id: str, touches: int, warnings: int, moved: tuple, steps: tuple,
                   counts: tuple) -> dict:
    """:func:`physics_agreement`'s row from the displacements and MuJoCo steps of each twin
    (the reference, fast, perturbed) and the ``counts`` of :func:`_tally`."""
    from scipy.stats import ks_2samp

    same, agree, compared, worst = counts
    lattice = [np.round(np.asarray(v) * 1e3) for v in moved]      # 1 um
    row = {"env": env_id, "touches": touches,
           "moved_mm": float(np.median(moved[0])), "warnings": warnings,
           "steps_dynamic": float(np.mean(steps[0]))}
    for j, key in enumerate(("fast", "perturbed")):
        row.update({
            f"same_stop_{key}": same[j] / touches,
            f"contacts_{key}": compared[j],
            f"agree_{key}": agree[j] / max(compared[j], 1),
            f"max_point_mm_{key}": worst[j],
            f"moved_diff_mm_{key}": float(np.max(np.abs(np.subtract(moved[j + 1], moved[0])))),
            f"moved_ks_p_{key}": float(ks_2samp(lattice[j + 1], lattice[0]).pvalue)
            if np.any(lattice[j + 1] != lattice[0]) else 1.0,
            f"steps_{key}": float(np.mean(steps[j + 1]))})
    return row


WHATS = ("tactile", "truth", "motion", "calibration", "physics")
"""What ``nbt-bench diagnose`` measures."""


def diagnose(what: str, n: int, seed: int = 0, progress=None, out=None) -> list[dict]:
    """One row per benchmark task (two for ``motion``: NBT and random; two for
    ``calibration``: per IG, its files into ``out``)."""
    if what not in WHATS:
        raise ValueError(f"what must be one of {WHATS}, got {what!r}")
    if what == "motion":
        return [r for t in task.benchmark_tasks() for r in touch_motion(t.id, n, seed, progress)]
    if what == "calibration":
        from baselines.jobs.calibration import calibration
        return calibration(n, seed, out=out, progress=progress)
    fn = {"tactile": tactile_floor_share, "truth": truth_in_tail_share,
          "physics": physics_agreement}[what]
    return [fn(t.id, n, seed, progress) for t in task.benchmark_tasks()]
