"""Figures: the paper's causal-probability curves and actual-causation curves."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from causal_agent.agents.causal import VariableExplanation
from causal_agent.core.model import QueryModel


def _save(fig: plt.Figure, path: str | Path) -> Path:
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def causal_probability_figure(
    model: QueryModel, path: str | Path, n_mc: int = 4000, n_grid: int = 101
) -> Path:
    """P(S|do(RC)), P(S|do(FU)), P(S|do(FU,RV)) for RV = 0.25, 1, 1.5, P(S|do(RV)), P(S|do(RD))."""
    fig, axes = plt.subplots(1, 5, figsize=(18, 3.4), sharey=True)
    for ax, node in zip(axes[[0, 1, 3, 4]], ("RC", "FU", "RV", "RD"), strict=True):
        v = model.variables[node]
        grid = np.linspace(v.low, v.high, n_grid)
        ax.plot(grid, model.prob("S", {node: grid}, n_mc=n_mc))
        ax.set_xlabel(node)
        ax.set_title(f"P(S | do({node}))")
    fu = model.variables["FU"]
    grid = np.linspace(fu.low, fu.high, n_grid)
    for rv in (0.25, 1.0, 1.5):
        axes[2].plot(grid, model.prob("S", {"FU": grid, "RV": rv}, n_mc=n_mc), label=f"RV = {rv}")
    axes[2].set_title("P(S | do(FU, RV))")
    axes[2].set_xlabel("FU")
    axes[2].legend(fontsize=8)
    for ax in axes:
        ax.set_ylim(0, 1.02)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("probability of spillage")
    return _save(fig, path)


def actual_causation_figure(
    explanations: Mapping[str, VariableExplanation], path: str | Path, title: str = ""
) -> Path:
    """One panel per variable: contrastive curve, reference line(s), shaded raising region,
    the actual value and the selected alternative."""
    fig, axes = plt.subplots(1, len(explanations), figsize=(5 * len(explanations), 3.6), squeeze=False)
    for ax, exp in zip(axes[0], explanations.values(), strict=True):
        a = exp.analysis
        ax.plot(a.grid, a.contrast, color="C0", label=f"P(S | do(W=w*, {a.cause}=x'))")
        for subset, ref in a.references.items():
            label = "Z' = {" + ", ".join(subset) + "}"
            ax.axhline(ref, color="C1", ls="--" if subset else "-", lw=1, label=f"reference, {label}")
        ax.fill_between(
            a.grid, 0, 1, where=a.actual_cause_mask, color="C2", alpha=0.15, label="actual cause (raising)"
        )
        ax.axvline(a.actual, color="k", lw=1, label=f"actual {a.cause} = {a.actual:.2f}")
        alt = exp.alternative
        if alt.value is not None:
            ax.plot([alt.value], [alt.probability], "o", color="C3", label=f"alternative {alt.value:.2f}")
        ax.set_xlabel(f"contrastive {a.cause}'")
        ax.set_ylim(0, 1.02)
        ax.set_title(f"{a.cause}: path {' -> '.join(a.path)}" + (" (extrapolated)" if a.extrapolated else ""))
        ax.legend(fontsize=7, loc="best")
        ax.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    return _save(fig, path)
