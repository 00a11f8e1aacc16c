"""Run the sealed benchmark's episodes of the RL runs that have finished training, into the
sealed records, while the last runs still train (a core would otherwise idle).

A scheduling helper only: it builds the policies, scenarios and seed groups exactly as
``benchmarks.sealed`` does and appends to the same ``records.jsonl``. ``run_episodes`` keys each
record by (policy, seed, trial, attempt) and seeds every pour and every sampled action from those
alone, so these are the records the final ``python -m benchmarks.sealed`` would write; it resumes
from them and runs only what is missing. Analysis, tables and the verdict stay with
``benchmarks.sealed``; this writes records and nothing else.

It goes one policy at a time, and stops between policies once all the protocol's snapshots exist
(the final sealed run then owns the records file) or ``--stop-file`` exists. One writer at a
time: it holds ``records.lock`` beside the records while it runs, and refuses to start while
another holder runs; ``benchmarks/continue_sealed.sh`` takes the same lock for the sealed run.

Run: ``python -m benchmarks.sealed_prefill --workers 1``.
"""

from __future__ import annotations

import fcntl
import signal
import sys
from dataclasses import dataclass
from pathlib import Path

import tyro

from benchmarks.agent_v2 import MAX_RETRIES
from benchmarks.retry_policies import make_policy
from benchmarks.rl_train import policy_name, run_dir, snapshot_path
from benchmarks.sealed import Args as SealedArgs
from benchmarks.sealed import rl_runs, split_by_seeds
from causal_agent.agents import CausalRetryAgent
from pouring_env.evaluation import run_episodes, spill_scenarios


@dataclass
class Args:
    workers: int = 1
    """pour workers (the cores the training runs leave free)"""
    stop_file: Path = Path("benchmarks/results/sealed/prefill.stop")
    """stop before the next policy once this file exists"""


def finished_policies(sealed: SealedArgs) -> list[str]:
    """The protocol's RL policy names (``rl-ppo-explore-s0@10000`` and its ``-stochastic``) of the
    runs whose snapshot at ``sealed.rl_pours`` exists."""
    names = []
    for algo, config, seed in rl_runs(sealed.rl_dir):
        if snapshot_path(run_dir(sealed.rl_dir, algo, seed, config), sealed.rl_pours).exists():
            stem = policy_name(algo, seed, config)
            names += [f"{stem}@{sealed.rl_pours}", f"{stem}-stochastic@{sealed.rl_pours}"]
    return names


def run(args: Args, sealed: SealedArgs | None = None) -> list[str]:
    """Run every finished RL policy's sealed episodes; returns the names it ran."""
    sealed = sealed or SealedArgs()
    n_protocol = 2 * len(rl_runs(sealed.rl_dir))
    base = CausalRetryAgent.load()
    n_spills = len(spill_scenarios(sealed.dataset, 10**9, sealed.skip))
    scenarios = spill_scenarios(sealed.dataset, min(sealed.n_trials or n_spills, n_spills), sealed.skip)
    sealed.out_dir.mkdir(parents=True, exist_ok=True)
    done = []
    with (sealed.out_dir / "records.lock").open("w") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise SystemExit(f"{lock.name} is held: a sealed run is writing these records") from None
        for name in finished_policies(sealed):
            if args.stop_file.exists() or len(finished_policies(sealed)) == n_protocol:
                print(f"stopping before {name}: all snapshots exist or {args.stop_file} does")
                break
            policy = make_policy(name, base, rl_dir=sealed.rl_dir)
            for group, seeds in split_by_seeds({policy.name: policy}, sealed.seeds, sealed.rl_sample_seeds):
                run_episodes(
                    group,
                    scenarios,
                    max_retries=MAX_RETRIES,
                    seeds=seeds,
                    records=sealed.out_dir / "records.jsonl",
                    workers=args.workers,
                    backend=sealed.backend,
                )
            done.append(name)
    return done


if __name__ == "__main__":
    # a SIGTERM (continue_sealed.sh stops it when training ends) unwinds like an exit, so the
    # records file is flushed and closed: no finished pour is lost
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    run(tyro.cli(Args))
