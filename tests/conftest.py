"""Shared test fixtures.

``needs(ok, reason)``: a test that needs a system package, device emulator or process calls it;
on a user's machine it skips with the reason, in CI (ACC_BENCH_REQUIRE_ALL=1, set by .ci/run) it
fails, so a missing dependency can never pass silently.
"""

from __future__ import annotations

import os
from pathlib import Path

# one BLAS thread: the suite's matrices are small, and threaded OpenBLAS on a loaded 2-core
# machine makes expm several times slower (set before numpy is imported)
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import matplotlib  # noqa: E402
import pytest  # noqa: E402

matplotlib.use("Agg")

ROOT = Path(__file__).resolve().parents[1]
PAPER_PROTOCOL = ROOT / "protocols" / "paper_bench.toml"


def needs(ok: bool, reason: str) -> None:
    if ok:
        return
    if os.environ.get("ACC_BENCH_REQUIRE_ALL") == "1":
        pytest.fail(f"required in CI but missing: {reason}")
    pytest.skip(reason)


@pytest.fixture
def paper_protocol() -> Path:
    return PAPER_PROTOCOL


def wait_for(pred, timeout_s: float) -> bool:
    """Poll ``pred()`` every 50 ms until it is true (True) or ``timeout_s`` passes (False); an
    exception from ``pred`` (a file not written yet) counts as not yet."""
    import time

    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        try:
            if pred():
                return True
        except Exception:  # the file may not exist yet
            pass
        time.sleep(0.05)
    return False
