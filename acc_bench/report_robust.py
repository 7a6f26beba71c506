"""The HTML report's sections for the Monte Carlo studies stored in a run file (``/robust/*``)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any


def robust_sections(path: Path, outdir: Path) -> list[Any]:
    """One section per ``/robust/<label>``: its summary table and fan chart (none without a study)."""
    from .plots.evaluate import configuration_label
    from .plots.robust import fan_chart
    from .report import Figure, Section, Table
    from .store import robust as store_robust

    out = []
    for label in store_robust.list_robust(path):
        rec = store_robust.read_robust(path, label)
        s = rec.summary
        fig = fan_chart(rec)
        png = outdir / f"robust_{label}.png"
        fig.savefig(png, dpi=110)

        def pr(d: dict) -> str:
            return f"{d['value']:.4f} [{d['ci95'][0]:.4f}, {d['ci95'][1]:.4f}]"

        def pc(d: dict) -> str:
            return " / ".join("-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.1f}"
                              for v in (d["p5"], d["p50"], d["p95"]))

        rows = [[configuration_label(n), pr(c["p_unstable"]), pr(c["p_gm_below_6db"]), pc(c["resonance_reduction_db"]),
                 pc(c["mean_30_65_db"]), pc(c["gain_margin_db"])] for n, c in s["configurations"].items()]
        o = rec.options
        spread = ", ".join(f"{k} +/-{100 * v:g} %" for k, v in zip(("k", "c", "k_u"), o.get("spread", ())) if v)
        mode = o.get("mode")
        out.append(Section(f"Monte Carlo /robust/{label}", paragraphs=[
            f"{s['draws']} plants drawn (seed {s['seed']}) from the fit's covariance"
            + (f", widened by {spread}" if spread else "")
            + (f", with an unmodelled mode at {mode['hz']:g} Hz ({100 * mode['mass_fraction']:g} % of the mass)"
               if mode else "")
            + "; the stored design's controllers on each. Probabilities with Wilson score 95 % intervals; "
              "an unstable draw counts as a gain margin below 6 dB."],
            blocks=[Table(["configuration", "P(unstable)", "P(GM < 6 dB)", "reduction at f_n [dB] 5/50/95 %",
                           "mean 30-65 Hz [dB] 5/50/95 %", "gain margin [dB] 5/50/95 %"], rows, text_cols=(0,)),
                    Figure(png, "Transmissibility over the draws: median and percentile bands per configuration "
                                "(z-domain, from per-line histograms of 0.1 dB bins).")]))
    return out
