#!/usr/bin/env bash
# The compute left for issues 27 and 28, in order; every step is resumable (records and finished
# sequences are files), so after any stop the same command continues where it was:
#
#   nohup bash benchmarks/continue.sh > runs/continue.log 2>&1 &
#
# Commit what finishes as it finishes (benchmarks/results/adaptation/final/, data/worlds/*/records.jsonl,
# benchmarks/results/rl-v3/*/{pours,state.json,progress.jsonl,val-design.jsonl,model-*p.*},
# benchmarks/results/sealed/records.jsonl); never the checkpoints (model-c*.zip, replay-c*.pkl).
set -euo pipefail
export MUJOCO_GL="${MUJOCO_GL:-osmesa}" PYOPENGL_PLATFORM="${PYOPENGL_PLATFORM:-osmesa}"

python -m benchmarks.adaptation --stage final --workers 2   # issue 28, both cores
python -m benchmarks.rl_search --stage seeds                # issue 27, two runs side by side
# the long run is one job (one core): the six 10,000-step sealed rows use the other core meanwhile
python -m benchmarks.rl_search --stage sealed --without-long --parallel 1 &
python -m benchmarks.rl_search --stage long
wait "$!"
python -m benchmarks.rl_search --stage sealed               # adds the long run's row
python -m benchmarks.learning_curves --workers 2
