"""The prior and the true state of an episode, from ``reset(options=...)``.

``options["prior"]``: ``{"kind": "uniform", "half_width": (3,), "centre": (3,)}``,
``{"kind": "gaussian", "mean": (3,), "std": (3,)}`` (both with optional
``model_probabilities``), or ``{"kind": "array", "probabilities": (models, nx, ny, nz)}``.
``options["true_state"]``: ``{"position": (3,), "model": index or label}`` (offsets from
the nominal pose, m); without it the true state is drawn from the prior.
"""

from __future__ import annotations

import numpy as np

PRIOR_KINDS = ("uniform", "gaussian", "array")
PRIOR_KEYS = {"uniform": ("kind", "half_width", "centre", "model_probabilities"),
              "gaussian": ("kind", "mean", "std", "model_probabilities"),
              "array": ("kind", "probabilities")}
"""The keys each kind of prior takes."""
TRUE_STATE_KEYS = ("position", "model")


def check_options(options) -> dict:
    """``reset``'s ``options``: None or a dict of ``prior`` and ``true_state`` (a
    ``ValueError`` naming what is wrong); the dict (empty for None)."""
    if options is not None and not isinstance(options, dict):
        raise ValueError(f"options must be a dict or None, got {type(options).__name__}")
    options = options or {}
    unknown = set(options) - {"prior", "true_state"}
    if unknown:
        raise ValueError(f"unknown options {sorted(unknown)}: allowed are 'prior', "
                         "'true_state'")
    return options


def check_keys(where: str, given: dict, allowed) -> None:
    """A ``ValueError`` naming the keys of ``given`` that are not ``allowed``."""
    unknown = sorted(str(k) for k in given if k not in allowed)
    if unknown:
        raise ValueError(f"unknown keys {unknown} in {where}: allowed are "
                         f"{', '.join(map(repr, allowed))}")


def _array(where: str, value, shape=None) -> np.ndarray:
    """``value`` as a float array of real numbers (no strings, no bools), or a
    ``ValueError`` naming ``where``."""
    try:
        a = np.asarray(value)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"{where} must be numbers, got {value!r}") from None
    if a.dtype == object or not (np.issubdtype(a.dtype, np.integer)
                                 or np.issubdtype(a.dtype, np.floating)):
        raise ValueError(f"{where} must be real numbers, got {value!r}")
    a = a.astype(float)
    if shape is not None and a.shape != shape:
        raise ValueError(f"{where} must have shape {shape}, got {a.shape}")
    return a


