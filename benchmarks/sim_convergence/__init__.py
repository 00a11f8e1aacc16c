"""Does a faster simulator configuration keep the physics? Paired trials against a reference.

The trials are paper-distribution trials (``trial_params(seed, i)``, i = 0 .. n-1). Each
configuration's outcomes are stored once per configuration hash (``store_path``) and appended to
as each pour finishes: a killed run resumes, a longer ``n`` extends, and the reference (half the
shipped timestep, 3x the iterations, a 100x tighter tolerance: ``config.reference_config``) is
simulated once and reused by every candidate.

``compare`` reports, on the trials both have: the paired spill-rate difference (95% bootstrap
interval over trials), binned P(S | do(RC)), P(S | do(FU)), P(S | do(RD)) (RC, FU, RD are
independent roots, so bins of them are interventional) and P(S | RV) with Wilson intervals, and
whether each bin of one lies inside the other's interval; the mean spilled fraction difference;
the per-trial agreement; and the median wall time per pour as recorded (a guide only: speed is
measured side by side by ``benchmarks.sim_levers``). Run: ``python -m benchmarks.sim_convergence``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from pouring_env.analysis import SPILL_CURVE_BINS, bin_masks, bootstrap_mean_ci, wilson_interval
from pouring_env.dataset import TrialTask, map_trials, trial_params
from pouring_env.records import RecordStore
from pouring_env.sim.config import SimConfig


def store_path(out_dir: Path, name: str, config: SimConfig) -> Path:
    """One configuration's outcomes: per name and configuration hash."""
    return out_dir / f"{name}-{config.config_hash()}.jsonl"


KEEP = ("spilled", "spilled_fraction", "rv", "marble_count", "wall_time_s", "sim_time_s", "steps")


def simulate(
    name: str, config: SimConfig, n: int, seed: int, out_dir: Path, workers: int = 2
) -> dict[int, dict[str, Any]]:
    """Outcomes of paper-distribution trials 0 .. n-1 (``trial_params(seed, i)``) under ``config``,
    stored in ``store_path(out_dir, name, config)``: stored ones are reused, the rest simulated
    and appended as each pour finishes (a killed run resumes)."""
    path = store_path(out_dir, name, config)
    done = {int(r["trial"]): r for r in RecordStore(path).read()}
    todo = [i for i in range(n) if i not in done]
    path.parent.mkdir(parents=True, exist_ok=True)
    bar = tqdm(total=len(todo), desc=name, unit="pour")
    tasks = [TrialTask(i, *trial_params(seed, i), config) for i in todo]
    with RecordStore(path) as store:
        for rec in map_trials(tasks, workers):  # streams, a bounded number in flight
            keep = {"trial": rec["trial"]}
            if "invalid_reason" in rec:
                keep["invalid_reason"] = rec["invalid_reason"]
            else:
                keep.update({k: rec[k] for k in KEEP})
            done[rec["trial"]] = keep
            store.append(keep)  # a kill loses at most the pours in flight
            bar.update(1)
    bar.close()
    return done


def compare(ref: dict[int, dict[str, Any]], cand: dict[int, dict[str, Any]], seed: int) -> dict[str, Any]:
    """The candidate against the reference on the trials both simulated validly (module docstring:
    paired spill-rate difference, binned spill curves with Wilson intervals, fraction, agreement)."""
    trials = sorted(t for t in ref.keys() & cand.keys() if "spilled" in ref[t] and "spilled" in cand[t])
    if not trials:
        return {"trials": 0}
    params = np.array([trial_params(seed, t)[0].as_array() for t in trials])
    s_ref = np.array([ref[t]["spilled"] for t in trials], dtype=float)
    s_can = np.array([cand[t]["spilled"] for t in trials], dtype=float)
    f_ref = np.array([ref[t]["spilled_fraction"] for t in trials])
    f_can = np.array([cand[t]["spilled_fraction"] for t in trials])
    rng = np.random.default_rng(0)
    diff = s_can - s_ref
    binned: dict[str, list[dict[str, Any]]] = {}
    all_inside = True
    # RC, FU, RD are the trial's own (the same for both); RV is each configuration's outcome
    rv_ref = np.array([ref[t]["rv"] for t in trials])
    rv_can = np.array([cand[t]["rv"] for t in trials])
    for k, var in enumerate(("rc", "fu", "rd", "rv")):
        rows = []
        x_ref, x_can = (rv_ref, rv_can) if var == "rv" else (params[:, k], params[:, k])
        for (label, in_ref_bin), (_, in_can_bin) in zip(
            bin_masks(x_ref, SPILL_CURVE_BINS[var]), bin_masks(x_can, SPILL_CURVE_BINS[var]), strict=True
        ):
            kr, nr = int(s_ref[in_ref_bin].sum()), int(in_ref_bin.sum())
            kc, nc = int(s_can[in_can_bin].sum()), int(in_can_bin.sum())
            if nr == 0 or nc == 0:
                continue
            ci_r, ci_c = wilson_interval(kr, nr), wilson_interval(kc, nc)
            eps = 1e-9  # Wilson's bounds at k = 0 or k = n are 0 or 1 only up to rounding
            inside = ci_r[0] - eps <= kc / nc <= ci_r[1] + eps and ci_c[0] - eps <= kr / nr <= ci_c[1] + eps
            all_inside &= inside
            rows.append(
                {
                    "bin": label,
                    "reference": [kr, nr, kr / nr, ci_r],
                    "candidate": [kc, nc, kc / nc, ci_c],
                    "inside_each_other": inside,
                }
            )
        binned[var] = rows
    ci = bootstrap_mean_ci(diff, rng)
    wall = [cand[t]["wall_time_s"] for t in trials]
    wall_ref = [ref[t]["wall_time_s"] for t in trials]
    return {
        "trials": len(trials),
        "spill_rate_reference": float(s_ref.mean()),
        "spill_rate_candidate": float(s_can.mean()),
        "spill_rate_diff_pp": 100 * float(diff.mean()),
        "spill_rate_diff_ci_pp": [100 * x for x in ci],
        "diff_ci_inside_2pp": bool(-0.02 <= ci[0] and ci[1] <= 0.02),
        "mean_spilled_fraction_diff_pp": 100 * float((f_can - f_ref).mean()),
        "fraction_within_half_pp": bool(abs(100 * (f_can - f_ref).mean()) <= 0.5),
        "per_trial_agreement": float((diff == 0).mean()),
        "binned": binned,
        "all_bins_inside_each_other": bool(all_inside),
        "median_wall_s_recorded": float(np.median(wall)),
        "median_wall_s_reference_recorded": float(np.median(wall_ref)),
    }
