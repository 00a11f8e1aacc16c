"""The shift test's false alarms and power (benchmarks/PROTOCOL.md, adaptation v2, "The shift
test's false alarms"), measured without simulation on design pools only.

The adaptive agent tests RV and S once its retries reach 3 and then whenever they have grown by
half (``agent_test_points``: 3, 5, 8, 12, 18, 27, 41). Here each test point is met by random
subsamples of a design world's 1,000 unselected val-like pours (``pouring_env/data/worlds``;
the shipped world's are data/val's trials 0-999), and both tests are run on the same subsample
(paired): the likelihood ratio against chi-squared (``test="lr"``, the frozen agent's) and the
test against the ensemble's own spread (``test="ensemble"``). A subsample alarms when RV or S is
rejected at ``alpha`` (the agent corrects on either).

* Shipped world: the false-alarm rate per test point (``null_subsamples`` each) and pooled over
  them, with Wilson intervals, and both tests on all 1,000 pours.
* Shifted design worlds (lip-back, sticky, big-marbles, fast-tilt): the rejection rate per node
  and test point (``power_subsamples`` each), the power that a calibration costs.

Decision rule (pre-registered): the ensemble test is adopted only if its pooled false-alarm rate
has a Wilson interval whose lower end is below 0.02.

One record per (world, size, subsample) in ``<out>/shift-calibration.jsonl`` (resumable; the
header line fixes the settings and the shipped ensemble's fingerprint, and a run with others
refuses to append); the summary ``shift-calibration.json`` / ``.md`` / ``.png`` is recomputed
from the records alone (``summarize``).
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np
import torch

from benchmarks import RESULTS
from benchmarks.world_shift import VAL_POURS, world_pours
from causal_agent.agents.adaptive import ALPHA, L2, NODES, TestKind, mechanism_tests, pour_rows
from causal_agent.agents.expected_return import load_shipped_ensemble
from causal_agent.core.ensemble import ModelEnsemble
from pouring_env.analysis import wilson_interval
from pouring_env.fingerprint import fingerprint
from pouring_env.paths import data_root
from pouring_env.provenance import command_line, machine, write_json
from pouring_env.records import RecordStore
from pouring_env.worlds import SHIPPED

TESTS: Final[tuple[TestKind, ...]] = ("lr", "ensemble")
POWER_WORLDS: Final = ("lip-back", "sticky", "big-marbles", "fast-tilt")
POOL: Final = VAL_POURS
ADOPT_BELOW: Final = 0.02
"""The decision rule: a calibration is adopted if its pooled false-alarm rate's Wilson lower
end is below this."""
OUT: Final = RESULTS / "adaptation"


def agent_test_points(min_rows: int = 3, growth: float = 1.5, up_to: int = 41) -> tuple[int, ...]:
    """The retry counts at which ``AdaptiveAgent`` first can test (it tests once it holds at
    least ``growth`` times the rows of its last test), up to ``up_to``."""
    points = [min_rows]
    while (n := math.ceil(growth * points[-1])) <= up_to:
        points.append(n)
    return tuple(points)


@dataclass
class ShiftCalibration:
    """The study's settings (its command line's flags).

    Args:
        out: Folder of the records and the summary.
        sizes: Subsample sizes (the agent's test points).
        null_subsamples: Subsamples per size in the shipped world.
        power_subsamples: Subsamples per size in each shifted world.
        worlds: The shifted design worlds (power).
        alpha: The tests' level (the agent's).
        l2: The offsets' penalty in the statistic (the agent's).
        seed: Seed of the subsamples.
    """

    out: Path = OUT
    sizes: tuple[int, ...] = field(default_factory=agent_test_points)
    null_subsamples: int = 60
    power_subsamples: int = 20
    worlds: tuple[str, ...] = POWER_WORLDS
    alpha: float = ALPHA
    l2: float = L2
    seed: int = 0

    def __post_init__(self) -> None:
        if not self.sizes or min(self.sizes) < 1 or max(self.sizes) > POOL:
            raise ValueError(f"sizes must lie in [1, {POOL}], got {self.sizes}")
        if self.null_subsamples < 1 or self.power_subsamples < 0:
            raise ValueError(
                f"null_subsamples must be >= 1 and power_subsamples >= 0, got "
                f"{self.null_subsamples} and {self.power_subsamples}"
            )
        if not 0.0 < self.alpha < 1.0:
            raise ValueError(f"alpha must be in (0, 1), got {self.alpha}")
        if SHIPPED in self.worlds:
            raise ValueError(f"worlds are the shifted ones; {SHIPPED!r} is always the null world")

    @property
    def records(self) -> Path:
        return self.out / "shift-calibration.jsonl"


def pool(world: str) -> dict[str, np.ndarray]:
    """A design world's 1,000 unselected val-like pours as the model's rows, in trial order
    (``world_shift.world_pours``)."""
    df = world_pours(data_root() / "worlds", world, "val")
    if len(df) != POOL:
        raise ValueError(f"{world}: expected {POOL} val-like pours, found {len(df)}")
    return pour_rows(df["rc"], df["fu"], df["rd"], df["rv"], df["spilled"])


def subsample(world: str, size: int, index: int, seed: int = 0) -> np.ndarray:
    """The trial indices of subsample ``index`` of ``size`` pours (without replacement); it
    depends only on (seed, world, size, index)."""
    if size == POOL:
        return np.arange(POOL)
    rng = np.random.default_rng([seed, zlib.crc32(world.encode()), size, index])
    return np.sort(rng.choice(POOL, size, replace=False))


def _header(args: ShiftCalibration, ensemble: ModelEnsemble) -> dict[str, Any]:
    return {
        "header": True,
        "alpha": args.alpha,
        "l2": args.l2,
        "seed": args.seed,
        "ensemble": fingerprint(ensemble),
    }


def read_records(path: Path) -> tuple[dict[str, Any] | None, list[dict[str, Any]]]:
    """The header and the records of ``path`` (none if it does not exist), read as a
    ``RecordStore``: a last line cut by a kill is left out (the run redoes that subsample), a bad
    line anywhere else is corruption (``RecordsCorrupt``)."""
    out = RecordStore(path).read()
    header = out[0] if out and out[0].get("header") else None
    return header, [r for r in out if not r.get("header")]


def _jobs(args: ShiftCalibration) -> Iterator[tuple[str, int, int]]:
    for world, count in [(SHIPPED, args.null_subsamples), *((w, args.power_subsamples) for w in args.worlds)]:
        for size in args.sizes:
            for index in range(count):
                yield world, size, index
        yield world, POOL, 0


def run_shift_calibration(
    args: ShiftCalibration, progress: Callable[[Iterator[Any], int], Iterator[Any]] | None = None
) -> dict[str, Any]:
    """Every missing record, appended as it is made; then the summary, written and returned."""
    torch.set_num_threads(1)
    ensemble = load_shipped_ensemble()
    header = _header(args, ensemble)
    old_header, done = read_records(args.records)
    if old_header is not None and old_header != header:
        raise ValueError(
            f"{args.records} was made with other settings or another shipped ensemble "
            f"({old_header} against {header}); give another --out to start fresh"
        )
    store = RecordStore(args.records)
    if old_header is None:  # nothing, or records without the header that says what made them
        args.records.unlink(missing_ok=True)
        done = []
    have = {(r["world"], r["size"], r["index"]) for r in done}
    jobs = [j for j in _jobs(args) if j not in have]
    pools: dict[str, dict[str, np.ndarray]] = {}
    if progress is None:
        from tqdm import tqdm

        def progress(it: Iterator[Any], total: int) -> Iterator[Any]:
            return iter(tqdm(it, total=total, desc="shift tests", unit="subsample"))

    with store:
        if old_header is None:
            store.append(header)
        for world, size, index in progress(iter(jobs), len(jobs)):
            rows = pools.setdefault(world, pool(world))
            idx = subsample(world, size, index, args.seed)
            sub = {k: v[idx] for k, v in rows.items()}
            p = {t: mechanism_tests(ensemble, sub, args.l2, test=t) for t in TESTS}
            trials = idx.tolist() if size < POOL else None
            store.append({"world": world, "size": size, "index": index, "trials": trials, "p": p})
    result = summarize(read_records(args.records)[1], args.alpha, args.sizes)
    result.update(command=command_line(), machine=machine(), settings={**asdict(args), "out": str(args.out)})
    write_json(args.out / "shift-calibration.json", result)
    (args.out / "shift-calibration.md").write_text(markdown(result))
    plot(result, args.out / "shift-calibration.png")
    return result


def rate(hits: int, n: int) -> dict[str, Any]:
    lo, hi = wilson_interval(hits, n)
    return {"rejected": hits, "n": n, "rate": hits / n if n else float("nan"), "wilson": [lo, hi]}


def summarize(records: Sequence[Mapping[str, Any]], alpha: float, sizes: Sequence[int]) -> dict[str, Any]:
    """False alarms (shipped world) and rejection rates (the others) per test and size, pooled
    over the test points, both tests' verdicts on all 1,000 pours, and the decision."""
    worlds = list(dict.fromkeys(r["world"] for r in records))
    out: dict[str, Any] = {"alpha": alpha, "sizes": list(sizes), "worlds": {}}
    for world in worlds:
        mine = [r for r in records if r["world"] == world]
        entry: dict[str, Any] = {}
        for test in TESTS:
            per_size: dict[str, Any] = {}
            pooled = {k: 0 for k in ("any", *NODES)}
            total = 0
            for size in sizes:
                rs = [r for r in mine if r["size"] == size]
                hits = {n: sum(r["p"][test][n] < alpha for r in rs) for n in NODES}
                hits["any"] = sum(any(r["p"][test][n] < alpha for n in NODES) for r in rs)
                per_size[str(size)] = {k: rate(v, len(rs)) for k, v in hits.items()}
                for k, v in hits.items():
                    pooled[k] += v
                total += len(rs)
            full = [r for r in mine if r["size"] == POOL]
            entry[test] = {
                "per_size": per_size,
                "pooled": {k: rate(v, total) for k, v in pooled.items()},
                "all_pours": full[0]["p"][test] if full else None,
            }
        # paired: how often the tests disagree on a subsample (alarm or not)
        sub = [r for r in mine if r["size"] in sizes]
        alarm = {t: [any(r["p"][t][n] < alpha for n in NODES) for r in sub] for t in TESTS}
        entry["disagree"] = {
            "lr_only": sum(a and not b for a, b in zip(alarm["lr"], alarm["ensemble"], strict=True)),
            "ensemble_only": sum(b and not a for a, b in zip(alarm["lr"], alarm["ensemble"], strict=True)),
            "n": len(sub),
        }
        out["worlds"][world] = entry
    if SHIPPED in out["worlds"]:
        lo = out["worlds"][SHIPPED]["ensemble"]["pooled"]["any"]["wilson"][0]
        out["decision"] = {
            "rule": "the ensemble test is adopted if its pooled false-alarm rate's Wilson lower end "
            f"< {ADOPT_BELOW}",
            "ensemble_lower_end": lo,
            "lr_lower_end": out["worlds"][SHIPPED]["lr"]["pooled"]["any"]["wilson"][0],
            "adopt_ensemble_test": bool(lo < ADOPT_BELOW),
        }
    return out


