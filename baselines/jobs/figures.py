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
from baselines.agents.nbt import NBTAgent
from nbt_envs.model.information import InformationGain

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


def _phantom(reading) -> bool:
    """The detector fired with no object contact (a false positive of the noise model)."""
    return bool(reading.stopped) and not bool(np.any(reading.touched_geoms >= 0))


SCREWDRIVER_PRIOR_STD_MM = 7.3
"""Fig. 8's prior: Gaussian, this std (mm) along x, y and z, uniform over the radius
bins: a summed variance of 3 x 7.3^2 = 160 mm^2, the 1.6e-4 m^2 where the paper's
Fig. 8d starts."""


def compute_screwdriver(radius_bin: int = 6, touches: int = 3, seeds=range(20),
                        prior_std_mm: float = SCREWDRIVER_PRIOR_STD_MM) -> dict:
    """Paper Fig. 8c (IG of the 3 actions on the prior) and Fig. 8d (covariance, the sum
    of its eigenvalues, after each touch): NBT chooses among the paper's three actions
    (top, pinch, cage), re-aimed at the belief after each touch, for ``touches`` touches
    (the paper's three), from a prior at the paper's scale (stated in the result). The
    figure shows the first of ``seeds`` whose touches read no false positive (those are
    handled, but hide the paper's point); the seed is in the result."""
    env = gym.make("nbt_envs/Screwdriver-v0", action_set="paper")
    base = env.unwrapped
    std = prior_std_mm / 1000
    prior = {"kind": "gaussian", "mean": [0.0, 0.0, 0.0], "std": [std] * 3}
    truth = {"position": [0.004, -0.006, 0.003], "model": radius_bin}
    seeds = list(seeds)
    if not seeds:
        raise ValueError("seeds must hold at least one seed")
    # NBT on the task's exact IG, as the paper's figure (README, "The figures").
    agent = NBTAgent(env, reading=base.spec_task.exact_reading)
    episodes = [_screwdriver_episode(env, agent, prior, truth, s, touches) for s in seeds]
    # The example: the first seed whose touches read no false positive.
    clean = [e for e in episodes if not any(e["phantom"])]
    out = dict(clean[0] if clean else episodes[0])
    out["over_seeds"] = _over_seeds(episodes, touches)
    out["example"] = (f"the first of seeds {min(seeds)}-{max(seeds)} whose touches read no "
                      "false positive" if clean else
                      f"seed {seeds[0]}: every one of seeds {min(seeds)}-{max(seeds)} read a "
                      "false positive")
    out["prior"] = {"kind": "gaussian", "std_mm": [prior_std_mm] * 3,
                    "radius": "uniform over the bins"}
    out["true_radius_mm"] = 1000 * base.spec_task.parameter.values[radius_bin]
    out["true_position_mm"] = [1000 * v for v in truth["position"]]
    return out


def _over_seeds(episodes: list[dict], touches: int) -> dict:
    """Fig. 8d over every seed: the summed variance after each touch (an episode that
    stopped earlier keeps its last value), its quartiles, and the episodes with a false
    positive."""
    trace = np.array([(e["trace_cov_mm2"] + e["trace_cov_mm2"][-1:] * touches)[:touches + 1]
                      for e in episodes])
    q = np.percentile(trace, [25, 50, 75], axis=0)
    return {"seeds": len(episodes), "phantom_episodes": int(sum(any(e["phantom"])
                                                                for e in episodes)),
            "trace_cov_mm2_q25": q[0].tolist(), "trace_cov_mm2_median": q[1].tolist(),
            "trace_cov_mm2_q75": q[2].tolist(),
            "radius_error_mm_median": float(np.median([e["radius_error_mm"]
                                                       for e in episodes]))}


