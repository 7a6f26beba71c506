"""``acc-bench robust`` and ``acc-bench tune``: Monte Carlo over the identified uncertainty and
robust tuning (:mod:`acc_bench.stages.robust`, :mod:`acc_bench.stages.tune`)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Optional

import typer

from .cli_options import ForceOpt, JsonOpt, RunArg, SetOpt, emit, protocol_of

DrawsOpt = Annotated[int, typer.Option("--draws", min=1, help="Number of plants drawn.")]
SeedOpt = Annotated[int, typer.Option("--seed", min=0, help="Root seed of the draws.")]
SpreadOpt = Annotated[Optional[str], typer.Option(
    "--spread", help="Uniform +/- widening in percent, e.g. k=30,c=30,ku=10 (missing keys: 0).")]
ModeOpt = Annotated[Optional[str], typer.Option(
    "--mode", help="An unmodelled mode every draw has: HZ,MASS_FRACTION (e.g. 180,0.05).")]
WorkersOpt = Annotated[Optional[int], typer.Option("--workers", min=1, help="Local processes (default: all cores).")]
SchedulerOpt = Annotated[Optional[str], typer.Option(
    "--scheduler", help="Run on a dask.distributed cluster: tcp://HOST:PORT of its scheduler.")]


def robust(
    run: RunArg,
    draws: DrawsOpt = 1000,
    seed: SeedOpt = 0,
    spread: SpreadOpt = None,
    mode: ModeOpt = None,
    time_domain: Annotated[bool, typer.Option("--time-domain", metavar="",
                                              help="Also run the swept closed-loop simulation (saturation, noise) "
                                                   "on the first draws.")] = False,
    time_domain_draws: Annotated[int, typer.Option("--time-domain-draws", min=1,
                                                   help="How many draws --time-domain simulates.")] = 20,
    noise: Annotated[bool, typer.Option("--noise/--no-noise", metavar="",
                                        help="Sensor noise in the --time-domain runs.")] = True,
    workers: WorkersOpt = None,
    scheduler: SchedulerOpt = None,
    label: Annotated[str, typer.Option("--label", help="Name of the /robust group.")] = "main",
    set_: SetOpt = None,
    force: ForceOpt = False,
    as_json: JsonOpt = False,
) -> None:
    """Monte Carlo over the fit's covariance (+ spreads, + a mode): stability, margins and isolation
    of feedforward, model-based and proposed ACC; writes /robust/LABEL."""
    from .errors import DataError
    from .stages import robust as rs

    if workers is not None and scheduler is not None:
        raise DataError("--workers and --scheduler exclude each other")
    p = protocol_of(run, set_)
    opts = rs.RobustOptions(draws=draws, seed=seed, spread=rs.parse_spread(spread), mode=rs.parse_mode(mode),
                            time_domain=time_domain, time_domain_draws=time_domain_draws, noise=noise, workers=workers,
                            scheduler=scheduler, label=label)
    summary, _ = rs.run_robust(run, p, opts, force=force, progress=rs.Progress(enabled=not as_json),
                               command=f"robust --draws {draws} --seed {seed}" + (f" --spread {spread}" if spread else "")
                               + (f" --mode {mode}" if mode else ""))
    obj: dict[str, Any] = {"run": str(run), "group": f"robust/{label}", **summary}
    emit(obj, as_json, f"/robust/{label}: " + rs.summary_text(summary))


def register(app: typer.Typer) -> None:
    """Add ``robust`` to the app."""
    app.command("robust")(robust)
