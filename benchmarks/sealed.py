"""The sealed retry benchmark v2 (``benchmarks/PROTOCOL.md``): every policy on the suite
``sealed-v2`` (the spill trials of ``data/test`` after its first 200, 5 retries), judged by the
simulator, with the protocol's analysis and decision rule. The benchmark is the package's
(``causal_agent.sealed.run_sealed``: records, analysis, tables, plot); this is its command line.

Run: ``python -m benchmarks.sealed`` (see Args; ``--quick`` is the CI smoke test on 2 val-design
spills). Results: ``benchmarks/results/sealed/``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import tyro

from causal_agent.sealed import OUT_DIR, POLICIES, RL_DIR, run_sealed
from pouring_env.dataset import Backend


@dataclass
class Args:
    policies: tuple[str, ...] = POLICIES
    """the protocol's policies without RL (``--rl`` adds those; ``causal_agent.policies`` names)"""
    n_trials: int | None = None
    """only the first n scenarios (default: all 1,062)"""
    rl_dir: Path = RL_DIR
    rl: bool = True
    """add the RL runs the protocol names (``<rl_dir>/selection.json``, seeds 0-2, snapshots at
    ``rl_pours``, deterministic and sampled actions)"""
    rl_pours: int = 10_000
    seeds: int = 3
    """episodes per scenario of a stochastic policy (random) other than RL with sampled actions"""
    rl_sample_seeds: int = 1
    """episodes per scenario of an RL run with sampled actions (the protocol's amendment of
    2026-12-16: 1, from 3, for compute; one per training seed)"""
    workers: int = 2
    backend: Backend = "process"
    out_dir: Path = OUT_DIR
    quick: bool = False


def main(args: Args) -> dict[str, Any]:
    try:
        return run_sealed(**asdict(args))
    except FileNotFoundError as err:  # the RL runs are not chosen or not finished: say which
        raise SystemExit(str(err)) from None


if __name__ == "__main__":
    main(tyro.cli(Args))
