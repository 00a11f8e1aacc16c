#!/usr/bin/env bash
# Long compute runs from a git worktree pinned at a commit (so edits on main cannot break it);
# this loop brings what it finished into main and commits only those paths, every 30 minutes:
#
#   git worktree add --detach ../compute <commit>   # then, there: a venv and benchmarks/continue.sh
#   nohup bash benchmarks/sync_worktree.sh ../compute > runs/sync.log 2>&1 &
#   nohup bash benchmarks/sync_worktree.sh ../compute2 benchmarks/results/blackbox benchmarks/results/models &
#
# Only files the job wrote travel; .gitignore keeps checkpoints (model-c*.zip) and replay
# buffers (*.pkl) out of both trees.
set -uo pipefail
src="$(cd "${1:?the worktree}" && pwd)"
cd "$(dirname "$0")/.."
shift
paths=("$@")
[ ${#paths[@]} -eq 0 ] && paths=(benchmarks/results/rl-v3 benchmarks/results/sealed benchmarks/results/adaptation)
interval="${SYNC_INTERVAL_S:-1800}"
list="$(mktemp)"   # one per loop: two loops (two worktrees) may run at once
trap 'rm -f "$list"' EXIT
while true; do
  case " ${paths[*]} " in *" benchmarks/results/rl-v3 "*)
    # the report from the worktree's code (it is the job's), unless main has a venv: then from
    # main's after the copy below (a newer report of the same records), so progress.md says
    # what main's code says about them
    [ -x .venv/bin/python ] || (cd "$src" && .venv/bin/python -m benchmarks.rl_search --stage long --report-only >/dev/null 2>&1) ;;
  esac
  # only what the job changed since its commit (git status there: ignored checkpoints never
  # show), so a file removed on main is not brought back
  (cd "$src" && git status --porcelain -uall -- "${paths[@]}" | sed 's/^...//') > "$list"
  [ -s "$list" ] && tar -C "$src" --ignore-failed-read -cf - -T "$list" 2>/dev/null | tar -xf -
  case " ${paths[*]} " in *" benchmarks/results/rl-v3 "*)
    [ -x .venv/bin/python ] && .venv/bin/python -m benchmarks.rl_search --stage long --report-only >/dev/null 2>&1 ;;
  esac
  present=()  # a file the job has not written yet is no pathspec git add or commit accepts
  for p in "${paths[@]}"; do [ -e "$p" ] && present+=("$p"); done
  [ ${#present[@]} -gt 0 ] && git add -- "${present[@]}"
  if [ ${#present[@]} -gt 0 ] && ! git diff --cached --quiet -- "${present[@]}"; then
    git commit -q -m "Long runs (worktree $(cd "$src" && git rev-parse --short HEAD)): ${paths[*]} as they finish" -- "${present[@]}" \
      && echo "$(date -u +%H:%M) committed" || echo "$(date -u +%H:%M) commit failed (retry next round)"
  fi
  sleep "$interval"
done
