"""The evaluate stage: designs from the run file -> closed-loop sweeps -> /eval, and the report.

Computation lives in :mod:`acc_bench.evaluate` and :mod:`acc_bench.closedloop`; this module
maps the protocol and command-line options onto them, reads and writes the run file, and
assembles the report's sections from what it stored.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from . import evaluate as ev_mod
from . import runfile as rf
from .errors import DataError, RunFileError
from .identify import build_excitation, sim_config
from .jsonable import plain as _plain
from .protocol import Protocol
from .synthesize import design_kwargs, read_design
from .synthesize import summary as design_summary

PAPER_CLAIMS = {
    "reduction_proposed_db": 40.5,
    "reduction_model_based_db": 37.0,
    "improvement_30_65_db": 5.0,
}


@dataclasses.dataclass(frozen=True)
class EvalOptions:
    """What ``acc-bench evaluate`` was asked for."""

    model_error: float = 0.0
    noise: bool = True
    q_values: tuple[float, ...] = ()
    label: str = ""
    estimator_study: bool = False

    @property
    def group(self) -> str:
        if self.label:
            return self.label
        parts = ["main" if self.model_error == 0 else f"model_error_{self.model_error:g}"]
        if not self.noise:
            parts.append("no_noise")
        if self.q_values:
            parts.append("q_" + "_".join(f"{q:.0e}" for q in self.q_values))
        return "_".join(parts)


def _designs(base, path: Path, p: Protocol, opts: EvalOptions):
    """The stored design ``base``, or designs on its model scaled by the model error / for several q."""
    if abs(base.fs_hz - p.bench.fs_hz) > 1e-9:
        raise DataError(f"{path}: the design is for {base.fs_hz:g} Hz but the bench runs at {p.bench.fs_hz:g} Hz; "
                        "run `acc-bench synthesize --force` for this sample rate")
    if opts.model_error == 0 and not opts.q_values:
        return (base,)
    qs = opts.q_values or (float(np.mean(np.diag(base.kalman.Q))),)
    kw = design_kwargs(p.design)
    kw.pop("q", None)
    return ev_mod.study_designs(base.plant, R=base.R, fs_hz=base.fs_hz, q_values=qs, model_error=opts.model_error,
                                design_options=kw)


def run_evaluate(path: Path, p: Protocol, opts: EvalOptions, *, daq: str | None = None, force: bool = False,
                 command: str = "evaluate"):
    """Closed-loop sweeps of every configuration; writes ``/eval/<group>``; returns the Evaluation."""
    url = daq or p.bench.daq
    if url != "sim":
        from .daq.base import parse_backend_url

        kind, _ = parse_backend_url(url)
        if kind != "udp":
            from .errors import BackendError

            raise BackendError(f"{url}: this backend cannot run a closed loop (only the simulated bench and a "
                               "real-time target over udp:// can)")
    group = f"eval/{opts.group}"
    if rf.has_group(path, group) and not force:
        raise RunFileError(f"{path}: /{group} exists; use --force to replace it")
    base = read_design(path)
    designs = _designs(base, path, p, opts)
    cfg = sim_config(p)
    seed = p.sim.seed if p.sim else 0
    rng = np.random.default_rng([seed, 200])
    sweep = build_excitation(p.evaluate.sweep, p.bench.fs_hz, rng)
    configs = ev_mod.configurations(designs, kinds=tuple(p.evaluate.configurations), u_max_v=p.evaluate.u_max_v,
                                    td_enabled=p.design.td_enabled)
    resonance = base.plant.fn_hz  # the identified model's, whatever model the designs use
    if url == "sim":
        evaluation = ev_mod.evaluate_configurations(cfg, configs, sweep, resonance_hz=resonance, noise=opts.noise,
                                                    rng=rng if opts.noise else None,
                                                    n_transient_periods=p.evaluate.sweep.n_transient_periods)
    else:
        evaluation = _evaluate_on_target(url, p, cfg, configs, sweep, resonance, opts)
    th = ev_mod.Thresholds(**dataclasses.asdict(p.evaluate.thresholds))
    checks = ev_mod.check_thresholds(evaluation.metrics, th)
    study = None
    if opts.estimator_study:
        study = ev_mod.estimator_study(cfg, rng=np.random.default_rng([seed, 300]), model=base.plant,
                                       R=base.R, noise_var=cfg.sensors["payload_acc"].noise_var,
                                       noise_mean=cfg.sensors["payload_acc"].noise_mean,
                                       design_options={k: v for k, v in design_kwargs(p.design).items() if k != "q"})
    with rf.transaction(path, command=command) as f:
        write_evaluation(f, group, evaluation, checks, opts, backend=url, replace=force)
        if study is not None:
            rf.write_record(f, "eval/estimator_study", {"rows": json.dumps(_plain(study.as_dicts()))},
                            attrs={"amplitude_v": study.amplitude_v, "duration_s": study.duration_s,
                                   "noise_var": study.noise_var, "fs_hz": study.fs_hz}, replace=True)
    return evaluation, checks, study


def _evaluate_on_target(url, p, cfg, configs, sweep, resonance, opts):
    from . import udp_evaluate

    return udp_evaluate.evaluate_on_target(url, p, cfg, configs, sweep, resonance, opts)


def write_evaluation(f, group: str, evaluation, checks, opts: EvalOptions, *, backend: str, replace: bool) -> None:
    if group in f:
        if not replace:
            raise RunFileError(f"{f.filename}: /{group} exists; use --force to replace it")
        del f[group]
    for r in evaluation.results:
        frf = r.sweep.frf
        rf.write_record(f, f"{group}/{r.name}", {
            "freq_hz": frf.freq_hz, "T": frf.H, "coherence": frf.coherence, "sigma": frf.sigma,
            "excited": frf.excited, "T_predicted": r.T_predicted,
            "dense_freq_hz": evaluation.dense_freq_hz, "dense_T_predicted": evaluation.dense_predicted[r.name],
        }, units={"freq_hz": "Hz", "dense_freq_hz": "Hz", "T": "(m/s^2)/(m/s^2)", "T_predicted": "(m/s^2)/(m/s^2)",
                  "dense_T_predicted": "(m/s^2)/(m/s^2)", "sigma": "(m/s^2)/(m/s^2)"},
            attrs={"kind": r.kind, "q": r.q if r.q is not None else math.nan,
                   "metrics": json.dumps(_plain(evaluation.metric(r.name).as_dict())),
                   "rms_payload_mps2": r.sweep.rms_payload_mps2, "n_saturated": r.sweep.record.n_saturated},
            dims={"T": "freq_hz", "coherence": "freq_hz", "T_predicted": "freq_hz"})
    g = f[group]
    g.attrs.update({
        "source": "design/acc", "backend": backend, "resonance_hz": evaluation.resonance_hz,
        "noise": bool(evaluation.noise), "model_error": opts.model_error,
        "configurations": json.dumps(list(evaluation.names)),
        "thresholds": json.dumps(_plain([dataclasses.asdict(c) for c in checks])),
    })


def read_evaluation(path: Path, group: str) -> dict[str, Any]:
    """The stored evaluation: per configuration arrays and metrics, plus the group's attrs."""
    attrs = rf.read_attrs(path, group)
    names = json.loads(attrs["configurations"])
    out = {"attrs": attrs, "configs": {}}
    for name in names:
        arrays, a, _ = rf.read_record(path, f"{group}/{name}")
        arrays["metrics"] = json.loads(a["metrics"])
        arrays["kind"] = a["kind"]
        out["configs"][name] = arrays
    out["thresholds"] = json.loads(attrs.get("thresholds", "[]"))
    return out


