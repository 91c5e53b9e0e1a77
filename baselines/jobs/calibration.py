"""``nbt-bench diagnose calibration``: does a touch deliver the information NBT was promised?

The expected information gain of a touch (:class:`nbt_envs.model.information.InformationGain`)
is the expected KL divergence of the posterior from the prior over the touch's readings.
The env's update turns the touch's actual reading into a posterior, and the KL of that
posterior from the belief it started from is the information the touch delivered (the
env's ``info["ig_bits"]``). If the observation model the IG scores is the one the update
applies, and the simulator's readings follow it, the delivered KL's mean over touches is
the predicted IG's mean: their ratio is 1. A ratio below 1 is an IG that promises what
the update does not deliver (the touch is chosen for it all the same).

Per task and per IG NBT offers (the stop alone, ``contact``; the stop and the tactile
class, ``whole``; what the update delivers, sampled, ``update``), NBT with that IG runs
episodes and each touch records:

* ``predicted``: the IG of the chosen touch, on the belief the update starts from (after
  Eq. 1's diffusion of the previous touch's motion, which the agent does not apply);
  ``predicted_contact``, ``predicted_whole``, ``predicted_update`` (with its standard
  error, :data:`SAMPLES` readings): each IG's for the same touch;
* ``delivered``: the KL of the env's posterior from that belief (bits), the whole
  reading's; ``delivered_stop``: the KL of the posterior the stop alone gives (the
  update's contact term, Eq. 9, without the tactile factor), what the contact IG
  promises. The contact IG is read against ``delivered_stop``, the others against
  ``delivered``;
* ``predicted_model`` / ``delivered_model`` / ``delivered_stop_model``: the same for the
  model alone (radius or class; the marginal over positions), where the task has more
  than one model.

A single touch's delivered KL is far from its expectation (a touch that misses the
object delivers almost nothing, one that hits delivers more than the mean), so the
calibration is read on the ratio of the means, with a bootstrap interval over episodes
(the touches of an episode are not independent); the median of the per-touch ratios is
beside it, as the issue asked, but a calibrated IG need not have it at 1.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import gymnasium as gym
import numpy as np

from nbt_envs.envs import task
from nbt_envs.model.belief import Belief
from nbt_envs.model.information import InformationGain
from nbt_envs.model.sampled import SampledInformationGain
from nbt_envs.model.sensing import travel_range

KINDS = ("contact", "whole", "update")
"""The IGs NBT offers (:data:`baselines.agents.nbt.SCORED`): the stop alone, the stop and the
reading's class (both exact), what the update delivers (sampled)."""

SAMPLES = 64
"""Readings sampled for each touch's ``predicted_update``."""

MIN_PREDICTED = 0.01
"""Bits: touches promised less are left out of the per-touch ratios (not of the means)."""


def _model_kl(after: np.ndarray, before: np.ndarray) -> float:
    """KL (bits) of the model marginal ``after`` from ``before``."""
    keep = after > 0
    return max(float(np.sum(after[keep] * np.log2(after[keep] / before[keep]))), 0.0)