def _screwdriver_episode(env, agent, prior, truth, seed, touches) -> dict:
    base = env.unwrapped
    obs, info = env.reset(seed=seed, options={"prior": prior, "true_state": truth})
    ig = InformationGain(base.inference)
    whole = InformationGain(base.inference, tactile=True)
    b = base.belief
    out = {"actions": [c.name for c in base.candidates], "ig_bits": ig.scores(b).tolist(),
           "radius_ig_bits": [ig.model_information_gain(a, b) for a in range(3)],
           "whole_ig_bits": whole.scores(b).tolist(),
           "whole_radius_ig_bits": [whole.model_information_gain(a, b) for a in range(3)],
           "seed": int(seed), "order": [], "executed": [], "phantom": [],
           "trace_cov_mm2": [float(1e6 * np.trace(b.covariance()))],
           "variance_mm2": [(1e6 * np.diag(b.covariance())).tolist()],
           "radius_mm_after": [1000 * info["estimate"]["radius"]]}
    for _ in range(touches):
        a = agent.act(obs, info)
        obs, _, term, trunc, info = env.step(a)
        out["order"].append(base.candidates[a].name)
        out["executed"].append(bool(info["action_valid"]))
        out["phantom"].append(_phantom(base.last_reading))
        out["trace_cov_mm2"].append(float(1e6 * np.trace(base.belief.covariance())))
        out["variance_mm2"].append((1e6 * np.diag(base.belief.covariance())).tolist())
        out["radius_mm_after"].append(1000 * info["estimate"]["radius"])
        if term or trunc:
            break
    out["radius_mm"] = 1000 * info["estimate"]["radius"]
    out["radius_error_mm"] = info["radius_error_mm"]
    out["error_mm"] = info["error_mm"]
    return out


def _diagonal_prior(env, std_long: float, std_short: float, sign: float = 1.0) -> np.ndarray:
    # A Gaussian elongated along a z-y diagonal (y and z correlated with ``sign``), as in
    # Fig. 7c-d.
    pts = env.inference.points
    u = np.array([0.0, 1.0, sign]) / np.sqrt(2)
    along = pts @ u
    across = pts - along[:, None] * u
    logp = -0.5 * (along / std_long) ** 2 - 0.5 * (across ** 2).sum(axis=1) / std_short ** 2
    p = np.exp(logp - logp.max())
    return p.reshape(env.n_models, *(len(a) for a in env.inference.axes))


DOOR_PRIOR_STD = (0.003, 0.02)
"""Fig. 7's priors: Gaussians with std 20 mm along the diffuse direction and 3 mm
across it (m)."""


def _door_fig7(env, ig, whole, action_set: str, out: dict) -> None:
    short, long = DOOR_PRIOR_STD
    priors = {
        "diffuse_z": {"kind": "gaussian", "mean": [0, 0, 0], "std": [short, short, long]},
        "diffuse_y": {"kind": "gaussian", "mean": [0, 0, 0], "std": [short, long, short]},
        "diffuse_zy": {"kind": "array", "probabilities": _diagonal_prior(env, long, short)},
        "diffuse_z_minus_y": {"kind": "array",
                              "probabilities": _diagonal_prior(env, long, short, -1.0)},
    }
    for name, prior in priors.items():
        options = {"prior": prior, "true_state": {"position": [0, 0, 0]}}
        env.reset(seed=0, options=options)
        mask = env.action_masks()
        s = np.where(mask, ig.scores(env.belief), -np.inf)
        best = int(np.argmax(s))
        w = np.where(mask, whole.scores(env.belief), 0.0)
        row = out["priors"].setdefault(name, {})
        res = {"best": env.candidates[best].name,
               "best_direction": env.candidates[best].direction.tolist(),
               "ig_bits": [float(x) for x in np.where(np.isfinite(s), s, 0)],
               "whole_best": env.candidates[int(np.argmax(np.where(mask, w, -np.inf)))].name,
               "whole_ig_bits": w.tolist()}
        if action_set == "paper":
            row["prior"] = ({k: v for k, v in prior.items()} if prior["kind"] != "array" else
                            {"kind": "gaussian along the diagonal (0, 1, "
                                     f"{1 if name == 'diffuse_zy' else -1})/sqrt(2)",
                             "std_along_mm": 1000 * long, "std_across_mm": 1000 * short})
            row["paper_actions"] = [c.name for c in env.candidates]
            row["yz_marginal"] = env.belief.position_marginal().sum(axis=0).tolist()
            before = float(1e6 * np.trace(env.belief.covariance()))
            for seed in range(20):     # the first seed whose touch reads a real contact
                env.reset(seed=seed, options=options)
                env.step(best)         # the chosen touch, the truth at the nominal pose
                if np.any(env.last_reading.touched_geoms >= 0):
                    break
            res["seed"] = seed
            res["contact"] = bool(np.any(env.last_reading.touched_geoms >= 0))
            res["trace_cov_mm2"] = [before, float(1e6 * np.trace(env.belief.covariance()))]
            row["posterior_yz_marginal"] = env.belief.position_marginal().sum(axis=0).tolist()
        row[action_set] = res