def metrics_rows(evaluation) -> list[dict[str, Any]]:
    return [_plain(m.as_dict()) for m in evaluation.metrics]


def write_metrics_csv(path: Path, rows: Sequence[dict[str, Any]]) -> Path:
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        for row in rows:
            w.writerow({k: ("" if v is None else v) for k, v in row.items()})
    return path


def metrics_table_text(evaluation) -> str:
    head = (f"  {'configuration':<18}{'T at f_n':>10}{'reduction':>11}{'mean 30-65':>12}{'mean 10-100':>13}"
            f"{'RMS red.':>10}{'peak':>16}{'GM':>9}{'PM':>9}{'meas-pred':>11}")
    units = (f"  {'':<18}{'dB':>10}{'dB':>11}{'dB':>12}{'dB':>13}{'dB':>10}{'dB @ Hz':>16}{'dB':>9}{'deg':>9}"
             f"{'max dB':>11}")
    lines = [f"closed-loop transmissibility at the identified resonance {evaluation.resonance_hz:.2f} Hz "
             f"({'with' if evaluation.noise else 'without'} sensor noise)", "", head, units]

    def g(x, spec=".1f"):
        return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else (
            "inf" if isinstance(x, float) and math.isinf(x) else format(x, spec))

    for m in evaluation.metrics:
        lines.append(f"  {m.name:<18}{g(m.T_resonance_db):>10}{g(m.reduction_resonance_db):>11}{g(m.mean_db_30_65):>12}"
                     f"{g(m.mean_db_10_100):>13}{g(m.rms_reduction_db):>10}"
                     f"{g(m.peak_db) + ' @ ' + g(m.peak_hz):>16}{g(m.gain_margin_db):>9}{g(m.phase_margin_deg):>9}"
                     f"{g(m.agreement_max_db, '.2f'):>11}")
    return "\n".join(lines)


