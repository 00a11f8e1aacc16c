"""The paper's table (its section 5) with the paper's definitions, from our episodes: how often
the per-variable analysis finds an alternative, and how often the retry with it succeeds."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Final

from causal_agent.agents.causal import CausalRetryAgent
from pouring_env.analysis import wilson_interval
from pouring_env.evaluation import Episode
from pouring_env.params import PARAM_NAMES
from pouring_env.suites import Scenario
from pouring_env.task import FailedTrial

PAPER: Final = {
    "alternative_found": {"rc": 0.027, "fu": 0.59, "rd": 0.979},
    "retry_success": {"rd": 0.887, "fu": 0.869},
}
"""The paper's Table: share of spills with an alternative below 0.1, and retry success with it."""


def paper_table(
    episodes: Sequence[Episode], base: CausalRetryAgent, scenarios: Sequence[Scenario], threshold: float = 0.1
) -> dict[str, Any]:
    """The paper's table with the paper's definitions: an alternative is found for a variable
    when its raising region holds a value with predicted P(S) < ``threshold`` (also when P at
    the actual value is already under it, where our agent would rather repeat); retry success
    counts the first retries of ``causal-<variable>`` that changed the variable (repeats left out)."""
    out: dict[str, Any] = {"paper": PAPER, "alternative_found": {}, "retry_success": {}}
    trials = {sc.trial: sc for sc in scenarios}
    for v in PARAM_NAMES:
        found = 0
        for sc in scenarios:
            trial = FailedTrial(rc=sc.params.rc, fu=sc.params.fu, rd=sc.params.rd, rv=sc.rv)
            a = base.explain(trial, variables=(v,), threshold=threshold)[v].analysis
            found += bool((a.actual_cause_mask & (a.contrast < threshold)).any())
        out["alternative_found"][v] = {
            "rate": found / len(scenarios),
            "ci": wilson_interval(found, len(scenarios)),
            "n": len(scenarios),
        }
        firsts = [
            ep.attempts[0]
            for ep in episodes
            if ep.policy == f"causal-{v}" and ep.trial in trials and ep.attempts
        ]
        changed = [a for a in firsts if not a.declined and v in a.changed]
        ok = sum(a.clean for a in changed)
        out["retry_success"][v] = {
            "rate": ok / len(changed) if changed else None,
            "ci": wilson_interval(ok, len(changed)),
            "n": len(changed),
        }
    return out


def paper_table_markdown(table: dict[str, Any]) -> str:
    """The paper's table beside ours, as markdown."""
    lines = [
        "| variable | alternative found (Wilson) | paper | retry success (Wilson) | paper |",
        "|---|---|---|---|---|",
    ]
    for v in PARAM_NAMES:
        f, r = table["alternative_found"][v], table["retry_success"][v]
        rs = (
            "-"
            if r["rate"] is None
            else f"{100 * r['rate']:.1f}% ({100 * r['ci'][0]:.1f}-{100 * r['ci'][1]:.1f}), n={r['n']}"
        )
        paper_rs = PAPER["retry_success"].get(v)
        lines.append(
            f"| {v.upper()} | {100 * f['rate']:.1f}% ({100 * f['ci'][0]:.1f}-{100 * f['ci'][1]:.1f}) | "
            f"{100 * PAPER['alternative_found'][v]:.1f}% | {rs} | "
            + ("-" if paper_rs is None else f"{100 * paper_rs:.1f}%")
            + " |"
        )
    return "\n".join(lines) + "\n"