def _door_episode(action_set: str, seed: int) -> dict:
    env = gym.make("nbt_envs/DoorHandle-v0", action_set=action_set)
    agent = NBTAgent(env, reading=env.unwrapped.spec_task.exact_reading)   # the paper's
    obs, info = env.reset(seed=seed)
    base = env.unwrapped
    episode = {"action_set": action_set, "seed": int(seed), "prior": "uniform (the default)",
               "threshold_trace_mm2": 1e6 * base.threshold ** 2, "actions": [],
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
    return episode


def compute_door(seed: int = 0, seeds=range(20)) -> dict:
    """Paper Fig. 7 (the best action for priors diffuse along z, y and both z-y diagonals,
    and the posterior after that touch's contact, the handle at the nominal pose) and Fig.
    12 (NBT episodes from the uniform prior, with the paper's templates as in the paper
    and with the generated ones: the uncertainty after each touch against the threshold;
    the belief marginalised over x). The example episode is ``seed``'s (not chosen for its
    outcome); ``over_seeds`` holds every seed's touches beside it."""
    out = {"priors": {}}
    for action_set in ("paper", "generated"):
        env = gym.make("nbt_envs/DoorHandle-v0", action_set=action_set).unwrapped
        _door_fig7(env, InformationGain(env.inference),
                   InformationGain(env.inference, tactile=True), action_set, out)
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("seeds must hold at least one seed")
    out["over_seeds"] = {}
    for action_set, key in (("paper", "paper_episode"), ("generated", "episode")):
        eps = [_door_episode(action_set, s) for s in seeds]
        out[key] = eps[seeds.index(seed)] if seed in seeds else _door_episode(action_set, seed)
        out[key]["example"] = ("the first seed, not chosen for its outcome" if seed == seeds[0]
                               else "not chosen for its outcome")
        touches = [e["touches"] for e in eps]
        out["over_seeds"][action_set] = {
            "seeds": seeds, "touches": touches,
            "median_touches": float(np.median(touches)),
            "resolved": float(np.mean([e["terminated"] for e in eps]))}
    return out


def _wrap(text: str, width: int = 34) -> str:
    import textwrap
    return "\n".join(textwrap.wrap(text, width))


_MARKERS = ("o", "s", "^", "D", "v")      # the plots' markers and line styles
_STYLES = ("-", "--", ":", "-.")


def _plots(results: dict, out: Path) -> list[str]:
    """Every figure of ``results`` into ``out``, as PNG and PDF; the file names."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []

    def save(fig, name):
        fig.tight_layout()
        for ext in ("png", "pdf"):
            fig.savefig(out / f"{name}.{ext}", dpi=200)
            files.append(f"{name}.{ext}")
        plt.close(fig)

    save(_mug_cup_figure(results["mug_cup"]), "mug_cup")
    save(_screwdriver_figure(results["screwdriver"]), "screwdriver")
    door = results["door"]
    save(_door_priors_figure(door), "door_priors")
    for key, name in (("paper_episode", "door_episode_paper"), ("episode", "door_episode")):
        save(_door_episode_figure(door, door[key]), name)
    return files


def _belief_image(ax, marginal, y, z, title) -> None:
    """A belief's (y, z) marginal on ``ax``, with its colour bar."""
    im = ax.imshow(np.array(marginal).T, origin="lower", cmap="viridis", aspect="equal",
                   extent=[y[0], y[-1], z[0], z[-1]])
    ax.set_title(_wrap(title), fontsize=8)
    ax.set_xlabel("y offset [mm]")
    ax.set_ylabel("z offset [mm]")
    fig = ax.get_figure()
    fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04).set_label(
        "belief mass per (y, z) cell", fontsize=7)