# ----------------------------------------------------------------------------- the report
def write_report(path: Path, p: Protocol, evaluation, checks, study, opts: EvalOptions, outdir: Path) -> Path:
    """The HTML report (figures embedded), its PNGs and the metrics CSV in ``outdir``."""
    from . import identify as ident
    from . import report as R
    from .plots import evaluate as plots_eval
    from .plots.evaluate import configuration_label
    from .plots import synthesis as plots_syn
    from .synthesis import design_response

    outdir.mkdir(parents=True, exist_ok=True)
    root = rf.read_attrs(path)
    prov = rf.read_attrs(path, "provenance")
    proto_attrs = rf.read_attrs(path, "protocol")
    design = read_design(path)
    sections: list[R.Section] = []

    # --- summary
    def metric(name: str, field: str) -> float | None:
        try:
            return getattr(evaluation.metric(name), field)
        except KeyError:
            return None

    red_p, red_m = metric("proposed", "reduction_resonance_db"), metric("model_based", "reduction_resonance_db")
    imp = metric("proposed", "improvement_30_65_vs_model_based_db")
    summary_rows = [
        ["resonance reduction, proposed ACC (Kalman)", R.fmt(red_p, ".1f", "dB"), f"about {PAPER_CLAIMS['reduction_proposed_db']} dB"],
        ["resonance reduction, model-based ACC (Luenberger)", R.fmt(red_m, ".1f", "dB"), f"about {PAPER_CLAIMS['reduction_model_based_db']} dB"],
        ["proposed better than model-based, mean over 30-65 Hz", R.fmt(imp, ".1f", "dB"), f"more than {PAPER_CLAIMS['improvement_30_65_db']} dB"],
    ]
    sections.append(R.Section("Summary", paragraphs=[
        f"Closed-loop transmissibility of the {p.name!r} bench ({root.get('backend')} backend) at "
        f"{p.bench.fs_hz:g} Hz, the controller designed on the identified model"
        + (f" with k and c scaled by {1 - opts.model_error:g}" if opts.model_error else "")
        + f", {'with' if evaluation.noise else 'without'} sensor noise. Resonance of the identified model: "
        f"{evaluation.resonance_hz:.2f} Hz."],
        blocks=[R.Table(["quantity", "this run", "paper (experiment, section 5.4)"], summary_rows, text_cols=(0, 2))]))

    # --- provenance
    prov_rows = [
        ["protocol", f"{p.name} ({proto_attrs.get('path')})"], ["protocol sha256", proto_attrs.get("sha256", "")],
        ["overrides", ", ".join(json.loads(proto_attrs.get("overrides", "[]"))) or "none"],
        ["run id", root.get("run_id", "")], ["created", root.get("created_utc", "")],
        ["backend", root.get("backend", "")], ["seed", str(root.get("seed", "-"))],
        ["acc-bench", root.get("acc_bench_version", "")],
        ["Python / NumPy / SciPy / python-control / h5py", " / ".join(str(prov.get(k, "?")) for k in ("python", "numpy", "scipy", "control", "h5py"))],
        ["platform", prov.get("platform", "")],
    ]
    sections.append(R.Section("Provenance", blocks=[R.Table(["item", "value"], prov_rows, text_cols=(0, 1))]))

    # --- identification
    if rf.has_group(path, "fit/plant"):
        s = ident.summary(path)
        truth = s.get("truth") or {}
        rows = []
        for label, key, unit in (("k", "k_n_per_m", "N/m"), ("c", "c_ns_per_m", "N s/m"), ("k_u", "ku_n_per_v", "N/V"),
                                 ("f_n", "fn_hz", "Hz"), ("zeta", "zeta", "-"), ("noise mean", "noise_mean", "m/s^2"),
                                 ("noise variance", "noise_var", "(m/s^2)^2")):
            q = s.get(key)
            if not q:
                continue
            ci = q.get("ci95", [None, None])
            t = truth.get(key)
            if key in ("noise_mean", "noise_var"):
                sens = truth.get("sensors")
                sens = json.loads(sens) if isinstance(sens, str) else sens
                t = (sens or {}).get("payload_acc", {}).get(key)
            rows.append([f"{label} [{unit}]", R.fmt(q["value"], ".6g"), R.fmt(q.get("stderr"), ".2g"),
                         f"{R.fmt(ci[0], '.6g')} .. {R.fmt(ci[1], '.6g')}", R.fmt(t, ".6g") if t is not None else "-"])
        fit = s.get("fit", {})
        figs = ident.write_figures(path, p, outdir)
        captions = {"frf_primary.png": "Primary channel FRF (base to payload acceleration) with the joint fit, its 95 % band and the coherence.",
                    "frf_secondary.png": "Secondary channel FRF (coil volts to payload acceleration) with the fit and coherence.",
                    "noise_base_acc.png": "Base accelerometer noise: record, histogram with the fitted normal, PSD.",
                    "noise_payload_acc.png": "Payload accelerometer noise: record, histogram with the fitted normal, PSD; R for the Kalman filter."}
        sections.append(R.Section("Identification", paragraphs=[
            f"Joint weighted fit of both channels ({fit.get('n_lines_used')} lines, reduced chi-square "
            f"{R.fmt(fit.get('chi2_red'), '.3g')}, expected {R.fmt(fit.get('chi2_red_expected'), '.3g')} for weights "
            f"estimated from the periods); m = {p.bench.m_kg:g} kg known. Intervals are 95 %."],
            blocks=[R.Table(["quantity", "value", "std. error", "95 % interval", "truth (simulated bench)"], rows)]
            + [R.Figure(f, captions.get(f.name, f.name)) for f in figs]))

    # --- designs
    ds = design_summary(design)
    fig = plots_syn.plot_design_bode(design_response(design))
    bode = outdir / "design_bode.png"
    fig.savefig(bode, dpi=110)
    drows = [["LQR gains k1, k2", f"{ds['k1']:.5g} V/m, {ds['k2']:.5g} V/(m/s)", "Q_l = diag" + str(tuple(ds["lqr"]["Q_l"])) + f", R_l = {ds['lqr']['R_l']:g}"],
             ["Kalman gain (current estimate)", ", ".join(f"{v:.4e}" for v in ds["kalman"]["K_filter"]), f"Q = {np.diag(design.kalman.Q)[0]:.3g} I, R = {ds['kalman']['R']:.4g}"],
             ["Luenberger gain", ", ".join(f"{v:.4e}" for v in ds["luenberger"]["K_filter"]), f"poles {ds['luenberger']['speed_factor']:g}x the LQR loop's speed, zeta {ds['luenberger']['zeta']:g}"],
             ["feedforward", f"alpha = {ds['feedforward']['alpha_rad_s']:.4g} rad/s, n = {ds['feedforward']['n']}", f"{ds['feedforward']['method']} discretisation"],
             ["tracking differentiator", f"r = {ds['td']['r']:.3g}, h0 = {ds['td']['h0_s']:.3g} s", "linear regime for bench signals"]]
    srows = [[f"{r['observer']} ACC", "yes" if r["stable"] else "no", f"{r['spectral_radius']:.6f}",
              R.fmt(r["gain_margin_db"], ".1f", "dB"), R.fmt(r["phase_margin_deg"], ".1f", "deg"), R.fmt(r["modulus_margin"], ".3f")]
             for r in ds["stability"]]
    sections.append(R.Section("Controller designs", blocks=[
        R.Table(["part", "value", "settings"], drows, text_cols=(0, 1, 2)),
        R.Table(["closed loop (on the model)", "stable", "spectral radius", "gain margin", "phase margin", "modulus margin"], srows),
        R.Figure(bode, "Bode plots of the feedforward, the feedback controllers and the loop gains, margins marked.")]))

    # --- transmissibility and metrics
    fig = plots_eval.plot_transmissibility(evaluation)
    ftr = outdir / "transmissibility.png"
    fig.savefig(ftr, dpi=110)
    fig = plots_eval.plot_metrics(evaluation)
    fme = outdir / "metrics.png"
    fig.savefig(fme, dpi=110)
    mrows = []
    for m in evaluation.metrics:
        mrows.append([configuration_label(m.name), R.fmt(m.T_resonance_db, ".1f"), R.fmt(m.reduction_resonance_db, ".1f"),
                      R.fmt(m.mean_db_30_65, ".1f"), R.fmt(m.mean_db_10_100, ".1f"), R.fmt(m.rms_reduction_db, ".1f"),
                      f"{R.fmt(m.peak_db, '.1f')} @ {R.fmt(m.peak_hz, '.1f')}", R.fmt(m.gain_margin_db, ".1f"),
                      R.fmt(m.phase_margin_deg, ".1f"), R.fmt(m.agreement_max_db, ".2f")])
    csv_path = write_metrics_csv(outdir / "metrics.csv", metrics_rows(evaluation))
    blocks: list[Any] = [
        R.Figure(ftr, "Closed-loop transmissibility measured by the sweep (solid) and predicted from the designs and "
                      "the true bench (dashed), with the coherence of the measurement."),
        R.Table(["configuration", "T at f_n [dB]", "reduction [dB]", "mean 30-65 Hz [dB]", "mean 10-100 Hz [dB]",
                 "RMS reduction [dB]", "peak [dB @ Hz]", "gain margin [dB]", "phase margin [deg]",
                 "measured - predicted, max [dB]"], mrows,
                caption=f"Metrics per configuration (also in {csv_path.name}). 'measured - predicted' is over "
                        "10-100 Hz where the coherence exceeds 0.95."),
        R.Figure(fme, "Resonance reduction against passive and mean transmissibility per band."),
    ]
    if checks:
        blocks.append(R.Table(["configuration", "metric", "value", "threshold", "result"],
                              [[configuration_label(c.configuration), c.metric, R.fmt(c.value, ".2f"), f"{c.kind} {R.fmt(c.limit, '.2f')}",
                                "pass" if c.passed else "fail"]
                               for c in checks], caption="Pass/fail thresholds from the protocol."))
    sections.append(R.Section("Closed-loop transmissibility", blocks=blocks))

    if study is not None:
        fig = plots_eval.plot_estimator_study(study)
        fst = outdir / "estimator_study.png"
        fig.savefig(fst, dpi=110)
        rows = [[f"{r.freq_hz:g}", f"{100 * r.model_error:g} %", r.estimator, f"{100 * r.e_acc:.2f}",
                 f"{100 * r.e_vel:.2f}", f"{100 * r.e_disp:.2f}"] for r in study.rows]
        sections.append(R.Section("Kalman-filter tolerance study", paragraphs=[
            f"{study.amplitude_v:g} V sines into the voice coil, no base motion; normalised RMS error (Eq. 37) of the "
            f"estimated payload acceleration, velocity and displacement, accelerometer noise variance "
            f"{study.noise_var:g} (m/s^2)^2."],
            blocks=[R.Figure(fst, "Normalised RMS estimation errors per estimator and model error (the paper's Fig. 4)."),
                    R.Table(["f [Hz]", "model error", "estimator", "acceleration [%]", "velocity [%]", "displacement [%]"], rows)]))

    page = R.render(f"acc-bench report: {p.name}", f"run file {path}", sections,
                    footer=f"acc-bench {root.get('acc_bench_version')}; run {root.get('run_id')}.")
    out = outdir / "report.html"
    out.write_text(page, encoding="utf-8")
    return out
