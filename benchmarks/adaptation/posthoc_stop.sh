#!/usr/bin/env bash
# PROTOCOL.md, addendum of 2026-12-25 (later; post hoc): stopping as an action (adaptive-v2-d6) in
# lip-back-2cm, on final-v2's pools, sequences and retry seed, once final-v2 has finished. Run by
# benchmarks/resume_all.sh from its own worktree (the Python code is that commit's); resumable:
#
#   MAIN=/path/to/main bash benchmarks/adaptation/posthoc_stop.sh
#
# 1. Waits (sleeping, no core) until main's final-v2.json has read every world's target.
# 2. Copies final-v2's lip-back-2cm files of the other four policies (their sequence files, the
#    frozen episodes and, where the final's worktree still has it, its pour cache) in once, so that
#    they resume rather than run again: only d6's sequences are new, and its pours that repeat
#    adaptive-v2's are read back (audited as every read-back is).
# 3. Runs them.
set -euo pipefail
main="${MAIN:?the main checkout (resume_all.sh sets it)}"
final_tree="${FINAL_TREE:-$main/../compute9}"
world=lip-back-2cm
out=benchmarks/results/adaptation/posthoc-stop
dest="$out/final-v2/$world"
until python - "$main/benchmarks/results/adaptation/final-v2.json" <<'EOF'
import json, sys
from pathlib import Path
path = Path(sys.argv[1])
target = json.loads(path.read_text())["target"] if path.exists() else None
sys.exit(0 if target and not target["pending"] else 1)
EOF
do
  echo "$(date +%H:%M) final-v2 has not finished: waiting"
  sleep 900
done
marker=runs/posthoc-stop.copied  # outside the synced folder (runs/ is not committed)
if [ ! -e "$marker" ]; then
  src="$main/benchmarks/results/adaptation/final-v2/$world"  # the committed sequence files
  cache="$final_tree/benchmarks/results/adaptation/final-v2/$world/pours.jsonl"  # not committed
  mkdir -p "$dest"
  for p in greedy-v2 adaptive-v2 give-up greedy-v2~2000; do
    rm -rf "${dest:?}/$p" && cp -r "$src/$p" "$dest/$p"
  done
  cp "$src/frozen.jsonl" "$src/frozen.policies.json" "$dest/"
  if [ -f "$cache" ]; then cp "$cache" "$dest/pours.jsonl"; else echo "no pour cache at $cache: d6's pours are simulated"; fi
  mkdir -p runs && touch "$marker"
fi
python -m benchmarks.adaptation --stage final-v2 --worlds "$world" \
  --policies greedy-v2 adaptive-v2 adaptive-v2-d6 give-up greedy-v2~2000 --no-rl \
  --target-policy adaptive-v2-d6 --out "$out" --workers 2