def _mug_cup_figure(mug: dict):
    """Figs. 10d and 11: per prior, the IG of each paper action and P(cup) along it."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(10, 7.5))
    x = np.arange(3)
    w = 0.2
    bars = (("ig_bits", "joint IG, contact", ""), ("whole_ig_bits", "joint IG, whole reading",
                                                      "//"),
            ("class_ig_bits", "class IG, contact", ".."),
            ("whole_class_ig_bits", "class IG, whole reading", "xx"))
    for row, (label, title) in enumerate((
            ("localized", f"vessel localized to +/-{mug['prior_half_width_mm']:.0f} mm"),
            ("default", "the default prior (+/-30 mm)"))):
        d = mug[label]
        ax = axes[row, 0]
        for i, (key, name, hatch) in enumerate(bars):
            ax.bar(x + (i - 1.5) * w, d[key], w, label=name, hatch=hatch, edgecolor="k")
        ax.set_xticks(x, mug["actions"])
        ax.set_xlabel("paper action")
        ax.set_ylabel("expected information gain [bits]")
        ax.set_title(f"Mug/cup IG per action, {title} (Fig. 10d)", fontsize=9)
        ax.legend(fontsize=7)
        ax = axes[row, 1]
        for a, name in enumerate(mug["actions"]):
            p = np.array(d["p_cup_null"][a])
            ax.plot(p, linestyle=_STYLES[a], marker=_MARKERS[a], markevery=max(1, len(p) // 12),
                    label=f"{name}: P(cup)")
        ax.set_ylim(-0.02, 1.02)
        ax.set_xlabel("step along the action (null contacts so far)")
        ax.set_ylabel("P(cup) [-]   (P(mug) = 1 - P(cup))")
        ax.set_title(_wrap(f"Model probability along each action (Fig. 11), {title}", 60),
                     fontsize=9)
        ax.legend(fontsize=7)
    return fig


def _screwdriver_figure(sd: dict):
    """Figs. 8c and 8d: the IG of each paper action on the prior, and the covariance after
    each of NBT's touches."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    ax[0].bar(np.arange(3) - 0.2, sd["ig_bits"], 0.4, label="contact", edgecolor="k")
    ax[0].bar(np.arange(3) + 0.2, sd["whole_ig_bits"], 0.4, label="whole reading",
              hatch="//", edgecolor="k")
    ax[0].legend(fontsize=7)
    ax[0].set_xticks(np.arange(3), sd["actions"])
    ax[0].set_xlabel("paper action")
    ax[0].set_ylabel("expected information gain [bits]")
    ax[0].set_title(f"Screwdriver IG on the prior (std {sd['prior']['std_mm'][0]:.1f} mm "
                    "per axis) (Fig. 8c)", fontsize=9)
    var = np.array(sd["variance_mm2"])
    steps = np.arange(len(var))
    ax[1].plot(steps, sd["trace_cov_mm2"], "k-o", label="sum of eigenvalues")
    for i, axis in enumerate("xyz"):
        ax[1].plot(steps, var[:, i], linestyle=_STYLES[i + 1], marker=_MARKERS[i + 1],
                   label=f"variance along {axis}")
    ax[1].set_xticks(steps, ["prior", *[f"{i + 1}: {n}" for i, n in enumerate(sd["order"])]])
    ax[1].set_yscale("log")
    ax[1].set_xlabel("NBT's touch (paper actions)")
    ax[1].set_ylabel("variance [mm$^2$]")
    ax[1].set_title(_wrap(f"Covariance after each touch (Fig. 8d); radius estimate "
                          f"{sd['radius_mm']:.1f} mm (true {sd['true_radius_mm']:.0f} mm)",
                          60), fontsize=9)
    ax[1].legend(fontsize=7)
    return fig