def cell(r: Mapping[str, Any]) -> str:
    lo, hi = r["wilson"]
    return f"{r['rejected']}/{r['n']} = {r['rate']:.3f} ({lo:.3f}-{hi:.3f})"


def markdown(result: Mapping[str, Any]) -> str:
    alpha = result["alpha"]
    lines = [
        "# The shift test's false alarms and power (design pools only, no simulation)",
        "",
        f"Share of random subsamples of a world's 1,000 unselected val-like pours on which the test "
        f"rejects RV or S at alpha {alpha} (the agent's test points), with Wilson 95% intervals; "
        "`lr`: each member's likelihood ratio against chi-squared (the frozen adaptive-v2), "
        "`ensemble`: against the ensemble's own spread. Both tests on the same subsamples.",
        "",
    ]
    for world, w in result["worlds"].items():
        role = "false alarms (the null world)" if world == SHIPPED else "power (a shifted design world)"
        heads = [f"{t}: {k}" for k in ("RV or S", "RV", "S") for t in TESTS]
        lines += [f"## {world}: {role}", "", "| retries | " + " | ".join(heads) + " |", "|---" * 7 + "|"]
        for size in result["sizes"]:
            cells = [cell(w[t]["per_size"][str(size)][k]) for k in ("any", "RV", "S") for t in TESTS]
            lines.append(f"| {size} | " + " | ".join(cells) + " |")
        cells = [cell(w[t]["pooled"][k]) for k in ("any", "RV", "S") for t in TESTS]
        lines.append("| pooled | " + " | ".join(cells) + " |")
        full = {t: w[t]["all_pours"] for t in TESTS}
        if all(full.values()):
            lines.append(
                "| all 1,000 (p) | "
                + " | ".join(
                    f"{min(full[t].values()):.2g}" if k == "any" else f"{full[t][k]:.2g}"
                    for k in ("any", "RV", "S")
                    for t in TESTS
                )
                + " |"
            )
        d = w["disagree"]
        lines += [
            "",
            f"Paired: lr alarms alone on {d['lr_only']}, the ensemble test alone on {d['ensemble_only']} "
            f"of {d['n']} subsamples.",
            "",
        ]
    if "decision" in result:
        d = result["decision"]
        verdict = "adopted" if d["adopt_ensemble_test"] else "not adopted"
        lines += [
            f"Decision ({d['rule']}): lower end {d['ensemble_lower_end']:.3f} (the likelihood-ratio "
            f"test's {d['lr_lower_end']:.3f}), the ensemble test is {verdict}.",
            "",
        ]
    if "command" in result:
        lines += [f"Command: `{result['command']}`.", ""]
    return "\n".join(lines)


