"""The reproduction table's lab-bench rows: identify -> synthesize -> evaluate on
``protocols/lab_bench.toml`` (a realistic bench, :mod:`acc_bench.sim_imperfections`), and whether
its imperfections bring the absolute resonance reductions near the experiment's.

The rows compare the lab bench's reductions with the paper's and with the exact-model paper
bench's (the table's ``exp_reduction_*`` rows), and name what the lab bench's evaluation
includes: its closed loop is linear (the plate mode and the identified model; not the nonlinear
forces nor the sensor dynamics).
"""

from __future__ import annotations

import dataclasses
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..constants import PAPER_PROTOCOL_FILE

#: The lab bench's protocol (beside the paper's).
LAB_PROTOCOL_FILE = Path(PAPER_PROTOCOL_FILE).with_name("lab_bench.toml")


@dataclasses.dataclass(frozen=True)
class LabBenchResult:
    """What the lab-bench chain found.

    Attributes
    ----------
    reduction_db : configuration -> resonance reduction, dB.
    structure, adequate, adequacy_reason : the identified structure and its verdict.
    nonlinearity_detected, nonlinearity_kind : the detection multisine's verdict.
    identified : k, c, k_u (and the mode's parameters) as identified.
    ignored_by_closed_loop : the imperfections evaluate's linear closed loop leaves out.
    """

    reduction_db: dict[str, float]
    structure: str
    adequate: bool
    adequacy_reason: str
    nonlinearity_detected: bool | None
    nonlinearity_kind: str | None
    identified: dict[str, float]
    ignored_by_closed_loop: list[str]


def run_lab_bench(*, seed: int = 1, overrides: Sequence[str] = (), protocol_path: Path | str = LAB_PROTOCOL_FILE
                  ) -> LabBenchResult:
    """identify -> synthesize -> evaluate on the lab bench in a temporary run file."""
    from .. import protocol as protocol_mod
    from ..sim_imperfections import closed_loop_ignored
    from ..stages import evaluate as ev
    from ..stages import identify as ident
    from ..stages import synthesize as syn_stage

    lp = protocol_mod.load(protocol_path, overrides=[f"sim.seed={int(seed)}", *overrides])
    p = lp.protocol
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "lab.h5"
        s = ident.run_identify(lp, path, command="paper-figures lab bench")
        syn_stage.synthesize_run(path, p, command="paper-figures lab bench")
        evaluation, _, _ = ev.run_evaluate(path, p, ev.EvalOptions(), command="paper-figures lab bench")
    red = {m.name: float(m.reduction_resonance_db) for m in evaluation.metrics}
    ident_vals = {k: float(s[k]["value"]) for k in ("k_n_per_m", "c_ns_per_m", "ku_n_per_v", "mode_hz",
                                                     "mode_mass_ratio") if k in s}
    nl: dict[str, Any] = s.get("nonlinearity") or {}
    return LabBenchResult(reduction_db=red, structure=s["model_selection"]["chosen"],
                          adequate=bool(s["adequacy"]["adequate"]), adequacy_reason=s["adequacy"]["reason"],
                          nonlinearity_detected=nl.get("detected"), nonlinearity_kind=nl.get("kind"),
                          identified=ident_vals, ignored_by_closed_loop=closed_loop_ignored(p.sim))


def lab_rows(lab: LabBenchResult, *, paper: dict[str, float], exact: dict[str, float]) -> list[tuple]:
    """The lab-bench rows as ``ReproRow`` argument tuples (id, where, claim, paper, paper_value,
    ours, unit, agree, criterion, reason, noise_dependent, fmt).

    ``exact``: the exact-model paper bench's reductions ("proposed", "model_based").
    """
    rows = []
    ign = ", ".join(lab.ignored_by_closed_loop) or "nothing"
    mode = (f"; plate mode found at {lab.identified['mode_hz']:.1f} Hz, mu = {lab.identified['mode_mass_ratio']:.3f}"
            if "mode_hz" in lab.identified else "")
    nl = ("nonlinearity detected (" + str(lab.nonlinearity_kind) + ")" if lab.nonlinearity_detected
          else "no nonlinearity detected by the detection multisine")
    context = (f"identify: {lab.structure}, {'adequate' if lab.adequate else 'not adequate (' + lab.adequacy_reason + ')'}"
               f"{mode}; {nl}. The closed loop of evaluate is linear: it leaves out {ign}.")
    for key, name in (("proposed", "proposed"), ("model_based", "model-based")):
        pv = paper[f"reduction_{key}_db"]
        ours = lab.reduction_db[key]
        rows.append((f"lab_reduction_{key}", "Sec. 5.4, Fig. 11 (lab bench)",
                     f"resonance reduction, {name} ACC, on the realistic lab bench (protocols/lab_bench.toml)",
                     f"{pv:g}", pv, ours, "dB", abs(ours - pv) <= 2.0,
                     "|ours - paper| <= 2 dB (lab bench: identify -> synthesize -> evaluate)",
                     f"exact-model paper bench {exact[key]:.1f} dB, lab bench {ours:.1f} dB "
                     f"({ours - exact[key]:+.1f} dB): " + (
                         "its imperfections leave the phase balance at the resonance that sets the reduction alone "
                         "(row exp_rate_phase_balance). " if abs(ours - exact[key]) < 2.0 else
                         "its imperfections move the reduction. ") + context, True, ".3g"))
    return rows
