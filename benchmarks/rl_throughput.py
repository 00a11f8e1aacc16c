"""Throughput of RL training's environment, measured side by side in one run: pours per env step
and pours and env steps per second of ``PouringSpill-v0`` (resets simulate first pours until one
spills) against ``PouringSpill-v1`` (resets draw a recorded spill: no pour), with one worker and
with SB3's ``SubprocVecEnv`` over two.

Random actions (the action space's own sampler, seeded); every configuration's envs are made
first and then stepped in rounds, each round stepping every configuration in turn, so a change
in the machine's load hits them alike. Only the steps are timed (not the workers' start-up).

Run: ``python -m benchmarks.rl_throughput`` (see Args); results in
``benchmarks/results/rl_throughput.json``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import tyro
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv

from pouring_env.provenance import command_line, machine, write_json

CONFIGS = {
    "v0, 1 worker": ("pouring_env:PouringSpill-v0", 1),
    "v1, 1 worker": ("pouring_env:PouringSpill-v1", 1),
    "v1, 2 workers (SubprocVecEnv)": ("pouring_env:PouringSpill-v1", 2),
    # 4 worker processes on the 2 cores: a lock step waits for the slowest of 4 pours, but
    # while one worker waits another pours
    "v1, 4 workers (SubprocVecEnv)": ("pouring_env:PouringSpill-v1", 4),
}


@dataclass
class Args:
    rounds: int = 3
    steps_per_round: int = 10
    """vector steps per configuration and round (each is n_envs env steps)"""
    configs: tuple[str, ...] = tuple(CONFIGS)
    """which of ``CONFIGS`` to measure (the ratios need the v1 ones)"""
    out: Path = Path("benchmarks/results/rl_throughput.json")


def _make(env_id: str, n_envs: int) -> VecEnv:
    cls = SubprocVecEnv if n_envs > 1 else DummyVecEnv
    return make_vec_env(env_id, n_envs=n_envs, vec_env_cls=cls, seed=0)


def main(args: Args) -> dict[str, Any]:
    unknown = set(args.configs) - set(CONFIGS)
    if unknown:
        raise ValueError(f"configs must be among {list(CONFIGS)}, got {sorted(unknown)}")
    envs = {name: _make(*CONFIGS[name]) for name in args.configs}
    rng = np.random.default_rng(0)
    wall = dict.fromkeys(envs, 0.0)
    steps = dict.fromkeys(envs, 0)
    try:
        for venv in envs.values():
            venv.action_space.seed(0)
            venv.reset()
        start = {name: sum(venv.get_attr("pour_count")) for name, venv in envs.items()}
        for r in range(args.rounds):
            for name in rng.permutation(list(envs)) if r else list(envs):
                venv = envs[name]
                t0 = time.perf_counter()
                for _ in range(args.steps_per_round):
                    venv.step(np.stack([venv.action_space.sample() for _ in range(venv.num_envs)]))
                wall[name] += time.perf_counter() - t0
                steps[name] += args.steps_per_round * venv.num_envs
        pours = {name: sum(venv.get_attr("pour_count")) - start[name] for name, venv in envs.items()}
    finally:
        for venv in envs.values():
            venv.close()
    rows = {
        name: {
            "env_steps": steps[name],
            "pours": pours[name],
            "wall_s": wall[name],
            "pours_per_env_step": pours[name] / steps[name],
            "pours_per_s": pours[name] / wall[name],
            "env_steps_per_s": steps[name] / wall[name],
        }
        for name in envs
    }
    result: dict[str, Any] = {"command": command_line(), "machine": machine(), "rows": rows}
    one = rows.get("v1, 1 worker")
    for key, name in (("two", "v1, 2 workers (SubprocVecEnv)"), ("four", "v1, 4 workers (SubprocVecEnv)")):
        if one is not None and name in rows:
            result[f"{key}_workers_over_one_pours_per_s"] = rows[name]["pours_per_s"] / one["pours_per_s"]
    write_json(args.out, result)
    for name, row in rows.items():
        print(
            f"{name:>32}: {row['pours_per_env_step']:.2f} pours per env step, "
            f"{row['pours_per_s']:.2f} pours/s, {row['env_steps_per_s']:.2f} env steps/s"
        )
    for key in ("two", "four"):
        if f"{key}_workers_over_one_pours_per_s" in result:
            print(f"pours/s, {key} workers over one: {result[f'{key}_workers_over_one_pours_per_s']:.2f}x")
    return result


if __name__ == "__main__":
    main(tyro.cli(Args))
