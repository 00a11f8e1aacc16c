#!/usr/bin/env bash
# Long compute runs from a git worktree pinned at a commit (so edits on main cannot break it);
# this loop brings what it finished into main and commits only those paths, every 30 minutes:
#
#   git worktree add --detach ../compute <commit>   # then, there: a venv and the job
#   nohup bash benchmarks/sync_worktree.sh ../compute2 benchmarks/results/blackbox benchmarks/results/models &
#   bash benchmarks/sync_worktree.sh --once ../compute2 benchmarks/results/blackbox   # one round, at a stop
#
# Only files the job wrote travel; .gitignore keeps checkpoints (model-c*.zip) and replay
# buffers (*.pkl) out of both trees.
#
# Owner check: two jobs' paths may overlap (two loops carry benchmarks/results/worlds), and a
# worktree made from main holds a copy of main's files that its own job never rewrites. A loop
# carries a file only where main's copy is absent, is unchanged since the job's commit, or was
# last committed by a sync of this same worktree (its commit subject names "(worktree <sha>)"),
# and main has no uncommitted edit of it; otherwise someone else wrote it since, and the file is
# left as main has it (named in the log). git's history is the record of who wrote what, so the
# check survives a new machine.
set -uo pipefail
once=0
[ "${1:-}" = --once ] && once=1 && shift
src="$(cd "${1:?the worktree}" && pwd)"
cd "$(dirname "$0")/.."
shift
paths=("$@")
[ ${#paths[@]} -eq 0 ] && paths=(benchmarks/results/rl-v3 benchmarks/results/sealed benchmarks/results/adaptation)
interval="${SYNC_INTERVAL_S:-1800}"
list="$(mktemp)"   # one per loop: two loops (two worktrees) may run at once
carry="$(mktemp)"
stamp="$(mktemp)"
archive="$(mktemp)"
trap 'rm -f "$list" "$carry" "$stamp" "$archive"' EXIT
base="$(cd "$src" && git rev-parse HEAD)"
tag="(worktree $(cd "$src" && git rev-parse --short HEAD))"
owned() {  # may this loop overwrite main's copy of $1? (the owner check above)
  local f=$1 last
  [ -e "$f" ] || return 0
  cmp -s "$f" "$src/$f" && return 1                   # the same bytes: nothing to carry
  git diff --quiet HEAD -- "$f" 2>/dev/null || return 2  # an uncommitted edit on main
  git diff --quiet "$base" HEAD -- "$f" 2>/dev/null && return 0  # untouched since the job's commit
  last="$(git log -1 --format=%s -- "$f")"
  [[ "$last" == *"$tag"* ]] && return 0
  return 2
}
while true; do
  case " ${paths[*]} " in *" benchmarks/results/rl-v3 "*)
    # the report from the worktree's code (it is the job's), unless main has a venv: then from
    # main's after the copy below (a newer report of the same records), so progress.md says
    # what main's code says about them
    [ -x .venv/bin/python ] || (cd "$src" && .venv/bin/python -m benchmarks.rl_search --stage long --report-only >/dev/null 2>&1) ;;
  esac
  # only what the job changed since its commit (git status there: ignored checkpoints never
  # show), so a file removed on main is not brought back; and only what it wrote before the
  # list was made (a summary written a moment later may count files the list lacks: it comes
  # next round, so main never holds a summary ahead of its records)
  touch "$stamp"
  (cd "$src" && git status --porcelain -uall -- "${paths[@]}" | sed 's/^...//') > "$list"
  : > "$carry"
  while IFS= read -r f; do
    [ -f "$src/$f" ] || continue
    owned "$f"
    case $? in
      0) echo "$f" >> "$carry" ;;
      2) echo "$(date -u +%H:%M) not carried (main's copy was written by another writer since): $f" ;;
    esac
  done < "$list"
  if [ -s "$carry" ]; then
    tar -C "$src" -cf "$archive" -T "$carry" 2>/dev/null
    # unpack only the files still older than the list: what tar read of them was written
    # before the list was made (one written since, even while tar read it, comes next round)
    while IFS= read -r f; do [ "$src/$f" -ot "$stamp" ] && echo "$f"; done < "$carry" > "$list"
    [ -s "$list" ] && tar -xf "$archive" -T "$list"
  fi
  case " ${paths[*]} " in *" benchmarks/results/rl-v3 "*)
    [ -x .venv/bin/python ] && .venv/bin/python -m benchmarks.rl_search --stage long --report-only >/dev/null 2>&1 ;;
  esac
  present=()  # a file the job has not written yet is no pathspec git add or commit accepts
  for p in "${paths[@]}"; do [ -e "$p" ] && present+=("$p"); done
  [ ${#present[@]} -gt 0 ] && git add -- "${present[@]}"
  if [ ${#present[@]} -gt 0 ] && ! git diff --cached --quiet -- "${present[@]}"; then
    git commit -q -m "Long runs $tag: ${paths[*]} as they finish" -- "${present[@]}" \
      && echo "$(date -u +%H:%M) committed" || echo "$(date -u +%H:%M) commit failed (retry next round)"
  fi
  [ "$once" = 1 ] && break
  sleep "$interval"
done
