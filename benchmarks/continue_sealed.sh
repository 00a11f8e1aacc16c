#!/usr/bin/env bash
# Continue the sealed benchmark v2 (issue 13, benchmarks/PROTOCOL.md) wherever it stopped.
# Every step resumes from what it has written and gives the same result however often it is
# interrupted, so the same command finishes the whole protocol across sessions:
#   1. the non-RL policies on the sealed set (skipped once their results.json exists);
#   2. the 6 RL runs (the sets chosen on data/val, seeds 0-2, 10,000 pours), two at a time
#      (a core they leave free runs the finished runs' sealed episodes: benchmarks.sealed_prefill);
#   3. the sealed run again, which adds the RL runs to the records and writes the final results
#      (resuming from what benchmarks.sealed_prefill ran meanwhile, if it ran);
#   4. the learning curves with the RL runs' 10,000-pour snapshots (data/val).
# Run from the repository root: bash benchmarks/continue_sealed.sh
# A killed run leaves at most a chunk's files behind; the next start writes over them.
set -euo pipefail
WORKERS="${WORKERS:-2}"
SEALED=benchmarks/results/sealed
RL=benchmarks/results/rl-v2

if [[ ! -f "$SEALED/results.json" ]]; then
  python -m benchmarks.sealed --no-rl --workers "$WORKERS"
fi

# With fewer runs left to train than workers, the free workers run the finished runs' sealed
# episodes meanwhile (benchmarks.sealed_prefill: the records the sealed run would write). It is
# stopped when training ends (it writes its records first) or when this script exits.
LEFT=$(python - "$RL" <<'PY'
import sys
from pathlib import Path
from benchmarks.sealed import rl_runs, run_finished
rl = Path(sys.argv[1])
print(sum(not run_finished(rl, run, 10_000) for run in rl_runs(rl)))
PY
)
if (( LEFT > 0 && LEFT < WORKERS )); then
  python -m benchmarks.sealed_prefill --workers $((WORKERS - LEFT)) &
  PREFILL=$!
  trap 'kill "$PREFILL" 2>/dev/null || true' EXIT
fi

# One training run per core, SAC's first (its runs have the most pours left); xargs fails if
# any run fails, and a finished run returns at once.
python - "$RL" <<'PY' | xargs -P "$WORKERS" -I{} sh -c '{}'
import sys
from pathlib import Path
from benchmarks.rl_train import train_command
from benchmarks.sealed import rl_runs
rl = Path(sys.argv[1])
for algo, config, seed in sorted(rl_runs(rl), key=lambda run: run[0] != "sac"):
    print(train_command(algo, seed, config, 10_000, rl))
PY

if [[ -n "${PREFILL:-}" ]]; then
  kill "$PREFILL" 2>/dev/null || true
  wait "$PREFILL" || true
fi
# the lock waits for a benchmarks.sealed_prefill started by hand (it holds the same lock and
# stops at its next policy once every snapshot exists): one writer of the records at a time
flock "$SEALED/records.lock" python -m benchmarks.sealed --workers "$WORKERS"
python -m benchmarks.learning_curves --workers "$WORKERS"
