"""Compiled (numba) inner loops of the agent's model, in three modules:
:mod:`~nbt_envs.model._kernels.shapes` (the first-contact tables),
:mod:`~nbt_envs.model._kernels.update` (the belief update) and
:mod:`~nbt_envs.model._kernels.sums` (sums over the belief), and
:mod:`~nbt_envs.model._kernels.gains` (the exact information gains). Every name is
importable from here.

Each kernel has a plain numpy reference in the module that owns the concept, and
``tests/test_kernels.py`` holds each pair equal:

* :func:`_sdf`: :func:`nbt_envs.model.primitives.signed_distance` (closed forms per primitive);
* :func:`entry_lattice`: ``nbt_envs.model.geometry._entry_lattice_reference`` (where the lines
  of a plane's lattice first enter a union of primitives, by
  :func:`nbt_envs.model.primitives.ray_interval`);
* :func:`entry_reading`: ``nbt_envs.model.readings._entry_reading_reference`` (the normal bin
  and the curvature where a line enters);
* :func:`_density`: :func:`nbt_envs.model.sensing.tactile_log_density` (Eqs. 10-11);
* :func:`_block_bounds`: :func:`nbt_envs.model.primitives.near_blocks`;
* :func:`_alignment`: :func:`nbt_envs.model.primitives.surface_alignment`;
* :func:`tactile_factor_all`: :func:`nbt_envs.model.primitives.surface_terms` then
  :func:`nbt_envs.model.sensing.tactile_log_density`;
* :func:`bayes_update`: :func:`nbt_envs.model.belief.bayes_reference`;
* :func:`touch_update_q`: :meth:`nbt_envs.model.inference.InferenceModel.log_likelihood` (Eq. 9
  integrated over each cell, :func:`nbt_envs.model.sensing.cell_contact_log_likelihood`) and
  :func:`nbt_envs.model.belief.bayes_reference`;
* :func:`entropy_nats`: the direct sum :func:`nbt_envs.model.belief.entropy_reference`;
* :func:`gain_terms`: the masked numpy expression of ``tests/test_kernels.py``;
* :func:`smooth_axis`: ``scipy.ndimage.convolve1d`` (the diffusion of Eq. 1);
* :func:`shifted_run_sums`: :func:`nbt_envs.model.inference.blocked_mass_reference` over the
  re-aimed tables, and :func:`run_sums_below` its decision against a limit;
* :func:`summed_volume`: cumulative sums along the three axes (numpy's ``cumsum``);
* :func:`code_ranks`: the ranks among the sorted distinct codes (``numpy.unique``);
* :func:`posterior_kl`: ``nbt_envs.model.sampled._kl`` (the KL of a posterior, by its
  definition).

One pass over the cells each, instead of a few dozen numpy passes.
"""

from nbt_envs.model._kernels.gains import live_rows, scores_contact, scores_reading
from nbt_envs.model._kernels.shapes import (
    _BOX,
    _CAP,
    _CYL,
    _INF,
    _PLANE,
    _RAY_EPS,
    _SPH,
    _ball,
    _disc,
    _plane_extent,
    _ray,
    _sdf,
    _slab,
    _window_argmin,
    code_ranks,
    distinct_points,
    entry_lattice,
    entry_reading,
    window_argmin,
)
from nbt_envs.model._kernels.sums import (
    _WAYS,
    BOUND_MARGIN,
    SKIPPED_MASS,
    _run_sum,
    _z_prefix,
    blocked_boxes,
    entropy_nats,
    gain_terms,
    posterior_kl,
    run_sums_below,
    shifted_histogram,
    shifted_moments,
    shifted_moments_many,
    shifted_run_sums,
    summed_volume,
)
from nbt_envs.model._kernels.update import (
    _alignment,
    _arc,
    _bisect,
    _block_bounds,
    _density,
    _distance_pass,
    _normal_pass,
    bayes_update,
    smooth_axis,
    tactile_factor,
    tactile_factor_all,
    touch_update_q,
)

__all__ = [
    "BOUND_MARGIN",
    "SKIPPED_MASS",
    "_BOX",
    "_CAP",
    "_CYL",
    "_INF",
    "_PLANE",
    "_RAY_EPS",
    "_SPH",
    "_WAYS",
    "_alignment",
    "_arc",
    "_ball",
    "_bisect",
    "_block_bounds",
    "_density",
    "_disc",
    "_distance_pass",
    "_normal_pass",
    "_plane_extent",
    "_ray",
    "_run_sum",
    "_sdf",
    "_slab",
    "_window_argmin",
    "_z_prefix",
    "bayes_update",
    "blocked_boxes",
    "code_ranks",
    "distinct_points",
    "entropy_nats",
    "entry_lattice",
    "entry_reading",
    "gain_terms",
    "live_rows",
    "posterior_kl",
    "run_sums_below",
    "scores_contact",
    "scores_reading",
    "shifted_histogram",
    "shifted_moments",
    "shifted_moments_many",
    "shifted_run_sums",
    "smooth_axis",
    "summed_volume",
    "tactile_factor",
    "tactile_factor_all",
    "touch_update_q",
    "window_argmin",
]
