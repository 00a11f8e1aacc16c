#!/usr/bin/env bash
# Resume every long job of the open studies after a stop, one command from main's root:
#
#   bash benchmarks/resume_all.sh            # every job
#   bash benchmarks/resume_all.sh compute7   # only the jobs of these worktrees
#   bash benchmarks/resume_all.sh --sync     # at a stop: one sync round of every job, now
#   bash benchmarks/resume_all.sh --status   # is each job running, and its log's last line
#
# Each job runs from a worktree pinned at the commit it started from (so edits on main cannot
# break it), with its own venv; each is resumable from its files, and a sync loop per worktree
# commits what it finished into main every 15 minutes (benchmarks/sync_worktree.sh). A worktree
# that is missing is made again at its commit, and its results are first copied back from main
# (the job continues from the committed state, rebuilding RL runs from their pour records).
set -euo pipefail
cd "$(dirname "$0")/.."
main="$(pwd)"
mkdir -p runs
sync_only=0
status_only=0
[ "${1:-}" = --sync ] && sync_only=1 && shift
[ "${1:-}" = --status ] && status_only=1 && shift
# Finished and removed: compute (RL v3: seeds, long run, sealed rows, learning curves), compute2
# (the black-box sealed rows), compute4 (shift calibration), compute6 (the black-box refit), compute7
# (the final's RL baseline, benchmarks.rl_dr), compute5 (adaptation v2's design stage, design-v2,
# at 01f1320+233e34d), compute8 (final-v2's pools ahead of the stage), compute10 (greedy-v2~100 on
# the sealed set, at bca10d9), compute3 (RL v4: offline, utd, seeds and sealed stages, at 026f79a);
# their results are committed.
#     worktree          commit   numerics   command                                 synced paths
# numerics: "pinned" runs the job with MKL_CBWR=AVX2 ATEN_CPU_CAPABILITY=avx2
# NPY_ENABLE_CPU_FEATURES=X86_V3 (the same bits on every AVX2 CPU: pouring_env.provenance.NUMERICS_ENV;
# numpy's since 2026-12-24, jobs started before it ran without); "-" as the job started.
# "nice -n 15": a job that only takes what the others leave of the cores (it is not yet needed).
# A commit "A+B" is a recipe: a worktree at A, B cherry-picked with B's author and dates, so
# every machine makes the same commit from main's history alone (a tag or a worktree's commit does
# not survive a fresh checkout).
# compute9 (final-v2) runs at b4266a8, the commit of the amendment that froze the design
# (PROTOCOL, 2026-12-24); the final pools compute8 simulated ahead of it (d3500a1, --pools-only)
# are committed and copied in.
# compute11 (post hoc: d6 in lip-back-2cm, PROTOCOL addendum of 2026-12-25, later) runs the Python
# code of c060f68, the commit of its addendum and --no-rl; main's posthoc_stop.sh waits, sleeping,
# until final-v2 has finished, then copies the final's files in and runs it.
jobs=(
  "../compute11|c060f68|pinned|bash \"\$MAIN/benchmarks/adaptation/posthoc_stop.sh\"|benchmarks/results/adaptation/posthoc-stop"
  "../compute9|b4266a8|pinned|python -m benchmarks.adaptation --stage final-v2 --workers 2|benchmarks/results/adaptation/final-v2 benchmarks/results/adaptation/final-v2.json benchmarks/results/adaptation/final-v2.md benchmarks/results/adaptation/final-v2.png pouring_env/data/worlds benchmarks/results/worlds"
)
for job in "${jobs[@]}"; do
  IFS='|' read -r tree commit numerics command paths <<<"$job"
  if [ $# -gt 0 ] && [[ " $* " != *" $(basename "$tree") "* ]]; then continue; fi
  if [ "$status_only" = 1 ]; then
    name="$(basename "$tree")"
    running=no
    if [ -d "$tree" ]; then
      t="$(cd "$tree" && pwd)"
      for c in /proc/[0-9]*/cwd; do  # a job's processes run in its worktree
        [ "$(readlink "$c" 2>/dev/null)" = "$t" ] && running=yes && break
      done
    fi
    last="$(tail -c 400 "$tree/runs/$name.log" 2>/dev/null | tr '\r' '\n' | grep -a -v -e '^\s*$' -e 'logger.deprecation' -e 'Warning' | tail -1 || true)"
    if [ -z "$last" ]; then  # an RL job logs only warnings: its newest chunk record says where it is
      newest=""
      for p in $paths; do
        f="$(find "$tree/$p" -name progress.jsonl -printf '%T@ %p\n' 2>/dev/null | sort -n | tail -1 | cut -d' ' -f2-)"
        [ -n "$f" ] && { [ -z "$newest" ] || [ "$f" -nt "$newest" ]; } && newest="$f"
      done
      [ -n "$newest" ] && last="${newest#"$tree/"}: $(tail -1 "$newest")"
    fi
    echo "$name ($commit): running=$running; ${last:-no progress line in runs/$name.log}"
    continue
  fi
  if [ "$sync_only" = 1 ]; then
    # shellcheck disable=SC2086  # the paths are words
    [ -d "$tree" ] && bash benchmarks/sync_worktree.sh --once "$tree" $paths
    continue
  fi
  if [ ! -d "$tree" ]; then
    git worktree prune
    git worktree add --detach "$tree" "${commit%%+*}"
    picks="${commit#*+}"
    if [ "$picks" != "$commit" ]; then
      for pick in ${picks//+/ }; do  # the same commit everywhere: B's author, B's dates
        (cd "$tree" && GIT_COMMITTER_NAME="$(git log -1 --format=%cn "$pick")" \
          GIT_COMMITTER_EMAIL="$(git log -1 --format=%ce "$pick")" \
          GIT_COMMITTER_DATE="$(git log -1 --format=%cI "$pick")" git cherry-pick "$pick" >/dev/null)
      done
    fi
    for p in $paths; do  # the committed results, so the job continues rather than restarts
      [ -e "$p" ] && rm -rf "$tree/$p" && cp -r "$p" "$tree/$p"
    done
  fi
  # A worktree the machine re-made lacks ignored files main commits with -f (the model snapshots
  # a published row used): bring back each that is absent, never overwriting what the job wrote.
  for p in $paths; do
    git ls-files -- "$p" | while IFS= read -r f; do
      [ -e "$tree/$f" ] || { mkdir -p "$tree/$(dirname "$f")" && cp -p "$f" "$tree/$f"; }
    done
  done
  if [ ! -x "$tree/.venv/bin/python" ]; then
    python3 -m venv "$tree/.venv"
    "$tree/.venv/bin/pip" install -q --upgrade pip
    "$tree/.venv/bin/pip" install -q torch==2.13.0
    (cd "$tree" && .venv/bin/pip install -q -e ".[agent,rl]")
  fi
  name="$(basename "$tree")"
  pin=()
  [ "$numerics" = pinned ] && pin=(MKL_CBWR=AVX2 ATEN_CPU_CAPABILITY=avx2 NPY_ENABLE_CPU_FEATURES=X86_V3)
  (cd "$tree" && mkdir -p runs && env "${pin[@]}" MAIN="$main" PATH="$PWD/.venv/bin:$PATH" MUJOCO_GL=osmesa \
    PYOPENGL_PLATFORM=osmesa nohup bash -c "$command" > "runs/$name.log" 2>&1 &)
  # shellcheck disable=SC2086  # the paths are words
  # every 15 minutes: a machine that is shut down loses what its jobs wrote since the last round
  (SYNC_INTERVAL_S="${SYNC_INTERVAL_S:-900}" nohup bash benchmarks/sync_worktree.sh "$tree" $paths \
    > "runs/sync-$name.log" 2>&1 &)
  echo "$name: started ($command), syncing $paths into $main"
done