def log_prior(prior, shape: tuple, points: np.ndarray, half_width,
              model_prior=None) -> np.ndarray:
    """The log prior over the joint grid (``shape`` = (models, nx, ny, nz); ``points`` the
    cell offsets; ``half_width`` the task's default box), from ``options["prior"]``.
    ``model_prior``: the task's default model probabilities (None: uniform), where the
    prior does not give them."""
    n_models = shape[0]
    default_models = (np.full(n_models, 1 / n_models) if model_prior is None
                      else np.asarray(model_prior, dtype=float))
    if prior is None:
        if model_prior is None:
            return np.zeros(shape)
        prior = {"kind": "uniform"}
    if not isinstance(prior, dict) or "kind" not in prior:
        raise ValueError("options['prior'] must be a dict with a 'kind' of "
                         f"{', '.join(PRIOR_KINDS)}, got {prior!r}")
    kind = prior["kind"]
    if not isinstance(kind, str) or kind not in PRIOR_KINDS:
        raise ValueError(f"options['prior']['kind'] must be one of {', '.join(PRIOR_KINDS)},"
                         f" got {kind!r}")
    check_keys("options['prior']", prior, PRIOR_KEYS[kind])
    if kind == "array":
        p = _array("options['prior']['probabilities']", prior.get("probabilities"))
        if p.shape != shape:
            raise ValueError(f"options['prior']['probabilities'] must have shape {shape}, "
                             f"got {p.shape}")
        if not np.all(np.isfinite(p)) or np.any(p < 0) or p.sum() <= 0:
            raise ValueError("options['prior']['probabilities'] must be finite, >= 0 and "
                             "not all zero")
        with np.errstate(divide="ignore"):
            return np.log(p)
    models = _array("options['prior']['model_probabilities']",
                    prior.get("model_probabilities", default_models))
    if models.shape != (n_models,) or not np.all(np.isfinite(models)) or np.any(models < 0) \
            or not models.sum() > 0:
        raise ValueError(f"options['prior']['model_probabilities'] must be {n_models} "
                         f"finite non-negative numbers, not all zero, got {models!r}")
    # Relative weights: scaled by the largest first, so that a sum past the float range
    # ([1e308] * 13) normalizes as well as a small one.
    models = models / models.max()
    with np.errstate(divide="ignore"):
        lm = np.log(models / models.sum())
    if kind == "uniform":
        half = _array("options['prior']['half_width']", prior.get("half_width", half_width))
        centre = _array("options['prior']['centre']", prior.get("centre", np.zeros(3)))
        if half.shape != (3,) or centre.shape != (3,) or np.any(half <= 0) \
                or not np.all(np.isfinite(np.r_[half, centre])):
            raise ValueError("options['prior'] 'half_width' (3 positive numbers) and "
                             "'centre' (3 numbers) of a uniform prior, "
                             f"got {half!r}, {centre!r}")
        inside = np.all(np.abs(points - centre) <= half + 1e-9, axis=1)
        if not inside.any():
            raise ValueError("options['prior']: the uniform box contains no grid cell")
        lp = np.where(inside, 0.0, -np.inf)
    else:
        mean = _array("options['prior']['mean']", prior.get("mean", np.zeros(3)))
        std = _array("options['prior']['std']", prior.get("std", np.full(3, np.nan)))
        if mean.shape != (3,) or std.shape != (3,) or np.any(~(std > 0)) \
                or not np.all(np.isfinite(np.r_[mean, std])):
            raise ValueError("options['prior'] of kind 'gaussian' needs 'mean' (3 numbers) "
                             f"and 'std' (3 positive numbers, m), got {mean!r}, {std!r}")
        with np.errstate(over="ignore", divide="ignore"):
            lp = -0.5 * (((points - mean) / std) ** 2).sum(axis=1)
        if not np.isfinite(lp.max()):
            raise ValueError("options['prior']: the gaussian gives no grid cell any mass (its "
                             f"mean {mean.tolist()} is too far off the grid for its std "
                             f"{std.tolist()})")
    return (lm[:, None] + lp[None, :]).reshape(shape)


def true_state(given, log_p: np.ndarray, axes: list, points: np.ndarray, spacing: float,
               labels: tuple, rng: np.random.Generator) -> tuple[int, np.ndarray]:
    """The episode's true (model, offset): ``options["true_state"]`` checked against the
    grid and the prior, or drawn from the prior (a cell by its mass, uniform within it)."""
    n_models = log_p.shape[0]
    p = np.exp(log_p - log_p.max())
    p = p / p.sum()
    cells = p.reshape(n_models, -1)
    if given is None:
        flat = int(rng.choice(cells.size, p=cells.ravel()))
        m, c = divmod(flat, cells.shape[1])
        jitter = rng.uniform(-0.5, 0.5, 3) * spacing
        return m, points[c] + jitter
    if not isinstance(given, dict) or "position" not in given:
        raise ValueError("options['true_state'] must be a dict with 'position' (3 numbers, "
                         "m, offset from the nominal pose) and optionally 'model'")
    check_keys("options['true_state']", given, TRUE_STATE_KEYS)
    pos = _array("options['true_state']['position']", given["position"])
    if pos.shape != (3,) or not np.all(np.isfinite(pos)):
        raise ValueError(f"options['true_state']['position'] must be 3 finite numbers, "
                         f"got {given['position']!r}")
    m = given.get("model", 0)
    if isinstance(m, str):
        if m not in labels:
            raise ValueError(f"options['true_state']['model'] must be one of {labels}, "
                             f"got {m!r}")
        m = labels.index(m)
    if isinstance(m, bool) or not isinstance(m, (int, np.integer)) or not 0 <= m < n_models:
        raise ValueError(f"options['true_state']['model'] must be an index in "
                         f"[0, {n_models - 1}] or a label, got {m!r}")
    half = np.array([a[-1] for a in axes]) + spacing / 2
    if np.any(np.abs(pos) > half):
        raise ValueError(f"options['true_state']['position'] {pos.tolist()} lies outside "
                         f"the grid (|offset| <= {half.tolist()} m)")
    idx = [int(np.argmin(np.abs(a - v))) for a, v in zip(axes, pos, strict=True)]
    if cells[m, np.ravel_multi_index(idx, [len(a) for a in axes])] <= 0:
        raise ValueError("options: the prior excludes the true state (its cell has no mass)")
    return int(m), pos
