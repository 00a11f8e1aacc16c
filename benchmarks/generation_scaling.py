"""Dataset generation throughput with 1 and with 2 worker processes (scaling efficiency).

Both runs generate the same trials (same seed, so the same work) side by side in this command.
Run on an otherwise idle machine: ``python -m benchmarks.generation_scaling``.
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import tyro

from pouring_env.dataset import generate
from pouring_env.provenance import command_line, machine, write_json


@dataclass
class Args:
    n: int = 40
    seed: int = 77
    max_workers: int = 2
    out: Path = Path("benchmarks/results/generation_scaling.json")


def main(args: Args) -> dict[str, Any]:
    rates = {}
    for workers in range(1, args.max_workers + 1):
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            generate(args.n, args.seed, Path(tmp) / "ds", workers=workers, progress=False)
            rates[workers] = args.n / (time.perf_counter() - t0)
        print(f"{workers} worker(s): {rates[workers]:.2f} pours/s", flush=True)
    top = args.max_workers
    result = {
        "command": command_line(),
        "machine": machine(),
        "trials": args.n,
        "pours_per_s": rates,
        "speedup": rates[top] / rates[1],
        "scaling_efficiency": rates[top] / rates[1] / top,
    }
    write_json(args.out, result)
    print(result)
    return result


if __name__ == "__main__":
    main(tyro.cli(Args))
