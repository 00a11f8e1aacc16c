"""The paper's model-side figures next to ours, on the held-out test set.

- Spill prediction (paper supplement): P(S | do(RC, FU, RD, RV)) >= 0.5 as a classifier;
  true-positive and true-negative rates (paper: 90.8% and 94.5%).
- Coverage: share of spill trials with an alternative below P = 0.1 for RC / FU / RD
  (paper: 2.7% / 59% / 97.9%).
- Estimator families: the paper's Gaussian for RV against a 5-component mixture density, both
  fitted on ``data/train``: held-out log-likelihood of RV, and calibration of
  P(S | do(RC, FU, RD)) (RV integrated out) by Brier score and a reliability diagram.
- Retry success with RD / FU (paper: 88.7% / 86.9%) is read from the retry benchmark's results
  when present (it is measured in the simulator there).

Run: ``python -m benchmarks.paper_comparison``.
"""

from __future__ import annotations

import itertools
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import tyro
from tqdm.auto import tqdm

from benchmarks.common import command_line, machine, wilson_interval, write_json
from causal_agent.agents import CausalRetryAgent
from causal_agent.pouring import to_model_frame
from pouring_env.dataset import load_dataset
from pouring_env.task import FailedTrial

PAPER = {
    "tp_rate": 0.908,
    "tn_rate": 0.945,
    "coverage": {"rc": 0.027, "fu": 0.59, "rd": 0.979},
    "retry_success": {"rd": 0.887, "fu": 0.869},
}


@dataclass
class Args:
    train: Path = Path("data/train")
    test: Path = Path("data/test")
    retry_results: Path = Path("benchmarks/results/retry/results.json")
    out: Path = Path("benchmarks/results/paper_comparison.json")
    n_mc: int = 2000


def reliability(p: np.ndarray, y: np.ndarray, bins: int = 10) -> list[dict[str, float]]:
    edges = np.linspace(0, 1, bins + 1)
    out = []
    for lo, hi in itertools.pairwise(edges):
        m = (p >= lo) & (p < hi if hi < 1 else p <= hi)
        if m.any():
            out.append(
                {
                    "bin": (lo + hi) / 2,
                    "predicted": float(p[m].mean()),
                    "observed": float(y[m].mean()),
                    "n": int(m.sum()),
                }
            )
    return out


def main(args: Args) -> dict[str, Any]:
    agent = CausalRetryAgent.load()
    test = load_dataset(args.test)
    y = test["spilled"].to_numpy(dtype=bool)
    # spill prediction with everything observed
    p_all = agent.predict_spill(test, rv=test["rv"].to_numpy())
    pred = p_all >= 0.5
    tp, tn = (pred & y).sum(), (~pred & ~y).sum()
    result: dict[str, Any] = {
        "command": command_line(),
        "machine": machine(),
        "test_trials": len(test),
        "test_spills": int(y.sum()),
        "paper": PAPER,
        "tp_rate": float(tp / y.sum()),
        "tp_ci": wilson_interval(int(tp), int(y.sum())),
        "tn_rate": float(tn / (~y).sum()),
        "tn_ci": wilson_interval(int(tn), int((~y).sum())),
    }
    # coverage of alternatives per variable
    spills = [FailedTrial.from_record(r) for r in test[test["spilled"]].to_dict("records")]
    found = {"rc": 0, "fu": 0, "rd": 0}
    for trial in tqdm(spills, desc="alternatives", unit="trial"):
        for v, e in agent.explain(trial).items():
            found[v] += e.alternative.value is not None
    result["coverage"] = {v: k / len(spills) for v, k in found.items()}
    # estimator families
    train = load_dataset(args.train)
    families = {"gaussian": agent}
    families["mixture"] = CausalRetryAgent.fit(train, families={"RV": "mixture"})
    frame = to_model_frame(test)
    fam_out = {}
    fig, ax = plt.subplots(figsize=(4.5, 4))
    for name, ag in families.items():
        ll = ag.model.log_likelihood(frame)
        p = ag.predict_spill(test, n_mc=args.n_mc)
        rel = reliability(p, y.astype(float))
        fam_out[name] = {
            "heldout_loglik_rv": ll["RV"],
            "heldout_loglik_total": float(sum(ll.values())),
            "brier_p_s_do_rc_fu_rd": float(np.mean((p - y) ** 2)),
            "reliability": rel,
        }
        ax.plot([r["predicted"] for r in rel], [r["observed"] for r in rel], "o-", label=name)
    ax.plot([0, 1], [0, 1], "k:", lw=1)
    ax.set_xlabel("predicted P(S | do(RC, FU, RD))")
    ax.set_ylabel("observed spill rate")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(args.out.with_name("reliability.png"), dpi=110)
    plt.close(fig)
    result["families"] = fam_out
    if args.retry_results.exists():
        retry = json.loads(args.retry_results.read_text())["policies"]
        result["retry_success_given_proposal"] = {
            v: retry[f"causal-{v}"]["first_retry_success_given_proposal"]
            for v in ("rd", "fu")
            if f"causal-{v}" in retry
        }
    write_json(args.out, result)
    print(json.dumps({k: v for k, v in result.items() if k not in ("families", "machine")}, indent=1))
    print({k: {m: v[m] for m in ("heldout_loglik_rv", "brier_p_s_do_rc_fu_rd")} for k, v in fam_out.items()})
    return result


if __name__ == "__main__":
    main(tyro.cli(Args))
