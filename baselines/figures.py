"""``nbt-bench figures``: the papers' results, reproduced (numbers first, then plots).

Each ``compute_*`` function returns plain numbers (tested); :func:`make_figures` runs
them, writes the PNGs and ``figures.json``.
"""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np

import nbt_envs  # noqa: F401  (registers the ids)
from baselines.nbt import NBTAgent
from nbt_envs.information import InformationGain

MUG_PRIOR_MM = 5.0
"""Position prior of the mug/cup figure: uniform +/-5 mm, the vessel already localized
by vision (the papers' setting: the handle is out of view, the body is seen)."""


def compute_mug_cup(prior_mm: float = MUG_PRIOR_MM) -> dict:
    """Paper Fig. 10d / thesis 4.19 (IG of the 3 actions) and Fig. 11 / thesis 4.20
    (model probability along each action under null contacts), uniform P(M)."""
    env = gym.make("nbt_envs/MugCup-v0", action_set="paper").unwrapped
    out = {"actions": [c.name for c in env.candidates], "prior_half_width_mm": prior_mm}
    for label, half in (("localized", prior_mm / 1000), ("default", None)):
        options = None if half is None else {"prior": {"kind": "uniform",
                                                       "half_width": [half] * 3}}
        env.reset(seed=0, options=options)
        ig = InformationGain(env.inference)
        whole = InformationGain(env.inference, tactile=True)
        b = env.belief
        out[label] = {
            "ig_bits": ig.scores(b).tolist(),
            "class_ig_bits": [ig.model_information_gain(a, b) for a in range(3)],
            "whole_ig_bits": whole.scores(b).tolist(),
            "whole_class_ig_bits": [whole.model_information_gain(a, b) for a in range(3)],
            "p_cup_null": [ig.null_model_probabilities(a, b)[:, 1].tolist() for a in range(3)],
        }
    return out


def compute_screwdriver(order=(0, 2, 1), radius_bin: int = 6, seeds=range(20)) -> dict:
    """Paper Fig. 8c (IG of the 3 actions on the prior) and Fig. 8d (covariance, the sum
    of its eigenvalues, after each executed action). The actions run in the order top,
    cage, pinch: the cage places the table, and the pinch, which closes just above the
    highest table the belief holds, then closes on the handle. The figure shows the first
    seed (of
    ``seeds``) whose three readings are all real contacts (no false positive: those are
    handled, but hide the paper's point); the seed is in the result."""
    env = gym.make("nbt_envs/Screwdriver-v0", action_set="paper").unwrapped
    truth = {"position": [0.004, -0.006, 0.003], "model": radius_bin}
    for seed in seeds:
        env.reset(seed=seed, options={"true_state": truth})
        real = True
        for a in order:
            _, _, term, trunc, info = env.step(a)
            r = env.last_reading
            real &= bool(info["action_valid"]) and bool(np.any(r.touched_geoms >= 0))
            if term or trunc:
                break
        if real:
            break
    env.reset(seed=seed, options={"true_state": truth})
    ig = InformationGain(env.inference)
    whole = InformationGain(env.inference, tactile=True)
    b = env.belief
    out = {"actions": [c.name for c in env.candidates], "ig_bits": ig.scores(b).tolist(),
           "radius_ig_bits": [ig.model_information_gain(a, b) for a in range(3)],
           "whole_ig_bits": whole.scores(b).tolist(),
           "whole_radius_ig_bits": [whole.model_information_gain(a, b) for a in range(3)],
           "true_radius_mm": 1000 * env.spec_task.parameter.values[radius_bin],
           "seed": int(seed),
           "order": [env.candidates[a].name for a in order], "executed": [],
           "trace_cov_mm2": [float(1e6 * np.trace(env.belief.covariance()))],
           "variance_mm2": [(1e6 * np.diag(env.belief.covariance())).tolist()]}
    for a in order:
        _, _, term, trunc, info = env.step(a)
        out["executed"].append(bool(info["action_valid"]))
        out["trace_cov_mm2"].append(float(1e6 * np.trace(env.belief.covariance())))
        out["variance_mm2"].append((1e6 * np.diag(env.belief.covariance())).tolist())
        if term or trunc:
            break
    out["radius_mm"] = 1000 * info["estimate"]["radius"]
    out["radius_error_mm"] = info["radius_error_mm"]
    out["error_mm"] = info["error_mm"]
    return out


