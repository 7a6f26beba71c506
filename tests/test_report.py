"""The evaluation report renders in a real browser (headless Chromium) at a laptop's width:
every figure loads and no text overflows its container."""

from __future__ import annotations

import json
import re
import shutil
import subprocess

import pytest

from acc_bench.cli import main
from conftest import PAPER_PROTOCOL, ROOT, needs

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    d = tmp_path_factory.mktemp("report")
    run = d / "run.h5"
    fast = ["--set", "identify.primary.n_periods=5", "--set", "identify.secondary.n_periods=5",
            "--set", "identify.noise.duration_s=4", "--set", "evaluate.sweep.n_periods=3"]
    assert main(["identify", str(PAPER_PROTOCOL), "-o", str(run), "--no-figures", *fast]) == 0
    assert main(["synthesize", str(run), "--no-figures"]) == 0
    assert main(["evaluate", str(run), "--report", "--estimator-study"]) == 0
    return run.with_name("run_report")


def test_report_files(report):
    names = {p.name for p in report.iterdir()}
    assert {"report.html", "metrics.csv", "transmissibility.png", "metrics.png", "design_bode.png",
            "estimator_study.png", "frf_primary.png", "frf_secondary.png"} <= names
    html = (report / "report.html").read_text()
    assert html.count("data:image/png;base64,") >= 8          # self-contained
    assert "http://" not in html and "https://" not in html   # nothing fetched
    for title in ("Summary", "Provenance", "Identification", "Controller designs", "Closed-loop transmissibility",
                  "Kalman-filter tolerance study"):
        assert f">{title}</h2>" in html
    header = (report / "metrics.csv").read_text().splitlines()[0]
    assert "reduction_resonance_db" in header and "mean_db_30_65" in header


@pytest.mark.parametrize("width", [1366, 1024])
def test_report_in_headless_chromium(report, tmp_path, width):
    needs(CHROMIUM is not None, "headless Chromium (Debian package chromium) is not installed")
    page = (report / "report.html").read_text()
    script = (ROOT / "tests" / "report_check.js").read_text()
    probe = tmp_path / "probe.html"
    probe.write_text(page.replace("</body>", f"<script>{script}</script></body>"))
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           f"--user-data-dir={tmp_path / 'profile'}", f"--window-size={width},900",
           "--virtual-time-budget=10000", "--dump-dom", probe.as_uri()]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    m = re.search(r'<pre id="acc-bench-check">(.*?)</pre>', out.stdout, re.S)
    assert m, f"the check script did not run: {out.stderr[-2000:]}"
    result = json.loads(m.group(1).replace("&quot;", '"').replace("&amp;", "&").replace("&lt;", "<").replace("&gt;", ">"))
    assert result["images"] >= 8
    assert result["broken"] == [], result["broken"]
    assert result["overflow"] == [], result["overflow"]
