"""Grey-box fits in a run file: ``/fit/<label>`` (the identify stage writes ``plant``).

Layout: datasets ``values`` and ``stderr`` (units listed in their ``units`` attribute, one per
parameter), ``covariance``, ``ci95``, ``correlation``; attributes ``source``, ``channel``,
``model``, ``m_kg``, ``n_lines_used``, ``chi2_red``, ``dof``, ``scale_by_chi2``, ``fs_hz`` and
``delay_samples`` (NaN for none), ``summary`` (JSON, for a person reading the file) and the
record's structured fields as ``<name>_json``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from ..fit import FitResult
from ..jsonable import plain
from . import runfile as rf

#: The FitResult fields stored as JSON attributes.
_JSON_FIELDS = ("derived", "excluded", "diagnostics", "band_hz", "fitted", "names", "units")


def group(label: str) -> str:
    return f"fit/{label}"


def write_fit(f: Any, label: str, result: FitResult, *, replace: bool, source: str) -> None:
    """Write ``result`` as ``/fit/<label>`` in an open transaction."""
    arrays = {"values": result.values, "stderr": result.stderr, "covariance": result.covariance,
              "ci95": result.ci95, "correlation": result.correlation}
    units = {"values": ", ".join(result.units), "stderr": ", ".join(result.units)}
    attrs: dict[str, Any] = {
        "source": source, "channel": result.channel, "model": result.model, "m_kg": result.m_kg,
        "n_lines_used": result.n_lines_used, "chi2_red": result.chi2_red, "dof": result.dof,
        "scale_by_chi2": result.scale_by_chi2,
        "fs_hz": result.fs_hz if result.fs_hz is not None else float("nan"),
        "delay_samples": result.delay_samples if result.delay_samples is not None else float("nan"),
        "summary": json.dumps(plain(result.summary())),
    }
    for key in _JSON_FIELDS:
        attrs[f"{key}_json"] = json.dumps(plain(getattr(result, key)))
    # the adequacy verdict and what each interval is (absent in files written before them)
    attrs["adequacy_json"] = json.dumps(plain(result.adequacy))
    attrs["ci95_kind_json"] = json.dumps(None if result.ci95_kind is None else list(result.ci95_kind))
    rf.write_record(f, group(label), arrays, units=units, attrs=attrs, replace=replace)


def read_fit(path: str | Path, label: str = "plant") -> FitResult:
    """The :class:`~acc_bench.fit.FitResult` stored in ``/fit/<label>``."""
    arrays, attrs, _ = rf.read_record(path, group(label))
    j = {key: json.loads(attrs[f"{key}_json"]) for key in _JSON_FIELDS}
    band = j["band_hz"]
    if isinstance(band, dict):
        band = {k: tuple(v) if v is not None else None for k, v in band.items()}
    elif band is not None:
        band = tuple(band)

    def optional(name: str) -> float | None:
        v = float(attrs[name])
        return None if not np.isfinite(v) else v

    kinds = json.loads(attrs.get("ci95_kind_json", "null"))
    return FitResult(
        channel=attrs["channel"], names=tuple(j["names"]), values=arrays["values"], stderr=arrays["stderr"],
        covariance=arrays["covariance"], ci95=arrays["ci95"], units=tuple(j["units"]), derived=j["derived"],
        n_lines_used=int(attrs["n_lines_used"]), excluded=j["excluded"], chi2_red=float(attrs["chi2_red"]),
        dof=int(attrs["dof"]), diagnostics=j["diagnostics"], band_hz=band, model=attrs["model"],
        m_kg=float(attrs["m_kg"]), fs_hz=optional("fs_hz"), delay_samples=optional("delay_samples"),
        fitted=tuple(j["fitted"]), correlation=arrays.get("correlation"),
        scale_by_chi2=bool(attrs["scale_by_chi2"]), adequacy=json.loads(attrs.get("adequacy_json", "null")),
        ci95_kind=None if kinds is None else tuple(kinds))


def has_fit(path: str | Path, label: str = "plant") -> bool:
    return rf.has_group(path, group(label))