def _door_priors_figure(door: dict):
    """Fig. 7: per prior, its (y, z) marginal with the best touch, and the posterior after
    that touch."""
    import matplotlib.pyplot as plt

    y, z = door["episode"]["axes_mm"][1:3]     # the belief's grid (mm)
    names = list(door["priors"])
    fig, ax = plt.subplots(2, len(names), figsize=(4 * len(names), 7.2))
    for i, name in enumerate(names):
        row = door["priors"][name]
        _belief_image(ax[0, i], row["yz_marginal"], y, z,
                      f"prior {name.replace('_', ' ')}; best paper action: "
                      f"{row['paper']['best']} (generated: {row['generated']['best']})")
        _belief_image(ax[1, i], row["posterior_yz_marginal"], y, z,
                      f"posterior after {row['paper']['best']} "
                      f"({'contact' if row['paper']['contact'] else 'no contact'})")
    fig.suptitle("Door handle: the best touch for four priors, and the posterior after it "
                 "(Fig. 7)", fontsize=10)
    return fig


def _door_episode_figure(door: dict, ep: dict):
    """Fig. 12: the belief after each touch of the episode ``ep``, and its uncertainty
    against the threshold."""
    import matplotlib.pyplot as plt

    y, z = door["episode"]["axes_mm"][1:3]     # the belief's grid (mm)
    n = len(ep["yz_marginals"])
    fig, ax = plt.subplots(1, n + 1, figsize=(3.6 * (n + 1), 3.6))
    for i in range(n):
        _belief_image(ax[i], ep["yz_marginals"][i], y, z,
                      "uniform prior" if i == 0 else
                      f"after touch {i}: {ep['actions'][i - 1]}")
    ax[n].semilogy(ep["trace_cov_mm2"], "k-o", label="sum of eigenvalues")
    ax[n].axhline(ep["threshold_trace_mm2"], color="b", linestyle="--", label="threshold")
    ax[n].set_xlabel("touch")
    ax[n].set_ylabel("summed variance [mm$^2$]")
    ax[n].legend(fontsize=7)
    ax[n].set_title(f"Uncertainty, {ep['action_set']} actions (Fig. 12)", fontsize=9)
    return fig


def _md(head: list[str], rows: list[list]) -> str:
    """:func:`baselines.record.markdown` with floats to 2 decimals."""
    from baselines.record import markdown
    return markdown(head, [[f"{v:.2f}" if isinstance(v, float) else v for v in r]
                           for r in rows])


def _arrow(values) -> str:
    return " -> ".join(f"{v:.1f}" for v in values)


