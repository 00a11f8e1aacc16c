"""Issue 27's pre-registered RL tuning on ``PouringSpill-v1`` (``benchmarks/PROTOCOL.md``), one
stage per command (``benchmarks.rl_search``): runs train and evaluate side by side, one core
each, and a killed stage continues with the same command.

Run, in order (each stage reads the previous one's choice):

    python -m benchmarks.rl_search --stage search   # 12 sets x 2,000 steps, val-design
    python -m benchmarks.rl_search --stage seeds    # the chosen sets, seeds 0-2, 10,000 steps
    python -m benchmarks.rl_search --stage long     # the better algorithm, to the plateau or 30,000
    python -m benchmarks.rl_search --stage sealed   # the pre-registered rows on the sealed set

The long stage is one job (one core) and the critical path: ``--stage long --ahead sac`` starts
it before the seeds stage has picked (``--stage seeds --parallel 1`` on the other core), and
``--stage sealed --without-long --parallel 1`` runs the seeds' sealed rows on that core after
them, into the same records (``benchmarks/continue.sh`` runs them so).

Writes ``<out-dir>/search.json`` / ``.md``, ``seeds.json``, ``long.json`` and ``sealed.json`` / ``.md``
(its episodes go to the sealed benchmark's records file).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import tyro

from benchmarks import RL_V3
from benchmarks.rl_search import (
    Stage,
    long_stage,
    progress_table,
    run_jobs,
    sealed_markdown,
    sealed_rows,
    search_jobs,
    search_markdown,
    search_report,
    seeds_jobs,
    seeds_report,
)
from benchmarks.sealed import OUT_DIR
from pouring_env.provenance import command_line, machine, write_json


@dataclass
class Args:
    stage: Stage = "search"
    parallel: int = 2
    """jobs side by side (one core each)"""
    out_dir: Path = RL_V3
    sealed_records: Path = OUT_DIR / "records.jsonl"
    """the sealed benchmark's records (its RL rows join them)"""
    without_long: bool = False
    """``--stage sealed`` before the long run has finished: the seeds' rows alone, e.g. on the
    core the long run (one job) leaves idle; the full stage then pours only the long row"""
    ahead: str | None = None
    """``--stage long`` before the seeds stage has picked: start the long run of this algorithm
    at once (the critical path); ``long.json`` is written once ``seeds.json`` picks the same one"""
    report_only: bool = False
    """write progress.md (every run so far) and the stage's report from what has run (no
    training or pours; the report needs the whole stage)"""


def main(args: Args) -> None:
    out = args.out_dir
    out.mkdir(parents=True, exist_ok=True)
    if args.report_only:  # what has finished so far, whatever the stage
        (out / "progress.md").write_text(progress_table(out))
        print((out / "progress.md").read_text())
        if args.stage in ("long", "sealed"):
            return  # these stages write their results as they run
        try:
            _stage(args)
        except FileNotFoundError as err:
            print(f"stage {args.stage} not finished: {err}")
        return
    _stage(args)


def _provenance(args: Args) -> dict[str, Any]:
    """The stage's command (what runs it; a ``--report-only`` rewrite names itself apart)."""
    flag = " --without-long" if args.stage == "sealed" and args.without_long else ""
    out = {"command": f"python -m benchmarks.rl_search --stage {args.stage}{flag}", "machine": machine()}
    if args.report_only:
        out["report_command"] = command_line()
    return out


def _stage(args: Args) -> None:
    out = args.out_dir
    if args.stage == "search":
        if not args.report_only:
            run_jobs(search_jobs(out), args.parallel)
        result = {**_provenance(args), **search_report(out)}
        write_json(out / "search.json", result)
        (out / "search.md").write_text(search_markdown(result))
        print((out / "search.md").read_text())
        return
    chosen = json.loads((out / "search.json").read_text())["chosen"]
    if args.stage == "seeds":
        if not args.report_only:
            run_jobs(seeds_jobs(chosen, out), args.parallel)
        result = {**_provenance(args), **seeds_report(chosen, out)}
        write_json(out / "seeds.json", result)
        print(json.dumps(result["mean_at_10000"], indent=2), "better:", result["better"])
        return
    if args.stage == "sealed":
        result = {
            **_provenance(args),
            **sealed_rows(out, args.sealed_records, args.parallel, not args.without_long),
        }
        write_json(out / "sealed.json", result)
        (out / "sealed.md").write_text(sealed_markdown(result))
        print((out / "sealed.md").read_text())
        return
    done = long_stage(out, args.ahead)
    if done is None:
        print(f"long run of {args.ahead} trained ahead of the seeds' pick; --stage long writes long.json")
        return
    write_json(out / "long.json", {**_provenance(args), **done})
    print(done)


if __name__ == "__main__":
    main(tyro.cli(Args))
