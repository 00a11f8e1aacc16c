"""How much a spill's selection biases what a first pour says about RV (adaptation v2's design
try d8), measured on the shipped model itself, no simulation:

``python -m benchmarks.adaptation_design.selection`` (about a minute on one core) writes
``benchmarks/results/adaptation/selection-bias.json``.

A world is made from the shipped model (member 0) with RV's mechanism moved by ``shift``: RV is
drawn from the moved mechanism at the parameters of data/val's first ``pours`` trials, S from the
model's own S mechanism at that RV. Only the spills are kept (a first pour is shown because it
spilled). RV's mechanism is then fine-tuned on them as if they were random samples (``naive``)
and with their selection modelled (``modelled``, ``core.shift.Selected``); the mean moved
location over the kept pours is read against the true shift.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import tyro

from benchmarks import RESULTS
from causal_agent.agents.expected_return import load_shipped_ensemble
from causal_agent.core.shift import fine_tuned_model, selection_fine_tuned_model
from pouring_env.dataset import load_dataset
from pouring_env.provenance import command_line, machine, write_json


@dataclass
class SelectionBias:
    """The measurement's settings (its flags)."""

    shift: float = 0.15
    pours: int = 500
    seed: int = 0
    out: Path = RESULTS / "adaptation" / "selection-bias.json"


def _cols(names: list[str], rows: dict[str, np.ndarray]) -> torch.Tensor:
    return torch.as_tensor(np.stack([rows[n] for n in names], 1), dtype=torch.float32)


def measure(args: SelectionBias) -> dict[str, Any]:
    torch.manual_seed(args.seed)
    model = load_shipped_ensemble().members[0]
    df = load_dataset("val").sort_values("trial").head(args.pours)
    rows = {k.upper(): df[k].to_numpy(float) for k in ("rc", "fu", "rd")}
    g = torch.Generator().manual_seed(args.seed)
    rv_m, s_m = model.mechanisms["RV"], model.mechanisms["S"]
    with torch.no_grad():
        out = rv_m(_cols(model.parents["RV"], rows))
        mu, sd = out[:, 0], out[:, 1].clamp(-7, 3).exp()
        fitted = (rv_m.y_mid + rv_m.y_half * mu).numpy()
        rv = rv_m.y_mid + rv_m.y_half * (mu + sd * torch.randn(len(mu), generator=g)) + args.shift
        rows["RV"] = rv.clamp(rv_m.variable.low, rv_m.variable.high).numpy().astype(float)
        p = s_m.prob_one(_cols(model.parents["S"], rows))
        rows["S"] = (torch.rand(len(p), generator=g) < p).numpy().astype(float)
    kept = rows["S"] == 1
    first = {k: v[kept] for k, v in rows.items()}
    none = {k: v[:0] for k, v in rows.items()}

    def moved(m: Any) -> float:
        with torch.no_grad():
            o = m.mechanisms["RV"](_cols(model.parents["RV"], first))
        return float(np.mean((rv_m.y_mid + rv_m.y_half * o[:, 0]).numpy() - fitted[kept]))

    return {
        "command": command_line(),
        "machine": machine(),
        "true_shift": args.shift,
        "pours": args.pours,
        "kept_spills": int(kept.sum()),
        "rv_sd_median": float(np.median((rv_m.y_half * sd).numpy())),
        "kept_raw_shift": float(np.mean(rows["RV"][kept] - fitted[kept])),
        "naive": moved(fine_tuned_model(model, ["RV"], first)),
        "modelled": moved(selection_fine_tuned_model(model, ["RV"], none, first)),
    }


def main(args: SelectionBias) -> dict[str, Any]:
    result = measure(args)
    write_json(args.out, result)
    print({k: v for k, v in result.items() if k not in ("machine",)})
    return result


if __name__ == "__main__":
    main(tyro.cli(SelectionBias))
