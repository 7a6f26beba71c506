"""Monte Carlo studies in a run file: ``/robust/<label>``.

Layout of one group (written once, in the stage's single transaction):

* ``theta`` (N, 3): every draw's ``(k, c, k_u)``; attribute ``columns``;
* ``metrics_<configuration>`` (N, 8): every draw's metrics, columns
  :data:`acc_bench.uncertainty.METRICS` (attribute ``columns``);
* ``freq_hz`` (F,) the sweep's lines, ``percentiles`` (P,) and ``T_db_<configuration>`` (F, P):
  percentile curves of 20 log10 |T| per line (from the per-line histograms);
* ``time_domain_draws`` (M,) and ``time_domain_<configuration>`` (M, 3): the swept closed-loop
  simulation's resonance reduction, 30-65 Hz and 10-100 Hz means on a subset (optional);
* attributes ``summary`` (JSON: the ``--json`` object), ``seed``, ``draws``, ``options`` (JSON).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import RunFileError
from ..jsonable import plain
from . import runfile as rf

PARENT = "robust"
METRIC_UNITS = {"spectral_radius": "1", "gain_margin_db": "dB", "phase_margin_deg": "deg", "modulus_margin": "1",
                "resonance_reduction_db": "dB", "mean_30_65_db": "dB", "mean_10_100_db": "dB", "peak_db": "dB"}


def group(label: str) -> str:
    return f"{PARENT}/{label}"


@dataclasses.dataclass(frozen=True)
class StoredRobust:
    """What ``/robust/<label>`` holds (module docstring)."""

    label: str
    theta: np.ndarray
    metrics: dict[str, np.ndarray]
    columns: tuple[str, ...]
    freq_hz: np.ndarray
    percentiles: np.ndarray
    T_db: dict[str, np.ndarray]
    time_domain_draws: np.ndarray | None
    time_domain: dict[str, np.ndarray]
    summary: dict[str, Any]
    options: dict[str, Any]


def write_robust(f: Any, rec: StoredRobust, *, replace: bool) -> None:
    """Write ``rec`` as ``/robust/<label>`` in an open transaction (an existing one needs ``replace``)."""
    arrays: dict[str, Any] = {"theta": rec.theta, "freq_hz": rec.freq_hz, "percentiles": rec.percentiles}
    units = {"theta": "[N/m, N s/m, N/V]", "freq_hz": "Hz", "percentiles": "%"}
    for name, v in rec.metrics.items():
        arrays[f"metrics_{name}"] = v
        units[f"metrics_{name}"] = "[" + ", ".join(METRIC_UNITS[c] for c in rec.columns) + "]"
    for name, v in rec.T_db.items():
        arrays[f"T_db_{name}"] = v
        units[f"T_db_{name}"] = "dB"
    if rec.time_domain_draws is not None:
        arrays["time_domain_draws"] = rec.time_domain_draws
        for name, v in rec.time_domain.items():
            arrays[f"time_domain_{name}"] = v
            units[f"time_domain_{name}"] = "dB"
    attrs = {"summary": json.dumps(plain(rec.summary)), "options": json.dumps(plain(rec.options)),
             "columns": json.dumps(list(rec.columns)), "configurations": json.dumps(list(rec.metrics)),
             "seed": int(rec.summary.get("seed", 0)), "draws": int(rec.theta.shape[0])}
    rf.write_record(f, group(rec.label), arrays, units=units, attrs=attrs, replace=replace)


def read_robust(path: str | Path, label: str) -> StoredRobust:
    """The study stored in ``/robust/<label>``."""
    arrays, attrs, _ = rf.read_record(path, group(label))
    names = json.loads(attrs["configurations"])
    td = arrays.get("time_domain_draws")
    return StoredRobust(
        label=label, theta=arrays["theta"], metrics={n: arrays[f"metrics_{n}"] for n in names},
        columns=tuple(json.loads(attrs["columns"])), freq_hz=arrays["freq_hz"], percentiles=arrays["percentiles"],
        T_db={n: arrays[f"T_db_{n}"] for n in names if f"T_db_{n}" in arrays}, time_domain_draws=td,
        time_domain={n: arrays[f"time_domain_{n}"] for n in names if f"time_domain_{n}" in arrays},
        summary=json.loads(attrs["summary"]), options=json.loads(attrs["options"]))


def has_robust(path: str | Path, label: str) -> bool:
    return rf.has_group(path, group(label))


def list_robust(path: str | Path) -> list[str]:
    """Labels of the stored studies (empty when there is none)."""
    if not rf.has_group(path, PARENT):
        return []
    return [g.rsplit("/", 1)[-1] for g in rf.list_groups(path, PARENT)]


def check_label(label: str) -> str:
    """A label is one path component of letters, digits, ``_``, ``-``, ``.``."""
    import re

    if not re.fullmatch(r"[A-Za-z0-9_.-]{1,64}", label or ""):
        raise RunFileError(f"label must be 1-64 letters, digits, '_', '-' or '.', got {label!r}")
    return label