def plot(result: Mapping[str, Any], path: Path) -> None:
    """False alarms in the shipped world (left) and rejection rates in the shifted worlds
    (right), against retries, both tests, with Wilson intervals."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sizes = result["sizes"]
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(10, 4), sharex=True)
    styles = {"lr": "-", "ensemble": "--"}
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, (world, w) in enumerate(result["worlds"].items()):
        ax = ax0 if world == SHIPPED else ax1
        for t in TESTS:
            cells = [w[t]["per_size"][str(s)]["any"] for s in sizes]
            rate = np.array([c["rate"] for c in cells])
            err = np.array([[c["rate"] - c["wilson"][0], c["wilson"][1] - c["rate"]] for c in cells]).T
            label = t if world == SHIPPED else f"{world}, {t}"
            color = colors[TESTS.index(t)] if world == SHIPPED else colors[k % len(colors)]
            ax.errorbar(sizes, rate, yerr=err, ls=styles[t], marker="o", capsize=2, color=color, label=label)
    ax0.axhline(result["alpha"], color="grey", lw=0.8, label=f"alpha {result['alpha']}")
    ax0.set(
        title="shipped world: false alarms", xlabel="retries (test points)", ylabel="share rejecting RV or S"
    )
    ax1.set(title="shifted design worlds: rejections", xlabel="retries (test points)")
    for ax in (ax0, ax1):
        ax.set_xscale("log")
        ax.set_xticks(sizes, [str(n) for n in sizes])
        ax.minorticks_off()
        ax.set_ylim(-0.02, 1.02)
        ax.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
