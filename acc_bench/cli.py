"""The ``acc-bench`` command line: thin wrappers that parse, call one stage and print a summary.

Every command prints a human table by default and one JSON object with ``--json``.  Errors are
one line on stderr (``acc-bench: error: ...``) and a non-zero exit status from
:class:`~acc_bench.errors.ExitStatus`.
"""

from __future__ import annotations

import enum
import json
import sys
from pathlib import Path
from typing import Annotated, Any, Optional

import typer

from .errors import AbortedError, AccBenchError, ExitStatus
from .jsonable import plain as _jsonable

app = typer.Typer(
    name="acc-bench",
    help="System identification and experiment workbench for active vibration isolation.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
protocol_app = typer.Typer(help="Protocol files.", no_args_is_help=True)
app.add_typer(protocol_app, name="protocol")

SetOpt = Annotated[
    Optional[list[str]],
    typer.Option("--set", help="Override a protocol value: dotted.key=value (TOML value). Repeatable."),
]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print one JSON object instead of tables.")]
ForceOpt = Annotated[bool, typer.Option("--force", help="Replace existing output or stage groups.")]
DaqOpt = Annotated[
    Optional[str],
    typer.Option("--daq", help="Backend: sim, udp://HOST:PORT, audio:DEVICE, ni:DEVICE (default: the protocol's)."),
]
ProtocolArg = Annotated[Path, typer.Argument(exists=True, dir_okay=False, help="Protocol TOML file.")]
RunArg = Annotated[Path, typer.Argument(help="Run file (HDF5).")]


def emit(obj: dict[str, Any], as_json: bool, text: str) -> None:
    """Print ``obj`` as JSON or ``text`` for a person."""
    if as_json:
        typer.echo(json.dumps(_jsonable(obj), indent=2))
    else:
        typer.echo(text)


def _progress_factory(enabled: bool):
    """A progress callback ``(label) -> callback(done, total)`` drawing a bar on stderr."""
    if not enabled or not sys.stderr.isatty():
        return None

    def make(label: str):
        state = {"last": -1}

        def cb(done: int, total: int) -> None:
            pct = int(100 * done / max(total, 1))
            if pct == state["last"]:
                return
            state["last"] = pct
            n = pct // 4
            sys.stderr.write(f"\r  {label:<22} [{'#' * n}{'.' * (25 - n)}] {pct:3d} %")
            if done >= total:
                sys.stderr.write("\n")
            sys.stderr.flush()

        return cb

    return make


# ============================================================================ protocol
@protocol_app.command("check")
def protocol_check(path: ProtocolArg, set_: SetOpt = None, as_json: JsonOpt = False) -> None:
    """Validate a protocol file without running anything."""
    from . import protocol as P

    lp = P.load(path, overrides=set_ or ())
    p = lp.protocol
    obj = {"ok": True, "file": str(path), "name": p.name, "sha256": lp.sha256,
           "resolved": json.loads(lp.resolved_json())}
    emit(obj, as_json, f"{path}: ok ({p.name}, fs = {p.bench.fs_hz:g} Hz, daq = {p.bench.daq})")


# ============================================================================ inspect
@app.command()
def inspect(run: RunArg, as_json: JsonOpt = False) -> None:
    """Show what a run file holds: provenance, stages, datasets with units, the log."""
    from . import runfile as rf

    s = rf.summary(run)
    lines = [f"{run}  (schema {s['attrs'].get('schema')} v{s['attrs'].get('schema_version')}, "
             f"acc-bench {s['attrs'].get('acc_bench_version')}, backend {s['attrs'].get('backend')}, "
             f"created {s['attrs'].get('created_utc')})"]
    for name, info in s["groups"].items():
        if "status" in info:
            lines.append(f"  /{name:<40} status={info['status']}")
        else:
            lines.append(f"  /{name:<40} {str(tuple(info['shape'])):>14} {info['dtype']:<10} [{info['units']}]")
    if s["log"]:
        lines.append("log:")
        lines.extend(f"  {x}" for x in s["log"])
    emit(s, as_json, "\n".join(lines))


# ============================================================================ identify
def _load(path: Path, set_: list[str] | None):
    from . import protocol as P

    return P.load(path, overrides=set_ or ())


def _fmt_q(d: dict[str, Any] | None, fmt: str = "{:.6g}") -> str:
    if not d:
        return "-"
    v = fmt.format(d["value"])
    if "stderr" in d and d.get("stderr") is not None:
        lo, hi = d.get("ci95", [None, None])
        return f"{v} +/- {d['stderr']:.2g}  (95 %: {lo:.6g} .. {hi:.6g})"
    return v


def _identify_table(s: dict[str, Any]) -> str:
    rows = [("k", "k_n_per_m", "N/m"), ("c", "c_ns_per_m", "N s/m"), ("k_u", "ku_n_per_v", "N/V"),
            ("f_n", "fn_hz", "Hz"), ("zeta", "zeta", ""), ("noise mean (payload)", "noise_mean", "m/s^2"),
            ("noise variance (payload)", "noise_var", "(m/s^2)^2"), ("R (Kalman)", "R", "(m/s^2)^2")]
    truth = dict(s.get("truth") or {})
    sensors = truth.get("sensors")
    if isinstance(sensors, str):
        sensors = json.loads(sensors)
    if isinstance(sensors, dict) and "payload_acc" in sensors:
        truth["noise_mean"] = sensors["payload_acc"].get("noise_mean")
        truth["noise_var"] = sensors["payload_acc"].get("noise_var")
    out = [f"identified plant  ({s.get('run')}, backend {s.get('backend')})", ""]
    out.append(f"  {'quantity':<38}{'value +/- std. error  (95 % interval)':<60}{'truth (sim)':>12}")
    for label, key, unit in rows:
        t = truth.get(key)
        tt = f"{t:.6g}" if isinstance(t, (int, float)) else ""
        out.append(f"  {label + (' [' + unit + ']' if unit else ''):<38}{_fmt_q(s.get(key)):<60}{tt:>12}")
    fit = s.get("fit", {})
    if fit:
        out.append("")
        out.append(f"  fit: {fit.get('channel')} ({fit.get('model')} secondary model), {fit.get('n_lines_used')} lines, "
                   f"reduced chi2 {fit.get('chi2_red', float('nan')):.3g} "
                   f"(95 % range {fit.get('chi2_range95', [0, 0])[0]:.3g}-{fit.get('chi2_range95', [0, 0])[1]:.3g}); "
                   f"excluded: " + ", ".join(f"{k} {v}" for k, v in fit.get("excluded", {}).items() if v and k != "band"))
    for ch, info in s.get("frf", {}).items():
        if info.get("n_flagged_lines"):
            out.append(f"  warning: {ch}: {info['n_clipped_samples']} clipped samples; "
                       f"{info['n_flagged_lines']} lines flagged and left out of the fit")
    if s.get("figures"):
        out.append("")
        out.append("  figures: " + ", ".join(str(x) for x in s["figures"]))
    return "\n".join(out)


def figures_dir(run: Path) -> Path:
    return run.with_name(run.stem + "_figures")


@app.command()
def identify(
    protocol: ProtocolArg,
    out: Annotated[Path, typer.Option("-o", "--out", help="Run file to create (HDF5).")],
    set_: SetOpt = None,
    daq: DaqOpt = None,
    force: ForceOpt = False,
    figures: Annotated[bool, typer.Option("--figures/--no-figures", help="Write PNG figures beside the run file.")] = True,
    as_json: JsonOpt = False,
) -> None:
    """Sweep both channels, record sensor noise, estimate FRFs, fit k, c, k_u and R."""
    from . import identify as ident

    lp = _load(protocol, set_)
    prog = _progress_factory(not as_json)
    s = ident.run_identify(lp, out, daq=daq, force=force, progress=prog,
                           command="identify " + " ".join(sys.argv[2:]) if sys.argv[1:2] == ["identify"] else "identify")
    if figures:
        s["figures"] = _identify_figures(out, lp.protocol)
    emit(s, as_json, _identify_table(s))


def _identify_figures(run: Path, p) -> list[str]:
    from . import identify as ident

    return [str(x) for x in ident.write_figures(run, p, figures_dir(run))]


@app.command()
def frf(
    run: RunArg,
    estimator: Annotated[Optional[str], typer.Option(help="periodic, H1, H2 or Hv (default: the protocol's).")] = None,
    set_: SetOpt = None,
    force: ForceOpt = False,
    as_json: JsonOpt = False,
) -> None:
    """Estimate the primary and secondary FRFs from a run file's acquisitions."""
    from . import identify as ident
    from . import runfile as rf

    p = _protocol_of(run, set_)
    res = {}
    frfs = {ch: ident.estimate_frf(run, p, ch, estimator=estimator) for ch in ("primary", "secondary")}
    with rf.transaction(run, command=f"frf estimator={estimator or p.identify.frf.estimator}") as f:
        for ch, (r, flagged, info) in frfs.items():
            ident.write_frf(f, ch, r, flagged, info, replace=force)
            res[ch] = {"n_lines": int(r.freq_hz.size), "n_avg": int(r.n_avg), **info}
    emit(res, as_json, "\n".join(f"frf/{ch}: {v['estimator']}, {v['n_lines']} lines, {v['n_avg']} averages, "
                                 f"{v['n_flagged_lines']} flagged" for ch, v in res.items()))


def _protocol_of(run: Path, set_: list[str] | None):
    """The protocol stored in a run file (with optional further overrides)."""
    from . import protocol as P
    from . import runfile as rf

    text = rf.read_text(run, "protocol")
    attrs = rf.read_attrs(run, "protocol")
    stored = json.loads(attrs.get("overrides", "[]"))
    return P.loads(text, where=f"{run}:/protocol", overrides=list(stored) + list(set_ or ()))


@app.command()
def fit(run: RunArg, set_: SetOpt = None, force: ForceOpt = False, as_json: JsonOpt = False) -> None:
    """Fit k, c (m known) and k_u to the stored FRFs, with covariance and 95 % intervals."""
    from . import identify as ident
    from . import runfile as rf

    p = _protocol_of(run, set_)
    fits = ident.fit_plant(run, p)
    with rf.transaction(run, command="fit") as f:
        for label, r in fits.items():
            ident.write_fit(f, label, r, replace=force, source="frf/primary, frf/secondary")
    s = ident.summary(run)
    emit(s, as_json, _identify_table(s))


@app.command()
def noise(run: RunArg, set_: SetOpt = None, force: ForceOpt = False, as_json: JsonOpt = False) -> None:
    """Noise statistics of both accelerometers from the quiet record, and R for the Kalman filter."""
    from . import identify as ident
    from . import runfile as rf

    p = _protocol_of(run, set_)
    stats, group = ident.characterise_noise(run, p)
    with rf.transaction(run, command="noise") as f:
        ident.write_noise(f, stats, replace=force, source=group)
    obj = {ch: s.as_dict() for ch, s in stats.items()}
    obj.update({k: obj["payload_acc"][k] for k in ("noise_mean", "noise_var", "R")})
    emit(obj, as_json, "\n".join(
        f"{ch}: mean {_fmt_q(o['noise_mean'])} m/s^2, variance {_fmt_q(o['noise_var'])} (m/s^2)^2, "
        f"R {o['R']['value']:.4g}, normality p = {o['normality']['p_value']:.3g}"
        for ch, o in obj.items() if ch in stats))


class SweepChannel(str, enum.Enum):
    primary = "primary"
    secondary = "secondary"
    evaluate = "evaluate"


@app.command()
def sweep(
    protocol: ProtocolArg,
    out: Annotated[Path, typer.Option("-o", "--out", help="Output stem: writes STEM.h5, STEM.csv and STEM.png.")],
    channel: Annotated[SweepChannel, typer.Option(help="Which excitation of the protocol.")] = SweepChannel.primary,
    set_: SetOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Generate a protocol's excitation: the drive as HDF5 and CSV, and a plot of it."""
    import numpy as np

    from . import identify as ident
    from . import runfile as rf
    from .plots import signals as plots_signals

    lp = _load(protocol, set_)
    p = lp.protocol
    cfg = {"primary": p.identify.primary, "secondary": p.identify.secondary, "evaluate": p.evaluate.sweep}[channel.value]
    rng = np.random.default_rng([p.sim.seed if p.sim else 0, 100 + (channel.value == "secondary")])
    exc = ident.build_excitation(cfg, p.bench.fs_hz, rng)
    stem = out.with_suffix("")
    stem.parent.mkdir(parents=True, exist_ok=True)
    rf.write_drive_file(stem.with_suffix(".h5"), exc, protocol_text=lp.text, protocol_sha256=lp.sha256)
    t = exc.time_s()
    np.savetxt(stem.with_suffix(".csv"), np.column_stack([t, exc.signal]), delimiter=",",
               header="time_s,drive_v", comments="", fmt="%.9g")
    fig = plots_signals.plot_excitation(exc)
    fig.savefig(stem.with_suffix(".png"), dpi=110)
    obj = {"kind": exc.kind, "fs_hz": exc.fs_hz, "n_samples": exc.n_samples, "duration_s": exc.duration_s,
           "period_samples": exc.period_samples, "n_periods": exc.n_periods, "band_hz": list(exc.band_hz),
           "peak_v": float(np.max(np.abs(exc.signal))), "rms_v": float(np.sqrt(np.mean(exc.signal**2))),
           "files": [str(stem.with_suffix(x)) for x in (".h5", ".csv", ".png")]}
    emit(obj, as_json, f"{exc.kind}: {exc.n_samples} samples at {exc.fs_hz:g} Hz ({exc.duration_s:.2f} s), "
                       f"band {exc.band_hz[0]:g}-{exc.band_hz[1]:g} Hz, peak {obj['peak_v']:.3g} V, "
                       f"RMS {obj['rms_v']:.3g} V\n  " + "\n  ".join(obj["files"]))


# ============================================================================ synthesize
@app.command()
def synthesize(
    source: Annotated[Path, typer.Argument(exists=True, dir_okay=False,
                                           help="Run file from identify, or a plant file (TOML, e.g. data/paper_plant.toml).")],
    out: Annotated[Optional[Path], typer.Option("-o", "--out", help="With a plant file: run file to create for the design.")] = None,
    set_: SetOpt = None,
    allow_unstable: Annotated[bool, typer.Option("--allow-unstable", help="Keep an unstable or marginal design.")] = False,
    force: ForceOpt = False,
    figures: Annotated[bool, typer.Option("--figures/--no-figures", help="Write the Bode figure.")] = True,
    as_json: JsonOpt = False,
) -> None:
    """Design feedforward, LQR, Kalman filter and Luenberger observer, with stability checks."""
    from . import protocol as P
    from . import synthesize as synth

    if source.suffix.lower() == ".toml":
        from .synthesis import load_plant_file

        plant, R, extras = load_plant_file(source)
        # the [design] defaults and --set overrides, validated as a protocol without a bench
        base = 'name = "plant-file"\n[bench]\nm_kg = %r\nfs_hz = %r\ndaq = "none"\n' % (
            plant.m_kg, float(extras.get("fs_hz", 5000.0)))
        proto = P.loads(base, where=str(source), overrides=set_ or ())
        design = synth.synthesize(plant, R, fs_hz=proto.bench.fs_hz, cfg=proto.design, allow_unstable=allow_unstable)
        run = out
        if run is not None:
            text = source.read_text()
            import hashlib

            from . import runfile as rf

            rf.create(run, protocol_text=text, protocol_sha256=hashlib.sha256(text.encode()).hexdigest(),
                      protocol_path=str(source), protocol_resolved_json=json.dumps(P.to_dict(proto)),
                      protocol_name=f"plant file {source.name}", backend="none", force=force)
            synth.write_design(run, design, source=str(source), force=force, command="synthesize " + str(source))
        fig_dir = (run.with_name(run.stem + "_figures") if run else source.with_name(source.stem + "_figures"))
    else:
        run = source
        p = _protocol_of(run, set_)
        plant, R, _ = synth.plant_from_run(run)
        design = synth.synthesize(plant, R, fs_hz=p.bench.fs_hz, cfg=p.design, allow_unstable=allow_unstable)
        synth.write_design(run, design, source="fit/plant, noise/payload_acc", force=force,
                           command="synthesize" + ("".join(f" --set {x}" for x in set_ or ())))
        fig_dir = figures_dir(run)
    s = synth.summary(design)
    if figures:
        from .plots import synthesis as plots_syn
        from .synthesis import design_response

        fig_dir.mkdir(parents=True, exist_ok=True)
        fig = plots_syn.plot_design_bode(design_response(design))
        path = fig_dir / "design_bode.png"
        fig.savefig(path, dpi=110)
        s["figures"] = [str(path)]
    emit(s, as_json, synth.table(s) + ("\n\n  figure: " + s["figures"][0] if s.get("figures") else ""))


# ============================================================================ evaluate
@app.command()
def evaluate(
    run: RunArg,
    report: Annotated[bool, typer.Option("--report", help="Write the HTML report, its PNGs and a metrics CSV.")] = False,
    model_error: Annotated[float, typer.Option("--model-error", min=-0.9, max=0.9,
                                               help="Design on a model with k and c scaled by (1 - E), e.g. 0.2.")] = 0.0,
    noise: Annotated[bool, typer.Option("--noise/--no-noise", help="Sensor noise in the closed-loop simulation.")] = True,
    q: Annotated[Optional[list[float]], typer.Option("--q", help="Kalman q values to compare (repeatable).")] = None,
    estimator_study: Annotated[bool, typer.Option("--estimator-study", help="Also run the paper's Fig. 4 estimator study.")] = False,
    label: Annotated[str, typer.Option(help="Name of the /eval group (default from the options).")] = "",
    set_: SetOpt = None,
    daq: DaqOpt = None,
    force: ForceOpt = False,
    as_json: JsonOpt = False,
) -> None:
    """Closed-loop sweeps (passive, feedforward, model-based ACC, proposed ACC), metrics, report."""
    from . import evaluation_stage as es

    p = _protocol_of(run, set_)
    opts = es.EvalOptions(model_error=model_error, noise=noise, q_values=tuple(q or ()), label=label,
                          estimator_study=estimator_study)
    evaluation, checks, study = es.run_evaluate(run, p, opts, daq=daq, force=force,
                                                command="evaluate" + (f" --model-error {model_error:g}" if model_error else "")
                                                + ("" if noise else " --no-noise"))
    obj: dict[str, Any] = {"run": str(run), "group": f"eval/{opts.group}", "resonance_hz": evaluation.resonance_hz,
                           "noise": evaluation.noise, "model_error": model_error,
                           "metrics": {m.name: m.as_dict() for m in evaluation.metrics},
                           "thresholds": [c.as_dict() for c in checks]}
    text = es.metrics_table_text(evaluation)
    if checks:
        text += "\n\n" + "\n".join(f"  {'PASS' if c.passed else 'FAIL'}  {c.configuration}: {c.metric} = {c.value:.2f} "
                                   f"({c.kind} {c.limit:.2f})" for c in checks)
    if study is not None:
        obj["estimator_study"] = study.as_dicts()
        text += "\n\n" + study.table()
    if report:
        out = es.write_report(run, p, evaluation, checks, study, opts, run.with_name(run.stem + "_report"))
        obj["report"] = str(out)
        text += f"\n\nreport: {out}"
    emit(obj, as_json, text)
    if checks and not all(c.passed for c in checks):
        raise typer.Exit(int(ExitStatus.ERROR))


# ============================================================================ target emulator
@app.command("target-emulator", context_settings={"allow_extra_args": True, "ignore_unknown_options": True},
             add_help_option=False)
def target_emulator(ctx: typer.Context) -> None:
    """The emulated real-time target on loopback (--port P [--protocol FILE] [--loss p] ...; --help for all)."""
    from .daq.target_emulator import main as emulator_main

    code = emulator_main(list(ctx.args))
    if code:
        raise typer.Exit(code)


# ============================================================================ entry point
def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the exit status (errors as one line on stderr)."""
    from typer.exceptions import TyperException

    try:
        app(args=argv, standalone_mode=False, prog_name="acc-bench")
    except AbortedError as exc:
        typer.echo(f"acc-bench: aborted: {exc}", err=True)
        return int(ExitStatus.ABORTED)
    except AccBenchError as exc:
        msg = " ".join(str(exc).split("\n"))
        typer.echo(f"acc-bench: error: {msg}", err=True)
        return int(exc.exit_status)
    except typer.Abort:
        typer.echo("acc-bench: aborted", err=True)
        return int(ExitStatus.ABORTED)
    except typer.Exit as exc:
        return int(exc.exit_code)
    except TyperException as exc:  # usage errors: typer's own message and code
        show = getattr(exc, "show", None)
        if show is not None:
            show()
        else:
            typer.echo(f"acc-bench: error: {exc}", err=True)
        return int(getattr(exc, "exit_code", ExitStatus.USAGE))
    except KeyboardInterrupt:
        typer.echo("acc-bench: aborted by Ctrl-C", err=True)
        return int(ExitStatus.ABORTED)
    return 0


if __name__ == "__main__":  # python -m acc_bench.cli
    sys.exit(main())
