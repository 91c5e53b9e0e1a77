"""The columns of the tables ``nbt-bench`` prints, each (key of the row, header, format):
the benchmarks' (per ``bench`` what, and their speed targets), the diagnostics' (per
``diagnose`` what), the sweep's and the disk cache's."""

from __future__ import annotations

Columns = list[tuple[str, str, str]]

BENCH: dict[str, Columns] = {
    "touch": [("scene", "scene", ""), ("touches_per_s", "touches/s", ".0f"),
              ("ms_per_touch", "ms/touch", ".2f"), ("steps_per_touch", "mj_steps/touch", ".0f"),
              ("dynamic_touches_per_s", "dynamic touches/s", ".0f"),
              ("speedup", "fast / dynamic", ".1f"),
              ("dynamic_steps_per_touch", "dynamic mj_steps/touch", ".0f"),
              ("us_per_mj_step", "us/mj_step", ".1f"),
              ("ratio_to_mj_step", "dynamic / raw mj_step", ".2f"),
              ("warnings", "warnings", "d")],
    "envs": [("env", "env", ""), ("cells", "cells", "d"), ("candidates", "K", "d"),
             ("precompute_s", "precompute cold (s)", ".2f"),
             ("from_disk_s", "from disk cache (s)", ".2f"),
             ("step_ms", "step median (ms)", ".1f"),
             ("update_ms", "belief update median (ms)", ".1f"),
             ("gym_steps_per_s", "gymnasium benchmark_step (steps/s)", ".0f"),
             ("continuous_step_ms", "continuous step median (ms)", ".1f"),
             ("continuous_ratio", "continuous / discrete step", ".1f")],
    "decide": [("env", "env", ""), ("cells", "cells", "d"), ("candidates", "K", "d"),
               ("score_ms", "score all K, median (ms)", ".2f"),
               ("whole_reading_ms", "whole reading (ms)", ".2f"),
               ("planner_ms", "planner decision (ms)", ".1f"),
               ("sum_pass_ms", "numpy sum over cells x K (ms)", ".2f"),
               ("ratio", "ratio", ".2f"),
               ("sampled_prior_ms", "NBT on the update at the prior (ms)", ".0f"),
               ("sampled_later_ms", "after 2 touches (ms)", ".0f"),
               ("continuous_prior_ms", "continuous NBT at the prior (ms)", ".0f"),
               ("continuous_later_ms", "after 2 touches (ms)", ".0f")],
    "scenes": [("composer", "composition", ""), ("ms_per_variant", "ms", ".1f")],
}
"""Per ``nbt-bench bench`` what."""

TARGETS: Columns = [("row", "for", ""), ("metric", "metric", ""),
                    ("measured", "measured", ".2f"), ("target", "target", ".2f"),
                    ("verdict", "verdict", "")]
"""The benchmarks against their speed targets (:data:`baselines.jobs.bench.TARGETS`)."""

SWEEP: Columns = [("algo", "algo", ""), ("task", "task", ""), ("seed", "seed", "d"),
                  ("steps", "cap", "d"), ("trained", "trained", "d"),
                  ("budget", "stopped", ""), ("success", "success", ".2f"),
                  ("touches", "touches", ".2f"), ("error_mm", "error mm", ".2f"),
                  ("curve", "curve", "")]

CACHE: Columns = [("file", "file", ""), ("mb", "MB", ".1f"), ("modified", "last used", "")]


def diagnose(what: str) -> Columns:
    """Per ``nbt-bench diagnose`` what (their thresholds from :mod:`baselines.jobs.diagnose`)."""
    from baselines.jobs.diagnose import MOTION_LIMIT_MM, TAIL

    if what == "tactile":
        return [("env", "env", ""), ("touches", "touches", "d"),
                ("contacts", "real contacts", "d"),
                ("at_floor", "true cell at the floor", "d"),
                ("at_floor_share", "share", ".2%"),
                ("median_log_ratio", "median log(factor / floor)", ".1f")]
    if what == "motion":
        return [("env", "env", ""), ("agent", "agent", ""), ("touches", "touches", "d"),
                ("median_mm", "median mm", ".3f"), ("p99_mm", "p99 mm", ".2f"),
                ("max_mm", "max mm", ".2f"), ("rms_xyz_mm", "RMS x / y / z mm", ""),
                ("over_limit", f"over {MOTION_LIMIT_MM:g} mm", "d")]
    if what == "physics":
        cols = [("env", "env", ""), ("touches", "touches", "d")]
        for key, label in (("fast", "fast"), ("perturbed", "dynamic, 1 nm away")):
            cols += [(f"same_stop_{key}", f"same stop, {label}", ".1%"),
                     (f"agree_{key}", "contacts within noise", ".1%"),
                     (f"max_point_mm_{key}", "max point diff mm", ".2g"),
                     (f"moved_diff_mm_{key}", "max motion diff mm", ".1g"),
                     (f"moved_ks_p_{key}", "motion KS p", ".2f"),
                     (f"steps_{key}", "steps/touch", ".0f")]
        return cols + [("steps_dynamic", "steps/touch, dynamic", ".0f"),
                       ("moved_mm", "object moved, median mm", ".4f"),
                       ("warnings", "warnings", "d")]
    if what == "calibration":
        return [("env", "env", ""), ("ig", "NBT's IG", ""), ("touches", "touches", "d"),
                ("predicted", "predicted, mean bits", ".2f"),
                ("delivered", "delivered, mean bits", ".2f"),
                ("ratio", "delivered / predicted", ".2f"), ("ratio_lo", "95% low", ".2f"),
                ("ratio_hi", "95% high", ".2f"), ("median_ratio", "median per touch", ".2f"),
                ("model_predicted", "model: predicted", ".2f"),
                ("model_delivered", "model: delivered", ".2f"),
                ("model_ratio", "model: ratio", ".2f"),
                ("model_ratio_lo", "95% low", ".2f"), ("model_ratio_hi", "95% high", ".2f")]
    return [("env", "env", ""), ("episodes", "NBT episodes", "d"),
            ("lost", f"true cell below the {TAIL:g} quantile", "d"),
            ("lost_share", "share", ".1%"),
            ("min_mass_below", "least mass below the true cell", ".2e")]