def _diagonal_prior(env, std_long: float, std_short: float) -> np.ndarray:
    # A Gaussian elongated along the z-y diagonal (y and z correlated), as in Fig. 7c-d.
    pts = env.inference.points
    u = np.array([0.0, 1.0, 1.0]) / np.sqrt(2)
    along = pts @ u
    across = pts - along[:, None] * u
    logp = -0.5 * (along / std_long) ** 2 - 0.5 * (across ** 2).sum(axis=1) / std_short ** 2
    p = np.exp(logp - logp.max())
    return p.reshape(env.n_models, *(len(a) for a in env.inference.axes))


def compute_door(seed: int = 0) -> dict:
    """Paper Fig. 7 (best action for priors diffuse along z, y and the z-y diagonal) and
    Fig. 12 (an NBT episode from the uniform prior: the uncertainty after each touch
    against the threshold; the belief marginalised over x)."""
    out = {"priors": {}}
    for action_set in ("paper", "generated"):
        env = gym.make("nbt_envs/DoorHandle-v0", action_set=action_set).unwrapped
        ig = InformationGain(env.inference)
        whole = InformationGain(env.inference, tactile=True)
        priors = {
            "diffuse_z": {"kind": "gaussian", "mean": [0, 0, 0], "std": [0.003, 0.003, 0.02]},
            "diffuse_y": {"kind": "gaussian", "mean": [0, 0, 0], "std": [0.003, 0.02, 0.003]},
            "diffuse_zy": {"kind": "array", "probabilities": _diagonal_prior(env, 0.02, 0.003)},
        }
        for name, prior in priors.items():
            env.reset(seed=0, options={"prior": prior, "true_state": {"position": [0, 0, 0]}})
            s = np.where(env.action_masks(), ig.scores(env.belief), -np.inf)
            best = int(np.argmax(s))
            row = out["priors"].setdefault(name, {})
            w = np.where(env.action_masks(), whole.scores(env.belief), 0.0)
            row[action_set] = {"best": env.candidates[best].name,
                               "best_direction": env.candidates[best].direction.tolist(),
                               "ig_bits": [float(x) for x in np.where(np.isfinite(s), s, 0)],
                               "whole_best": env.candidates[int(np.argmax(
                                   np.where(env.action_masks(), w, -np.inf)))].name,
                               "whole_ig_bits": w.tolist()}
            if action_set == "paper":
                row["paper_actions"] = [c.name for c in env.candidates]
                row["yz_marginal"] = env.belief.position_marginal().sum(axis=0).tolist()
    env = gym.make("nbt_envs/DoorHandle-v0")
    agent = NBTAgent(env)
    obs, info = env.reset(seed=seed)
    base = env.unwrapped
    episode = {"threshold_trace_mm2": 1e6 * base.threshold ** 2, "actions": [],
               "trace_cov_mm2": [float(1e6 * np.trace(base.belief.covariance()))],
               "yz_marginals": [base.belief.position_marginal().sum(axis=0).tolist()],
               "true_position_mm": (1000 * info["true_state"]["position"]).tolist()}
    done = False
    while not done:
        a = agent.act(obs, info)
        obs, _, term, trunc, info = env.step(a)
        episode["actions"].append(base.candidates[a].name)
        episode["trace_cov_mm2"].append(float(1e6 * np.trace(base.belief.covariance())))
        episode["yz_marginals"].append(base.belief.position_marginal().sum(axis=0).tolist())
        done = term or trunc
    episode.update(terminated=bool(term), touches=info["touches"], error_mm=info["error_mm"])
    episode["axes_mm"] = [(1000 * a).tolist() for a in base.inference.axes]
    out["episode"] = episode
    return out


