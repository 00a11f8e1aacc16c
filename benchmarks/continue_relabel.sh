#!/usr/bin/env bash
# RL with the agent's information (benchmarks/PROTOCOL.md, amendment of 2026-12-22), its stages
# in order; each is resumable (state files and records), so after any stop the same command
# continues where it was. Run it from a worktree pinned at a commit, and bring its results into
# main with benchmarks/sync_worktree.sh <worktree> benchmarks/results/rl-v4:
#
#   nohup bash benchmarks/continue_relabel.sh [parallel] > runs/relabel.log 2>&1 &
set -euo pipefail
export MUJOCO_GL="${MUJOCO_GL:-osmesa}" PYOPENGL_PLATFORM="${PYOPENGL_PLATFORM:-osmesa}"
parallel="${1:-1}"
for stage in offline utd seeds; do
  python -m benchmarks.rl_relabel --stage "$stage" --parallel "$parallel"
done
python -m benchmarks.rl_relabel --stage sealed --workers "$parallel"
