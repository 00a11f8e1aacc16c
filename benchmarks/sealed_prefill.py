"""Run the sealed benchmark's episodes of the RL runs that have finished training, into the
sealed records, while the last runs still train (a core would otherwise idle).

A scheduling helper only: it runs the policies through ``benchmarks.sealed``'s own scenarios and
episode runner (``sealed_scenarios``, ``run_sealed_episodes``), into the same ``records.jsonl``.
``run_episodes`` keys each record by (policy, seed, trial, attempt) and seeds every pour and
every sampled action from those alone, so these are the records the final
``python -m benchmarks.sealed`` would write; it resumes from them and runs only what is missing.
Analysis, tables and the verdict stay with ``benchmarks.sealed``; this writes records only.

It goes one policy at a time, and stops between policies once all the protocol's snapshots exist
(the final sealed run then owns the records file) or ``--stop-file`` exists. One writer at a
time: it holds ``records.lock`` beside the records while it runs, and refuses to start while
another holder runs; ``benchmarks/continue_sealed.sh`` takes the same lock for the sealed run.

Run: ``python -m benchmarks.sealed_prefill --workers 1``.
"""

from __future__ import annotations

import dataclasses
import fcntl
import signal
import sys
from dataclasses import dataclass
from pathlib import Path

import tyro

from benchmarks.retry_policies import make_policy
from benchmarks.sealed import Args as SealedArgs
from benchmarks.sealed import rl_runs, run_finished, run_policy_names, run_sealed_episodes, sealed_scenarios
from causal_agent.agents import CausalRetryAgent


@dataclass
class Args:
    workers: int = 1
    """pour workers (the cores the training runs leave free)"""
    stop_file: Path = Path("benchmarks/results/sealed/prefill.stop")
    """stop before the next policy once this file exists"""


def finished_policies(sealed: SealedArgs) -> list[str]:
    """The protocol's RL policy names (``rl-ppo-explore-s0@10000`` and its ``-stochastic``) of the
    runs whose snapshot at ``sealed.rl_pours`` exists."""
    runs = [r for r in rl_runs(sealed.rl_dir) if run_finished(sealed.rl_dir, r, sealed.rl_pours)]
    return [name for r in runs for name in run_policy_names(r, sealed.rl_pours)]


def run(args: Args, sealed: SealedArgs | None = None) -> list[str]:
    """Run every finished RL policy's sealed episodes; returns the names it ran."""
    sealed = dataclasses.replace(sealed or SealedArgs(), workers=args.workers)
    sealed.out_dir.mkdir(parents=True, exist_ok=True)
    done = []
    with (sealed.out_dir / "records.lock").open("w") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise SystemExit(f"{lock.name} is held: a sealed run is writing these records") from None
        base = CausalRetryAgent.load()
        scenarios = sealed_scenarios(sealed)
        for name in finished_policies(sealed):
            every_run = all(run_finished(sealed.rl_dir, r, sealed.rl_pours) for r in rl_runs(sealed.rl_dir))
            if args.stop_file.exists() or every_run:
                print(f"stopping before {name}: all snapshots exist or {args.stop_file} does")
                break
            policy = make_policy(name, base, rl_dir=sealed.rl_dir)
            run_sealed_episodes({policy.name: policy}, scenarios, sealed)
            done.append(name)
    return done


if __name__ == "__main__":
    # a SIGTERM (continue_sealed.sh stops it when training ends) unwinds like an exit, so the
    # records file is flushed and closed: no finished pour is lost
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    run(tyro.cli(Args))