def _plots(results: dict, out: Path) -> list[str]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []

    def save(fig, name):
        fig.tight_layout()
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        files.append(name)

    mug = results["mug_cup"]
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.5))
    x = np.arange(3)
    loc = mug["localized"]
    w = 0.2
    ax[0].bar(x - 1.5 * w, loc["ig_bits"], w, label="joint IG, contact")
    ax[0].bar(x - 0.5 * w, loc["whole_ig_bits"], w, label="joint IG, whole reading")
    ax[0].bar(x + 0.5 * w, loc["class_ig_bits"], w, label="class IG, contact")
    ax[0].bar(x + 1.5 * w, loc["whole_class_ig_bits"], w, label="class IG, whole reading")
    ax[0].set_xticks(x, mug["actions"])
    ax[0].set_ylabel("expected information gain [bits]")
    ax[0].set_title(f"Mug/cup, prior +/-{mug['prior_half_width_mm']:.0f} mm (Fig. 10d)")
    ax[0].legend(fontsize=8)
    for a, name in enumerate(mug["actions"]):
        p = np.array(loc["p_cup_null"][a])
        ax[1].plot(p, label=f"{name}: P(cup)")
        ax[1].plot(1 - p, "--", label=f"{name}: P(mug)")
    ax[1].set_xlabel("step of the action (null contacts so far)")
    ax[1].set_ylabel("model probability")
    ax[1].set_title("Model probability along each action (Fig. 11)")
    ax[1].legend(fontsize=7)
    save(fig, "mug_cup.png")

    sd = results["screwdriver"]
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.5))
    ax[0].bar(np.arange(3) - 0.2, sd["ig_bits"], 0.4, label="contact")
    ax[0].bar(np.arange(3) + 0.2, sd["whole_ig_bits"], 0.4, label="whole reading")
    ax[0].legend(fontsize=7)
    ax[0].set_xticks(np.arange(3), sd["actions"])
    ax[0].set_ylabel("expected information gain [bits]")
    ax[0].set_title("Screwdriver, prior (Fig. 8c)")
    var = np.array(sd["variance_mm2"])
    steps = np.arange(len(var))
    ax[1].plot(steps, sd["trace_cov_mm2"], "k-o", label="sum of eigenvalues")
    for i, axis in enumerate("xyz"):
        ax[1].plot(steps, var[:, i], "--", label=f"var {axis}")
    ax[1].set_xticks(steps, ["prior", *sd["order"][:len(steps) - 1]])
    ax[1].set_yscale("log")
    ax[1].set_ylabel("[mm^2]")
    ax[1].set_title(f"Covariance after each action; r = {sd['radius_mm']:.1f} mm "
                    f"(true {sd['true_radius_mm']:.0f})")
    ax[1].legend(fontsize=7)
    save(fig, "screwdriver.png")

    door = results["door"]
    ep = door["episode"]
    names = list(door["priors"])
    fig, ax = plt.subplots(1, len(names), figsize=(10, 3.2))
    y, z = ep["axes_mm"][1], ep["axes_mm"][2]
    for i, name in enumerate(names):
        row = door["priors"][name]
        ax[i].imshow(np.array(row["yz_marginal"]).T, origin="lower", cmap="jet",
                     extent=[y[0], y[-1], z[0], z[-1]])
        ax[i].set_title(f"{name}: best paper action\n{row['paper']['best']}; generated: "
                        f"{row['generated']['best'][:22]}", fontsize=8)
        ax[i].set_xlabel("y [mm]")
        ax[i].set_ylabel("z [mm]")
    save(fig, "door_priors.png")

    n = len(ep["yz_marginals"])
    fig, ax = plt.subplots(1, n + 1, figsize=(3 * (n + 1), 3))
    for i in range(n):
        ax[i].imshow(np.array(ep["yz_marginals"][i]).T, origin="lower", cmap="jet",
                     extent=[y[0], y[-1], z[0], z[-1]])
        ax[i].set_title("prior" if i == 0 else f"after {ep['actions'][i - 1][:18]}",
                        fontsize=8)
        ax[i].set_xlabel("y [mm]")
    ax[n].semilogy(ep["trace_cov_mm2"], "k-o", label="sum of eigenvalues")
    ax[n].axhline(ep["threshold_trace_mm2"], color="b", label="threshold")
    ax[n].set_xlabel("touch")
    ax[n].set_ylabel("[mm^2]")
    ax[n].legend(fontsize=7)
    ax[n].set_title("Uncertainty (Fig. 12)", fontsize=9)
    save(fig, "door_episode.png")
    return files


def make_figures(out: str | Path, progress=None) -> dict:
    """Compute every figure's numbers, write ``figures.json`` and the PNGs into ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    results = {}
    for name, fn in (("mug_cup", compute_mug_cup), ("screwdriver", compute_screwdriver),
                     ("door", compute_door)):
        results[name] = fn()
        if progress is not None:
            progress(1)
    (out / "figures.json").write_text(json.dumps(results, indent=1))
    results["files"] = ["figures.json", *_plots(results, out)]
    return results
