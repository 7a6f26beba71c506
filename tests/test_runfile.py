"""Run files: schema checks, round trips, and that a failed stage loses nothing."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from acc_bench import protocol as P
from acc_bench.store import runfile as rf
from acc_bench.errors import RunFileError


def _new(tmp_path, paper_protocol, name="run.h5"):
    lp = P.load(paper_protocol)
    return rf.create(tmp_path / name, protocol_text=lp.text, protocol_sha256=lp.sha256,
                     protocol_path=lp.path, protocol_resolved_json=lp.resolved_json(),
                     protocol_name=lp.protocol.name, backend="sim", seed=1,
                     truth={"plant": {"k_n_per_m": 3.74e4}})


def test_create_and_provenance(tmp_path, paper_protocol):
    path = _new(tmp_path, paper_protocol)
    attrs = rf.check_file(path)
    assert attrs["schema"] == rf.SCHEMA and attrs["schema_version"] == rf.SCHEMA_VERSION
    assert rf.read_text(path, "protocol") == paper_protocol.read_text()
    assert rf.read_attrs(path, "truth/plant")["k_n_per_m"] == 3.74e4
    assert "numpy" in rf.read_attrs(path, "provenance")
    with pytest.raises(RunFileError, match="exists; use --force"):
        _new(tmp_path, paper_protocol)


def test_record_round_trip_with_units(tmp_path, paper_protocol):
    path = _new(tmp_path, paper_protocol)
    freq = np.linspace(10, 100, 11)
    H = np.exp(1j * freq)
    with rf.transaction(path, command="test") as f:
        rf.write_record(f, "frf/primary", {"freq_hz": freq, "H": H, "estimator": "periodic", "n_avg": 8},
                        units={"freq_hz": "Hz", "H": "1"}, attrs={"band_hz": [10.0, 100.0], "meta": {"a": 1}},
                        dims={"H": "freq_hz"})
    arrays, attrs, units = rf.read_record(path, "frf/primary")
    np.testing.assert_array_equal(arrays["H"], H)
    assert arrays["estimator"] == "periodic" and arrays["n_avg"] == 8
    assert units["freq_hz"] == "Hz"
    assert list(attrs["band_hz"]) == [10.0, 100.0]
    assert rf.summary(path)["log"][-1].endswith("test")


def test_failed_stage_leaves_file_unchanged(tmp_path, paper_protocol):
    path = _new(tmp_path, paper_protocol)
    with rf.transaction(path) as f:
        rf.write_record(f, "fit/plant", {"values": np.ones(3)})
    before = path.read_bytes()
    for exc in (RuntimeError("boom"), KeyboardInterrupt()):
        with pytest.raises(type(exc)):
            with rf.transaction(path) as f:
                rf.write_record(f, "noise/payload_acc", {"mean": 1.0})
                del f["fit"]
                raise exc
        assert path.read_bytes() == before
    assert rf.has_group(path, "fit/plant") and not rf.has_group(path, "noise/payload_acc")
    assert not list(tmp_path.glob("*.tmp-*"))


def test_existing_group_needs_replace(tmp_path, paper_protocol):
    path = _new(tmp_path, paper_protocol)
    with rf.transaction(path) as f:
        rf.write_record(f, "fit/plant", {"values": np.ones(3)})
    with pytest.raises(RunFileError, match="exists; use --force"):
        with rf.transaction(path) as f:
            rf.write_record(f, "fit/plant", {"values": np.zeros(3)})
    assert rf.read_record(path, "fit/plant")[0]["values"][0] == 1.0


def test_not_hdf5(tmp_path):
    p = tmp_path / "x.h5"
    p.write_text("hello")
    with pytest.raises(RunFileError, match="not an HDF5 file"):
        rf.check_file(p)


def test_missing(tmp_path):
    with pytest.raises(RunFileError, match="no such run file"):
        rf.check_file(tmp_path / "nope.h5")


def test_foreign_schema(tmp_path):
    p = tmp_path / "other.h5"
    with h5py.File(p, "w") as f:
        f.attrs["schema"] = "someone.else"
        f["x"] = 1
    with pytest.raises(RunFileError, match="another kind"):
        rf.check_file(p)
    with h5py.File(p, "w") as f:
        f["x"] = 1
    with pytest.raises(RunFileError, match="no acc-bench schema attribute"):
        rf.check_file(p)


def test_newer_schema_version(tmp_path, paper_protocol):
    path = _new(tmp_path, paper_protocol)
    with h5py.File(path, "r+") as f:
        f.attrs["schema_version"] = rf.SCHEMA_VERSION + 1
    with pytest.raises(RunFileError, match="newer than this acc-bench"):
        rf.check_file(path)


def test_truncated(tmp_path, paper_protocol):
    path = _new(tmp_path, paper_protocol)
    data = path.read_bytes()
    cut = tmp_path / "cut.h5"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(RunFileError) as err:
        rf.check_file(cut)
    assert "\n" not in str(err.value)
