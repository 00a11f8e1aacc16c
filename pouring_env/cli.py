"""``pouring-spill``: the command line of the project."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from pouring_env.params import PARAM_RANGES, PourParams, sample_params
from pouring_env.sim import SimConfig, SimulationError, result_record

app = typer.Typer(add_completion=False, no_args_is_help=True, help=__doc__)


def _params(rc: float | None, fu: float | None, rd: float | None, seed: int) -> PourParams:
    sampled = sample_params(np.random.default_rng(seed))
    values = {
        "rc": sampled.rc if rc is None else rc,
        "fu": sampled.fu if fu is None else fu,
        "rd": sampled.rd if rd is None else rd,
    }
    try:
        return PourParams.from_mapping(values)
    except ValueError as err:
        raise typer.BadParameter(str(err)) from err


@app.command()
def pour(
    rc: Annotated[
        float | None, typer.Option(help=f"target/source capacity {PARAM_RANGES['rc']}; sampled if unset")
    ] = None,
    fu: Annotated[
        float | None, typer.Option(help=f"source fullness {PARAM_RANGES['fu']}; sampled if unset")
    ] = None,
    rd: Annotated[
        float | None, typer.Option(help=f"target/source rim diameter {PARAM_RANGES['rd']}; sampled if unset")
    ] = None,
    seed: Annotated[int, typer.Option(help="seeds sampled parameters and the marble arrangement")] = 0,
    video: Annotated[
        Path | None, typer.Option(help="save the pour as .mp4 or .gif (needs headless GL)")
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="print the full record as JSON")] = False,
) -> None:
    """Run one pour with given or sampled (Table 1) parameters and print the outcome."""
    params = _params(rc, fu, rd, seed)
    try:
        if video is not None:
            from pouring_env.render import record_pour, save_video

            result, frames = record_pour(params, seed)
            save_video(frames, video)
        else:
            from pouring_env.sim import simulate_pour

            result = simulate_pour(params, seed)
    except SimulationError as err:
        typer.echo(f"invalid pour: {err}", err=True)
        raise typer.Exit(code=2) from err
    if as_json:
        typer.echo(json.dumps(result_record(result), indent=2))
        return
    o, d = result.outcome, result.diagnostics
    typer.echo(
        f"RC={params.rc:.3f} FU={params.fu:.3f} RD={params.rd:.3f} seed={seed}\n"
        f"  spilled: {o.spilled} ({o.spilled_count} of {o.marble_count} marbles, "
        f"{100 * o.spilled_fraction:.1f}%)\n"
        f"  poured: {o.poured_count} marbles, RV={o.rv:.3f}; left in source: {o.remaining_in_source}\n"
        f"  simulated {d.sim_time_s:.2f} s in {d.wall_time_s:.2f} s wall ({d.steps} steps)"
    )
    if video is not None:
        typer.echo(f"  video: {video}")


@app.command()
def generate(
    n: Annotated[int, typer.Option(help="number of trials")],
    out: Annotated[Path, typer.Option(help="dataset directory (created; resumed if it exists)")],
    seed: Annotated[int, typer.Option(help="dataset seed: trial i depends only on (seed, i)")] = 0,
    workers: Annotated[int | None, typer.Option(help="worker processes (default: all cores)")] = None,
    backend: Annotated[str, typer.Option(help="process or ray")] = "process",
    shard_size: Annotated[int, typer.Option(help="trials per shard")] = 100,
) -> None:
    """Generate (or resume) a dataset of paper-distribution trials as checksummed Parquet shards."""
    from pouring_env.dataset import DatasetError
    from pouring_env.dataset import generate as run

    if backend not in ("process", "ray"):
        raise typer.BadParameter(f"backend must be 'process' or 'ray', got {backend!r}")
    try:
        run(n, seed, out, workers=workers, backend=backend, shard_size=shard_size)  # type: ignore[arg-type]
    except (DatasetError, ValueError) as err:
        typer.echo(f"error: {err}", err=True)
        raise typer.Exit(code=2) from err


@app.command("measure-nfull")
def measure_nfull(
    seeds: Annotated[int, typer.Option(help="number of random fillings")] = 6,
) -> None:
    """Measure N_full: marbles that fill the source cup to its rim in this simulator."""
    from pouring_env.geometry import N_FULL
    from pouring_env.sim import measure_n_full

    counts = [measure_n_full(s, config=SimConfig()) for s in range(seeds)]
    typer.echo(f"counts {counts}; mean {np.mean(counts):.1f}; shipped N_FULL = {N_FULL}")


if __name__ == "__main__":  # pragma: no cover
    app()
