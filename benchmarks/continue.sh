#!/usr/bin/env bash
# The compute left for issues 27 and 28, in order; every step is resumable (records and finished
# sequences are files), so after any stop the same command continues where it was:
#
#   nohup bash benchmarks/continue.sh > runs/continue.log 2>&1 &
#
# Commit what finishes as it finishes (benchmarks/results/adaptation/final/, benchmarks/results/worlds/*/records.jsonl,
# benchmarks/results/rl-v3/*/{pours,state.json,progress.jsonl,val-design.jsonl,model-*p.*},
# benchmarks/results/sealed/records.jsonl); never the checkpoints (model-c*.zip, replay-c*.pkl).
set -euo pipefail
export MUJOCO_GL="${MUJOCO_GL:-osmesa}" PYOPENGL_PLATFORM="${PYOPENGL_PLATFORM:-osmesa}"

python -m benchmarks.adaptation --stage final --workers 2   # issue 28 (finished: re-renders only)
# Issue 27. The long run (up to 40,000 serial steps, one core) is the critical path, so it starts
# at once on the algorithm the seeds are expected to pick (SAC: +0.70 at 10,000 steps on seed 0,
# PPO's three seeds +0.28 to +0.30); the other core runs the seeds, then their sealed rows.
python -m benchmarks.rl_search --stage long --ahead sac &
ahead=$!
python -m benchmarks.rl_search --stage seeds --parallel 1
# the seeds' sealed rows: on both cores if the long run has finished (its plateau may come first)
kill -0 "$ahead" 2>/dev/null && cores=1 || cores=2
python -m benchmarks.rl_search --stage sealed --without-long --parallel "$cores"
wait "$ahead"
python -m benchmarks.rl_search --stage long     # long.json (trains only if the seeds picked PPO)
python -m benchmarks.rl_search --stage sealed   # adds the long run's row
python -m benchmarks.learning_curves --workers 2
