#!/usr/bin/env bash
# The compute left for the RL study and the adaptation study, in order; every step is resumable
# (records and finished sequences are files), so after any stop the same command continues.
# Run it from a git worktree pinned at a commit, so that work on main cannot break it, and let
# benchmarks/sync_worktree.sh commit what it finishes into main every 30 minutes:
#
#   git worktree add --detach ../compute HEAD && cd ../compute
#   python3 -m venv .venv && . .venv/bin/activate && pip install torch==2.13.0 && pip install -e ".[agent,rl]"
#   mkdir -p runs && (nohup bash benchmarks/continue.sh > runs/continue.log 2>&1 &)
#   cd ../main && (nohup bash benchmarks/sync_worktree.sh ../compute > runs/sync.log 2>&1 &)
#
# What is committed: benchmarks/results/adaptation/final/, benchmarks/results/worlds/*/records.jsonl,
# benchmarks/results/rl-v3/*/{pours,state.json,progress.jsonl,val-design.jsonl,model-*p.*},
# benchmarks/results/sealed/records.jsonl; never the checkpoints (model-c*.zip, replay-c*.pkl).
set -euo pipefail
export MUJOCO_GL="${MUJOCO_GL:-osmesa}" PYOPENGL_PLATFORM="${PYOPENGL_PLATFORM:-osmesa}"

python -m benchmarks.adaptation --stage final --workers 2   # finished: re-renders only
# The RL study. The long run (up to 30,000 serial steps, one core) is the critical path, so it starts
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
