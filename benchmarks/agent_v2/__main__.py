"""The causal agent v2 on the validation set (``benchmarks.agent_v2``): retry episodes on the
design and confirm splits of ``data/val``, calibration, data efficiency, speed. Every design
choice of the agent v2 was made there; ``data/test`` stays sealed.

Run: ``python -m benchmarks.agent_v2 episodes --split design`` (and ``calibration``,
``data-efficiency``, ``speed``; ``--help`` on each). Results: ``benchmarks/results/agent_v2/``.
"""

from __future__ import annotations

import tyro

from benchmarks.agent_v2 import calibration, data_efficiency, episodes, speed


def main() -> None:
    tyro.extras.subcommand_cli_from_dict(
        {
            "episodes": episodes,
            "calibration": calibration,
            "data-efficiency": data_efficiency,
            "speed": speed,
        }
    )


if __name__ == "__main__":
    main()