def touches_of(env_id: str, kind: str, episodes: int = 50, seed: int = 0,
               progress=None) -> list[dict]:
    """The touches of ``episodes`` NBT episodes (seeds ``seed``...) with the IG ``kind``
    (see :data:`KINDS`): one row per executed touch (see the module's docstring)."""
    from baselines.agents.nbt import NBTAgent
    from nbt_envs._checks import check_int

    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    check_int("episodes", episodes, 1, 10 ** 6)
    env_id = task.get(env_id).id
    env = gym.make(env_id)
    base = env.unwrapped
    inf = base.inference
    igs = {k: InformationGain(inf, tactile=(k == "whole")) for k in KINDS[:2]}
    sampled = SampledInformationGain(inf)
    agent = NBTAgent(env, reading=kind)
    several = inf.n_models > 1
    rows = []
    for i in range(episodes):
        obs, info = env.reset(seed=seed + i)
        agent.reset()
        done = False
        while not done:
            a = agent.act(obs, info)
            executed = bool(info["action_mask"][a])
            if executed:
                # The belief the update will start from: the agent's, moved by Eq. 1.
                start = Belief(base.belief.axes, base.belief.shape[0], base.belief.log)
                if base.touches > 0:
                    base.inference.predict(start)
                row = {"env": env_id, "kind": kind, "seed": seed + i, "touch": base.touches,
                       "action": int(a)}
                for k, ig in igs.items():
                    row[f"predicted_{k}"] = float(ig.scores(start)[a])
                rng = np.random.default_rng([seed + i, base.touches])
                got = sampled.estimate(start, a, SAMPLES, rng, model=True)
                row["predicted_update"], row["predicted_update_se"] = got[0], got[1]
                row["predicted"] = row[f"predicted_{kind}"]
                if several:
                    row["predicted_model"] = (got[2] if kind == "update" else
                                              igs[kind].model_information_gain(a, start))
                    pm = start.model_probabilities()
                # The stop's posterior needs the candidate at the aim it is executed at.
                stop_kl = _bound_stop_kl(inf, a, start)
            obs, _, term, trunc, info = env.step(a)
            done = term or trunc
            if executed:
                reading = env.unwrapped.last_reading
                row["delivered"] = float(info["ig_bits"])
                row["stopped"] = bool(reading.stopped)
                row["delivered_stop"], stop_pm = stop_kl(reading)
                if several:
                    row["delivered_model"] = _model_kl(base.belief.model_probabilities(), pm)
                    row["delivered_stop_model"] = _model_kl(stop_pm, pm)
                rows.append(row)
        if progress is not None:
            progress(1)
    env.close()
    return rows


def _bound_stop_kl(model, a: int, start: Belief):
    """For a reading to come of candidate ``a`` (at its aim now): a function of the reading
    giving (the KL in bits of the stop's posterior from ``start``, that posterior's model
    marginal), the update's contact term alone (Eq. 9 over each cell's window), without
    the tactile factor."""
    T = model.candidates[a].T
    rows = model.table_row(a).astype(np.int64) - travel_range(T)[0]
    W = model.step_weights(a)
    mm = model.measurement
    p = start.probs.reshape(-1)

    def kl(z) -> tuple[float, np.ndarray]:
        lik = np.exp(mm.stop_log_likelihood(np.arange(T + 1), z.stop_index, z.stopped, T))
        w = p * (W @ lik)[rows]
        post = w / w.sum()
        on = post > 0
        return (max(float(np.sum(post[on] * np.log2(post[on] / p[on]))), 0.0),
                post.reshape(model.n_models, -1).sum(axis=1))
    return kl


def _ratio_interval(by_episode: list[tuple[float, float]], seed: int = 0,
                    draws: int = 2000) -> tuple[float, float]:
    """95% percentile bootstrap interval of sum(delivered) / sum(predicted), resampling
    episodes (pairs of per-episode sums); (None, None) from fewer than 2 episodes."""
    x = np.array(by_episode, dtype=float)
    if len(x) < 2:
        return None, None                       # no interval from one episode
    rng = np.random.default_rng(seed)
    idx = rng.integers(len(x), size=(draws, len(x)))
    s = x[idx].sum(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = s[:, 1] / s[:, 0]
    if np.isnan(r).all():
        return None, None
    lo, hi = np.nanpercentile(r, [2.5, 97.5])
    return float(lo), float(hi)


def summarize(rows: list[dict], env_id: str, kind: str, seed: int = 0) -> dict:
    """The calibration of one (task, IG): means, their ratio with its interval, the median
    per-touch ratio; the same for the model part where there is one."""
    out = {"env": env_id, "ig": kind, "touches": len(rows),
           "episodes": len({r["seed"] for r in rows})}
    stop = "_stop" if kind == "contact" else ""       # what the IG models
    for part, p_key, d_key in (("", "predicted", f"delivered{stop}"),
                               ("model_", "predicted_model", f"delivered{stop}_model")):
        if not rows or p_key not in rows[0]:
            for key in ("predicted", "delivered", "ratio", "ratio_lo", "ratio_hi",
                        "median_ratio"):
                out[part + key] = None          # one model: no model part
            continue
        p = np.array([r[p_key] for r in rows])
        d = np.array([r[d_key] for r in rows])
        per = {}
        for r in rows:
            s = per.setdefault(r["seed"], [0.0, 0.0])
            s[0] += r[p_key]
            s[1] += r[d_key]
        lo, hi = _ratio_interval([tuple(v) for v in per.values()], seed)
        big = p >= MIN_PREDICTED
        out[part + "predicted"] = float(p.mean())
        out[part + "delivered"] = float(d.mean())
        out[part + "ratio"] = float(d.sum() / p.sum()) if p.sum() > 0 else None
        out[part + "ratio_lo"], out[part + "ratio_hi"] = lo, hi
        out[part + "median_ratio"] = (float(np.median(d[big] / p[big])) if big.any()
                                      else None)
    return out


def write_touches(rows: list[dict], path: Path) -> None:
    """Every touch's row as CSV (the columns of the first row with a model part)."""
    fields = ["env", "kind", "seed", "touch", "action", "stopped", "predicted", "delivered",
              "delivered_stop", "predicted_contact", "predicted_whole", "predicted_update",
              "predicted_update_se", "predicted_model", "delivered_model",
              "delivered_stop_model"]
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields, restval="")
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k, "") for k in fields})


