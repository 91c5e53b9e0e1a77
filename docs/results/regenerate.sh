#!/usr/bin/env bash
# Every record under docs/results/ (the README holds each verbatim), from the commands
# that write them. Run from the repository root on a quiet machine (the bench records are
# timings), then commit. About 25 minutes on 2 cores, the first precompute included.
# The last line copies every record into its blocks in the README and docs/*.md.
set -euo pipefail
cd "$(dirname "$0")/../.."
export MUJOCO_GL=egl
r=docs/results
nbt-bench bench envs --touches 60 --record $r/bench-envs.md
nbt-bench bench decide --record $r/bench-decide.md
nbt-bench bench touch --record $r/bench-touch.md
nbt-bench bench scenes --record $r/bench-scenes.md
nbt-bench compare --record $r/compare.md --reference baselines/reference
cp results/sample_efficiency.png docs/sample_efficiency.png
nbt-bench compare --quick --record $r/compare-quick.md --out results/quick
nbt-bench compare --continuous --record $r/compare-continuous.md --out results/continuous
nbt-bench compare --agents nbt planner random scripted --episodes 50 --record $r/agents-50.md --out results/agents-50
nbt-bench compare --agents nbt --whole-reading --episodes 50 --record $r/whole-reading-50.md --out results/whole-reading-50
nbt-bench compare --agents nbt --reading contact --episodes 50 --record $r/contact-50.md --out results/contact-50
nbt-bench compare --agents nbt --action-set paper --episodes 50 --record $r/paper-set-50.md --out results/paper-set-50
nbt-bench compare --agents nbt --action-set paper --reading contact --episodes 50 --record $r/paper-set-contact-50.md --out results/paper-set-contact-50
nbt-bench compare --agents nbt --no-reaim --tasks Screwdriver-v0 --episodes 50 --record $r/no-reaim-50.md --out results/no-reaim-50
nbt-bench compare --agents nbt random --path-share 0.01 --episodes 50 --record $r/paths-50.md --out results/paths-50
nbt-bench evaluate --agent examples/spread_agent.py:make_agent --name spread --record $r/evaluate-spread.md --out results/evaluate-spread
# The screwdriver's shipped PPO seed trained on to its cap (about 1 h 45 min on 2 cores, so not
# rerun here; its files are in $r/ppo-screwdriver-cap/):
#   nbt-bench train --algo ppo --env Screwdriver-v0 --seed 1 --steps 200000 --no-until-flat --out $r/ppo-screwdriver-cap
nbt-bench evaluate --model $r/ppo-screwdriver-cap/model.zip --algo ppo --name ppo-cap --tasks Screwdriver-v0 --record $r/evaluate-ppo-cap.md --out results/evaluate-ppo-cap
nbt-bench figures --record $r/figures.md
nbt-bench diagnose tactile --record $r/diagnose-tactile.md
nbt-bench diagnose truth --record $r/diagnose-truth.md
nbt-bench diagnose motion --record $r/diagnose-motion.md
nbt-bench diagnose calibration --record $r/diagnose-calibration.md --out results/calibration
cp results/calibration/reliability.png docs/calibration.png
nbt-bench diagnose physics --record $r/diagnose-physics.md
pytest tests/test_reliability.py tests/test_faults.py --reliability-record $r/reliability.md
python -m baselines.record README.md docs/*.md