def tables(results: dict) -> list[tuple[str, str]]:
    """The numbers behind the figures as ``(caption, Markdown table)`` pairs: what
    ``nbt-bench figures`` prints and ``--record`` writes."""
    mug, sd, door = results["mug_cup"], results["screwdriver"], results["door"]
    out = []
    rows = []
    for label, prior in (("localized", f"uniform +/-{mug['prior_half_width_mm']:g} mm"),
                         ("default", "the default (uniform +/-30 mm)")):
        r = mug[label]
        for i, name in enumerate(mug["actions"]):
            rows.append([prior, name, r["ig_bits"][i], r["class_ig_bits"][i],
                         r["whole_ig_bits"][i], r["whole_class_ig_bits"][i],
                         f"{r['p_cup_null'][i][-1]:.2f}"])
    out.append(("Mug or cup, the paper's three actions, P(mug) = 0.5 (Figs. 10d, 11; bits):",
                _md(["position prior", "action", "IG, contact", "of it the class",
                     "IG, whole reading", "of it the class", "P(cup) at the end, no contact"],
                    rows)))
    rows = [[name, sd["ig_bits"][i], sd["radius_ig_bits"][i], sd["whole_ig_bits"][i],
             sd["whole_radius_ig_bits"][i]] for i, name in enumerate(sd["actions"])]
    out.append((f"Screwdriver, Gaussian prior of std {sd['prior']['std_mm'][0]:g} mm per axis "
                "and a uniform radius (Fig. 8c; bits):",
                _md(["action", "IG, contact", "of it the radius", "IG, whole reading",
                     "of it the radius"], rows)))
    var = np.array(sd["variance_mm2"])
    rows = [[k, "prior" if k == 0 else sd["order"][k - 1], sd["trace_cov_mm2"][k],
             " / ".join(f"{v:.1f}" for v in var[k]), sd["radius_mm_after"][k]]
            for k in range(len(sd["trace_cov_mm2"]))]
    o = sd["over_seeds"]
    out.append((f"Screwdriver, NBT over the paper's actions (Fig. 8d; seed {sd['seed']}, "
                f"{sd['example']}; true radius {sd['true_radius_mm']:g} mm):",
                _md(["touch", "action", "summed variance (mm^2)", "variance x / y / z (mm^2)",
                     "radius estimate (mm)"], rows)))
    rows = [[k, o["trace_cov_mm2_median"][k],
             f"{o['trace_cov_mm2_q25'][k]:.1f} - {o['trace_cov_mm2_q75'][k]:.1f}"]
            for k in range(len(o["trace_cov_mm2_median"]))]
    out.append((f"Screwdriver, the same over all {o['seeds']} seeds (Fig. 8d's distribution; "
                f"{o['phantom_episodes']} of them read a false positive; median radius error "
                f"{o['radius_error_mm_median']:.2f} mm):",
                _md(["touch", "summed variance, median (mm^2)", "quartiles (mm^2)"], rows)))
    rows = []
    for name, row in door["priors"].items():
        p, g = row["paper"], row["generated"]
        rows.append([name, p["best"], f"{max(p['ig_bits']):.2f}", p["whole_best"],
                     g["best"], _arrow(p["trace_cov_mm2"])])
    out.append(("Door, priors of std 20 mm along one direction, 3 mm across (Fig. 7; the "
                "handle at the nominal pose):",
                _md(["prior", "best paper action", "its IG (bits)", "best by whole reading",
                     "best generated", "summed variance, one contact (mm^2)"], rows)))
    rows = [[ep["action_set"], ep["touches"], ", ".join(ep["actions"]),
             _arrow(ep["trace_cov_mm2"]), f"{ep['threshold_trace_mm2']:g}",
             f"{ep['error_mm']:.2f}"]
            for ep in (door["paper_episode"], door["episode"])]
    out.append((f"Door, NBT from the uniform prior (Fig. 12; seed {door['episode']['seed']}, "
                f"{door['episode']['example']}):",
                _md(["actions", "touches", "chosen", "summed variance (mm^2)",
                     "threshold (mm^2)", "error (mm)"], rows)))
    rows = []
    for action_set, o in door["over_seeds"].items():
        rows.append([action_set, f"{o['median_touches']:g}", f"{o['resolved']:.0%}",
                     ", ".join(str(t) for t in o["touches"])])
    seeds = door["over_seeds"]["paper"]["seeds"]
    out.append((f"Door, the same over seeds {seeds[0]}-{seeds[-1]} (Fig. 12's distribution; "
                "the paper's Fig. 12 takes 3 touches):",
                _md(["actions", "median touches", "resolved", "touches per seed"], rows)))
    return out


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
