"""Acquisitions in a run file: ``/acq/NNN_<label>``, one group per play-and-record.

Layout: a dataset per input channel (``base_acc``, ``payload_acc``, m/s^2 unless the backend
says otherwise), one per drive (``drive_<output>``, V), an overload mask per input
(``overload_<channel>``), the events as JSON; attributes ``fs_hz``, ``status`` (complete |
aborted), ``n_samples``, ``start_index``, ``meta`` (JSON) and the stage's own (excitation, seed).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..jsonable import plain
from . import runfile as rf

#: Units of the accelerometer channels unless the backend names others.
INPUT_UNITS = "m/s^2"
#: Units of every drive dataset.
DRIVE_UNITS = "V"
#: The input channels of the bench, in the order they are recorded.
INPUT_CHANNELS = ("base_acc", "payload_acc")


@dataclasses.dataclass(frozen=True)
class StoredAcq:
    """An acquisition read back from a run file.

    Attributes
    ----------
    group : its group, ``acq/NNN_label``.
    fs_hz : sample rate, Hz.
    channels : input name -> (n,) samples (m/s^2).
    drive : output name -> (n,) drive, V.
    overload : input name -> (n,) bool, True where the input clipped.
    attrs : the group's attributes (status, meta, excitation, seed...).
    events : the backend's events (abort, watchdog, gap...), in order.
    """

    group: str
    fs_hz: float
    channels: dict[str, np.ndarray]
    drive: dict[str, np.ndarray]
    overload: dict[str, np.ndarray]
    attrs: dict[str, Any]
    events: list[dict]

    @property
    def status(self) -> str:
        return str(self.attrs.get("status", ""))

    def excitation(self) -> dict[str, Any]:
        """What the stage recorded about the drive (kind, period_samples, band_hz, ...)."""
        return json.loads(self.attrs.get("excitation", "{}"))


def write_acq(f: Any, label: str, rec: Any, *, attrs: Mapping[str, Any]) -> str:
    """Write a backend's Recording as ``/acq/NNN_<label>`` in an open transaction; returns the group."""
    name = rf.next_acq_name(f, label)
    arrays: dict[str, Any] = {}
    units: dict[str, str] = {}
    for ch, x in rec.channels.items():
        arrays[ch] = np.asarray(x, dtype=float)
        units[ch] = rec.units.get(ch, INPUT_UNITS)
    for out, v in rec.drive.items():
        arrays[f"drive_{out}"] = np.asarray(v, dtype=float)
        units[f"drive_{out}"] = DRIVE_UNITS
    for ch, mask in rec.overload.items():
        arrays[f"overload_{ch}"] = np.asarray(mask, dtype=bool)
    arrays["events"] = json.dumps(rec.events)
    rf.write_record(f, name, arrays, units=units, attrs={
        "fs_hz": rec.fs_hz, "status": rec.status, "n_samples": rec.n_samples, "start_index": rec.start_index,
        "meta": json.dumps(plain(rec.meta)), **attrs})
    return name


def read_acq(path: str | Path, group: str) -> StoredAcq:
    """The acquisition stored in ``group`` (e.g. from :func:`~acc_bench.store.runfile.find_acq`)."""
    arrays, attrs, _ = rf.read_record(path, group)
    channels = {k: v for k, v in arrays.items() if k in INPUT_CHANNELS}
    drive = {k[len("drive_"):]: v for k, v in arrays.items() if k.startswith("drive_")}
    overload = {k[len("overload_"):]: v for k, v in arrays.items() if k.startswith("overload_")}
    events = json.loads(arrays.get("events", "[]"))
    return StoredAcq(group, float(attrs["fs_hz"]), channels, drive, overload, attrs, events)


def read_latest(path: str | Path, label: str) -> StoredAcq:
    """The newest complete acquisition with this label."""
    return read_acq(path, rf.find_acq(path, label))
