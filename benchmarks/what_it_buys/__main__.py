"""``python -m benchmarks.what_it_buys``: the figure and the verdict of ``benchmarks.what_it_buys``
from the committed val-design records (no pour): ``benchmarks/results/what_it_buys/``."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import tyro

from benchmarks.what_it_buys import OUT, markdown, plot, points, verdict
from pouring_env.provenance import command_line, machine, write_json


@dataclass
class Args:
    out: Path = OUT


def main(args: Args) -> dict[str, Any]:
    result: dict[str, Any] = {"command": command_line(), "machine": machine(), **points()}
    result["verdict"] = verdict(result)
    args.out.mkdir(parents=True, exist_ok=True)
    write_json(args.out / "results.json", result)
    (args.out / "results.md").write_text(markdown(result))
    plot(result, args.out / "what_it_buys.png")
    print(markdown(result))
    return result


if __name__ == "__main__":
    main(tyro.cli(Args))