BINS = 6
"""Reliability plot: quantile bins of the predicted IG per task and IG."""


def plot(rows: list[dict], path: Path) -> bool:
    """The reliability plot: per task, delivered against predicted information (bits),
    touches binned by predicted IG (quantiles), the mean of each bin with its standard
    error; the diagonal is a calibrated IG. False without matplotlib."""
    try:
        import matplotlib
    except ImportError:
        return False
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    envs = list(dict.fromkeys(r["env"] for r in rows))
    fig, axes = plt.subplots(1, len(envs), figsize=(3.4 * len(envs), 3.4), squeeze=False)
    for ax, env_id in zip(axes[0], envs, strict=True):
        top = 0.0
        for kind, color in zip(KINDS, ("tab:blue", "tab:orange", "tab:green"), strict=True):
            sel = [r for r in rows if r["env"] == env_id and r["kind"] == kind]
            if not sel:
                continue
            p = np.array([r["predicted"] for r in sel])
            key = "delivered_stop" if kind == "contact" else "delivered"
            d = np.array([r[key] for r in sel])
            edges = np.unique(np.quantile(p, np.linspace(0, 1, BINS + 1)))
            which = np.clip(np.searchsorted(edges, p, side="right") - 1, 0, len(edges) - 2)
            xs, ys, es = [], [], []
            for b in range(len(edges) - 1):
                m = which == b
                if m.sum() < 2:
                    continue
                xs.append(p[m].mean())
                ys.append(d[m].mean())
                es.append(d[m].std(ddof=1) / math.sqrt(m.sum()))
            ax.errorbar(xs, ys, yerr=es, marker="o", color=color, capsize=2,
                        label=f"{kind} IG (ratio {d.sum() / p.sum():.2f})")
            tops = [y + e for y, e in zip(ys, es, strict=True)]
            top = max(top, max(xs, default=0.0), max(tops, default=0.0))
        top = 1.05 * top if top > 0 else 1.0
        ax.plot([0, top], [0, top], color="0.6", lw=1, ls="--")
        ax.set_xlim(0, top)
        ax.set_ylim(0, top)
        ax.set_title(env_id.split("/")[-1], fontsize=9)
        ax.set_xlabel("predicted IG (bits)")
        ax.legend(fontsize=7, loc="lower right")
    axes[0][0].set_ylabel("delivered KL (bits; the stop's for contact)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def calibration(episodes: int = 50, seed: int = 0, out: str | Path | None = None,
                progress=None, env_ids=None) -> list[dict]:
    """:func:`summarize` of every benchmark task (or ``env_ids``) x IG; with ``out``, also
    ``touches.csv`` (every touch) and ``reliability.png`` there."""
    ids = ([t.id for t in task.benchmark_tasks()] if env_ids is None
           else [task.get(e).id for e in env_ids])
    if not ids:
        raise ValueError("env_ids must name at least one task")
    summary, every = [], []
    for env_id in ids:
        for kind in KINDS:
            rows = touches_of(env_id, kind, episodes, seed, progress)
            every += rows
            summary.append(summarize(rows, env_id, kind, seed))
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        write_touches(every, out / "touches.csv")
        plot(every, out / "reliability.png")
    return summary
