"""Run files: one HDF5 file per bench session, the spine of the data flow.

This is the only module that imports h5py.  Layout (ARCHITECTURE.md)::

    /                   attrs schema="acc-bench.run", schema_version, run_id, created_utc,
                        acc_bench_version, backend, protocol_name
    /protocol           dataset: the protocol TOML verbatim; attrs sha256, path, overrides
    /protocol_resolved  dataset: the validated protocol as JSON (every default filled in)
    /provenance         attrs: python, numpy, scipy, control, h5py versions, platform
    /truth/<label>      what the simulated bench really is: never read by an estimator
    /rig/channels       name, role, unit of each channel
    /acq/<NNN_label>/   one group per acquisition: a dataset per channel and drive, attrs fs_hz,
                        status (complete | aborted), seed; events (table), overload masks
    /frf/<label>/ /fit/<label>/ /noise/<label>/ /design/<label>/ /eval/<label>/
    /log                one line per stage run: UTC, command, acc-bench version, outcome

Every dataset carries a ``units`` attribute ("1" for dimensionless).

Crash safety.  HDF5 files are not journalled: a process killed with the file open for writing
can leave it unreadable.  So the file is never modified in place: each stage's writes go to a
copy beside it (``<name>.h5.tmp-<pid>``) which replaces the original with an atomic
``os.replace`` only when the stage's writes are complete.  A crash, SIGKILL or Ctrl-C at any
moment leaves either the old file or the new one, never a mix; an aborted acquisition is written
(marked ``status="aborted"``) by its own transaction before the abort propagates.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import os
import platform
import shutil
import uuid
from pathlib import Path
from typing import Any, Iterator, Mapping

import h5py
import numpy as np

from .. import __version__
from ..errors import RunFileError

SCHEMA = "acc-bench.run"
SCHEMA_VERSION = 1

_STR = h5py.string_dtype("utf-8")


def _utc_now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def _versions() -> dict[str, str]:
    import scipy
    import control

    return {
        "acc_bench": __version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "control": control.__version__,
        "h5py": h5py.__version__,
        "hdf5": h5py.version.hdf5_version,
        "platform": platform.platform(),
    }


# ----------------------------------------------------------------------------- opening and checks
def check_file(path: str | Path) -> dict[str, Any]:
    """Check that ``path`` is an acc-bench run file this version can read; return its root attrs.

    Raises
    ------
    RunFileError
        with one line naming the file and what is wrong: missing, not HDF5, damaged or
        truncated, another schema, or a newer schema version.
    """
    path = Path(path)
    if not path.exists():
        raise RunFileError(f"{path}: no such run file")
    if path.is_dir():
        raise RunFileError(f"{path}: is a directory, not a run file")
    try:
        is_h5 = h5py.is_hdf5(str(path))
    except OSError as exc:  # unreadable
        raise RunFileError(f"{path}: cannot read: {exc}") from None
    if not is_h5:
        raise RunFileError(f"{path}: not an HDF5 file (not an acc-bench run file)")
    try:
        with h5py.File(path, "r") as f:
            attrs = {k: _attr(v) for k, v in f.attrs.items()}
            list(f.keys())
    except OSError as exc:
        raise RunFileError(f"{path}: HDF5 file is damaged or truncated ({str(exc).splitlines()[0]})") from None
    schema = attrs.get("schema")
    if schema != SCHEMA:
        what = f"schema {schema!r}" if schema else "no acc-bench schema attribute"
        raise RunFileError(f"{path}: HDF5 file of another kind ({what}), not an acc-bench run file")
    version = attrs.get("schema_version")
    if not isinstance(version, (int, np.integer)):
        raise RunFileError(f"{path}: run file has no valid schema_version attribute")
    if version > SCHEMA_VERSION:
        raise RunFileError(
            f"{path}: written with run-file schema version {version}, newer than this acc-bench "
            f"{__version__} reads (up to {SCHEMA_VERSION}); upgrade acc-bench"
        )
    if version < 1:
        raise RunFileError(f"{path}: run-file schema version {version} is not valid")
    return attrs


def _attr(v: Any) -> Any:
    if isinstance(v, bytes):
        return v.decode("utf-8")
    if isinstance(v, np.ndarray) and v.dtype.kind in "OSU":
        return [x.decode() if isinstance(x, bytes) else str(x) for x in v.tolist()]
    if isinstance(v, np.generic):
        return v.item()
    return v


def create(
    path: str | Path,
    *,
    protocol_text: str,
    protocol_sha256: str,
    protocol_path: str,
    protocol_resolved_json: str,
    protocol_name: str,
    overrides: tuple[str, ...] = (),
    backend: str,
    seed: int | None = None,
    truth: Mapping[str, Mapping[str, Any]] | None = None,
    channels: list[dict[str, str]] | None = None,
    force: bool = False,
) -> Path:
    """Create a new run file with its provenance; refuse to overwrite unless ``force``."""
    path = Path(path)
    if path.exists() and not force:
        raise RunFileError(f"{path}: run file exists; use --force to replace it or choose another -o")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + f".tmp-{os.getpid()}")
    try:
        with h5py.File(tmp, "w", track_order=True) as f:
            f.attrs.update({
                "schema": SCHEMA,
                "schema_version": SCHEMA_VERSION,
                "run_id": uuid.uuid4().hex,
                "created_utc": _utc_now(),
                "acc_bench_version": __version__,
                "backend": backend,
                "protocol_name": protocol_name,
            })
            if seed is not None:
                f.attrs["seed"] = int(seed)
            d = f.create_dataset("protocol", data=protocol_text, dtype=_STR)
            d.attrs.update({"sha256": protocol_sha256, "path": protocol_path, "units": "1",
                            "overrides": json.dumps(list(overrides))})
            d = f.create_dataset("protocol_resolved", data=protocol_resolved_json, dtype=_STR)
            d.attrs["units"] = "1"
            f.create_group("provenance").attrs.update(_versions())
            if truth:
                g = f.create_group("truth")
                g.attrs["note"] = "simulated bench truth: for tests and reports only, never read by estimators"
                for label, values in truth.items():
                    _write_attrs(g.create_group(label), values)
            if channels:
                g = f.create_group("rig")
                tbl = g.create_dataset("channels", data=json.dumps(channels), dtype=_STR)
                tbl.attrs["units"] = "1"
            log = f.create_dataset("log", shape=(0,), maxshape=(None,), dtype=_STR, chunks=(64,))
            log.attrs["units"] = "1"
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def _write_attrs(obj: h5py.HLObject, values: Mapping[str, Any]) -> None:
    for k, v in values.items():
        if v is None:
            continue
        if isinstance(v, (dict, list, tuple)) and not (isinstance(v, (list, tuple)) and v and all(isinstance(x, (int, float)) for x in v)):
            obj.attrs[k] = json.dumps(v)
        else:
            obj.attrs[k] = v


@contextlib.contextmanager
def transaction(path: str | Path, *, command: str = "") -> Iterator[h5py.File]:
    """Open a run file for one stage's writes, all or nothing.

    The writes go to a copy that atomically replaces the file when the block ends without an
    exception; on any exception (including KeyboardInterrupt) the copy is removed and the file
    is exactly as before.  A line is appended to ``/log``.
    """
    path = Path(path)
    check_file(path)
    tmp = path.with_name(path.name + f".tmp-{os.getpid()}")
    shutil.copyfile(path, tmp)
    try:
        with h5py.File(tmp, "r+") as f:
            yield f
            if command:
                _append_log(f, command)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def _append_log(f: h5py.File, command: str) -> None:
    log = f["log"]
    log.resize((log.shape[0] + 1,))
    log[-1] = f"{_utc_now()}  acc-bench {__version__}  {command}"


# ----------------------------------------------------------------------------- generic records
def write_record(
    f: h5py.File,
    group: str,
    arrays: Mapping[str, Any],
    *,
    units: Mapping[str, str] | None = None,
    attrs: Mapping[str, Any] | None = None,
    replace: bool = False,
    dims: Mapping[str, str] | None = None,
) -> h5py.Group:
    """Write a group of datasets (each with a ``units`` attribute) and attributes.

    ``arrays`` values: numpy arrays (real or complex), scalars or strings.  ``dims`` maps a
    dataset to the name of a dataset in the same group that is its dimension scale (e.g. H ->
    freq_hz).  An existing group is an error unless ``replace``.
    """
    units = dict(units or {})
    if group in f:
        if not replace:
            raise RunFileError(f"{f.filename}: group /{group.lstrip('/')} exists; use --force to replace it")
        del f[group]
    g = f.create_group(group, track_order=True)
    for name, value in arrays.items():
        if value is None:
            continue
        if isinstance(value, str):
            d = g.create_dataset(name, data=value, dtype=_STR)
        else:
            arr = np.asarray(value)
            if arr.dtype.kind in "US":
                d = g.create_dataset(name, data=arr.astype(object), dtype=_STR)
            elif arr.ndim >= 1 and arr.size > 4096:
                d = g.create_dataset(name, data=arr, chunks=True)
            else:
                d = g.create_dataset(name, data=arr)
        d.attrs["units"] = units.get(name, "1")
    for name, scale in (dims or {}).items():
        if name in g and scale in g:
            g[scale].make_scale(scale)
            g[name].dims[0].attach_scale(g[scale])
    if attrs:
        _write_attrs(g, attrs)
    return g


def read_record(path: str | Path, group: str) -> tuple[dict[str, Any], dict[str, Any], dict[str, str]]:
    """Read a group written by :func:`write_record`: (arrays, attrs, units)."""
    path = Path(path)
    check_file(path)
    with h5py.File(path, "r") as f:
        if group not in f:
            raise RunFileError(f"{path}: has no /{group.lstrip('/')} (run the stage that writes it first)")
        g = f[group]
        arrays: dict[str, Any] = {}
        units: dict[str, str] = {}
        for name, d in g.items():
            if not isinstance(d, h5py.Dataset):
                continue
            v = d[()]
            if isinstance(v, bytes):
                v = v.decode("utf-8")
            elif isinstance(v, np.ndarray) and v.dtype.kind == "O":
                v = np.array([x.decode() if isinstance(x, bytes) else x for x in v.tolist()])
            arrays[name] = v
            units[name] = _attr(d.attrs.get("units", "1"))
        attrs = {k: _attr(v) for k, v in g.attrs.items()}
        return arrays, attrs, units


def has_group(path: str | Path, group: str) -> bool:
    check_file(path)
    with h5py.File(path, "r") as f:
        return group in f


def list_groups(path: str | Path, parent: str) -> list[str]:
    check_file(path)
    with h5py.File(path, "r") as f:
        if parent not in f:
            return []
        return list(f[parent].keys())


def read_text(path: str | Path, name: str) -> str:
    check_file(path)
    with h5py.File(path, "r") as f:
        if name not in f:
            raise RunFileError(f"{path}: has no /{name}")
        v = f[name][()]
        return v.decode("utf-8") if isinstance(v, bytes) else str(v)


def read_attrs(path: str | Path, group: str = "/") -> dict[str, Any]:
    check_file(path)
    with h5py.File(path, "r") as f:
        if group not in f:
            raise RunFileError(f"{path}: has no /{group.lstrip('/')}")
        return {k: _attr(v) for k, v in f[group].attrs.items()}


def next_acq_name(f: h5py.File, label: str) -> str:
    """``acq/NNN_label`` with NNN one more than the highest existing index."""
    existing = list(f["acq"].keys()) if "acq" in f else []
    idx = max((int(n.split("_", 1)[0]) for n in existing if n[:3].isdigit()), default=0) + 1
    return f"acq/{idx:03d}_{label}"


def find_acq(path: str | Path, label: str) -> str:
    """The newest complete acquisition group with this label."""
    names = [n for n in list_groups(path, "acq") if n.split("_", 1)[-1] == label]
    for n in sorted(names, reverse=True):
        if read_attrs(path, f"acq/{n}").get("status") == "complete":
            return f"acq/{n}"
    raise RunFileError(f"{path}: has no complete acquisition {label!r} (run identify first)")


def summary(path: str | Path) -> dict[str, Any]:
    """A structural summary of a run file for ``acc-bench inspect``."""
    attrs = check_file(path)
    out: dict[str, Any] = {"file": str(path), "attrs": attrs, "groups": {}, "log": []}
    with h5py.File(path, "r") as f:
        def visit(name: str, obj: Any) -> None:
            if isinstance(obj, h5py.Dataset):
                out["groups"][name] = {"shape": list(obj.shape), "dtype": str(obj.dtype),
                                       "units": _attr(obj.attrs.get("units", ""))}
            elif isinstance(obj, h5py.Group) and "status" in obj.attrs:
                out["groups"][name] = {"status": _attr(obj.attrs["status"])}
        f.visititems(visit)
        if "log" in f:
            out["log"] = [x.decode() if isinstance(x, bytes) else x for x in f["log"][()].tolist()]
    return out


def write_drive_file(path: str | Path, excitation: Any, *, protocol_text: str, protocol_sha256: str) -> Path:
    """A stand-alone drive file (``acc-bench sweep``): the excitation and what made it."""
    path = Path(path)
    tmp = path.with_name(path.name + f".tmp-{os.getpid()}")
    try:
        with h5py.File(tmp, "w") as f:
            f.attrs.update({"schema": "acc-bench.drive", "schema_version": 1, "acc_bench_version": __version__,
                            "created_utc": _utc_now()})
            d = f.create_dataset("drive", data=np.asarray(excitation.signal, dtype=float))
            d.attrs["units"] = "V"
            d.attrs.update({"fs_hz": excitation.fs_hz, "kind": excitation.kind,
                            "n_periods": excitation.n_periods,
                            "period_samples": excitation.period_samples or 0,
                            "band_hz": list(excitation.band_hz),
                            "params": json.dumps(excitation.params, default=str)})
            if excitation.inst_freq_hz is not None:
                g = f.create_dataset("inst_freq_hz", data=excitation.inst_freq_hz)
                g.attrs["units"] = "Hz"
            p = f.create_dataset("protocol", data=protocol_text, dtype=_STR)
            p.attrs.update({"sha256": protocol_sha256, "units": "1"})
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


_SUFFIX_UNITS = (("_rad_per_s", "rad/s"), ("_n_per_m", "N/m"), ("_ns_per_m", "N s/m"), ("_n_per_v", "N/V"),
                 ("_kg", "kg"), ("_hz", "Hz"), ("_db", "dB"), ("_deg", "deg"), ("_s", "s"), ("_v", "V"))


def units_for(name: str) -> str:
    """Units of a dataset from its unit-suffixed name (house rule 3); "1" when dimensionless."""
    leaf = name.rsplit("/", 1)[-1]
    for suffix, unit in _SUFFIX_UNITS:
        if leaf.endswith(suffix):
            return unit
    return {"K_continuous": "[V/m, V/(m/s)]", "K_discrete": "[V/m, V/(m/s)]", "K": "[V/m, V/(m/s)]",
            "poles_continuous": "rad/s", "R": "(m/s^2)^2", "Q": "[m^2, (m/s)^2]"}.get(leaf, "1")


def write_tree(f: h5py.File, group: str, arrays: Mapping[str, Any], *, replace: bool = False,
               attrs: Mapping[str, Any] | None = None) -> None:
    """Write a flat ``{"sub/name": value}`` mapping as nested groups, every dataset with units."""
    if group in f:
        if not replace:
            raise RunFileError(f"{f.filename}: group /{group} exists; use --force to replace it")
        del f[group]
    g = f.create_group(group)
    for key, value in arrays.items():
        if isinstance(value, str):
            d = g.create_dataset(key, data=value, dtype=_STR)
        else:
            d = g.create_dataset(key, data=np.asarray(value))
        d.attrs["units"] = units_for(key)
    if attrs:
        _write_attrs(g, attrs)


def read_tree(path: str | Path, group: str) -> dict[str, Any]:
    """Read a group written by :func:`write_tree` back to a flat ``{"sub/name": value}``."""
    check_file(path)
    out: dict[str, Any] = {}
    with h5py.File(path, "r") as f:
        if group not in f:
            raise RunFileError(f"{path}: has no /{group}")

        def visit(name: str, obj: Any) -> None:
            if isinstance(obj, h5py.Dataset):
                v = obj[()]
                if isinstance(v, bytes):
                    v = v.decode("utf-8")
                elif isinstance(v, np.generic):
                    v = v.item()
                out[name] = v

        f[group].visititems(visit)
    return out
