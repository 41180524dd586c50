"""The report page (gsmpc.report): written by every study run and by python -m gsmpc.report, and
opened in headless Chromium (the viewer suite): no console error, every image loads, every link
resolves.

``GSMPC_SCREENSHOTS=DIR`` keeps the page's screenshot there (docs/img/report.png comes from it).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from urllib.parse import unquote, urlsplit

import pytest

from gsmpc.cli import main as sim_main
from gsmpc.report import main as report_main
from gsmpc.report import report_html, write_report
from sweep_util import ETA, sweep_file


def test_every_study_run_writes_the_report(tmp_path):
    out = tmp_path / "runs"
    code = sim_main(["--scenario", "pulse_xd1", "--case", "B", "--plant", "ode", "--duration", "9", "--out", str(out),
                     "--quiet", "--no-rerun", "--no-figure", "--jobs", "1"])
    assert code == 0
    page = (out / "index.html").read_text(encoding="utf-8")
    assert not list(out.glob("*.part"))  # written atomically
    assert 'href="pulse_xd1/B.csv"' in page and 'href="pulse_xd1/B.mcap"' in page
    assert 'href="pulse_xd1/metrics.json"' in page
    assert "8.00 s: f_m pulse starts" in page  # the events, read from the MCAP's /log
    m = json.loads((out / "pulse_xd1" / "metrics.json").read_text())
    assert m["cases"]["B"]["failures"]  # 9 s of a 30 s scenario: judged, and it fails a criterion
    assert '<span class="fail">FAIL</span>' in page
    import html

    assert html.escape(m["cases"]["B"]["failures"][0]) in page
    assert "pulse_xd1.png" not in page  # no figure written: none shown


def test_the_report_command(tmp_path, capsys):
    assert report_main([str(tmp_path)]) == 0
    assert "No runs here yet" in (tmp_path / "index.html").read_text()
    with pytest.raises(SystemExit) as e:
        report_main([str(tmp_path / "missing")])
    assert e.value.code == 2


def test_text_is_escaped(tmp_path):
    d = tmp_path / "odd"
    d.mkdir()
    (d / "metrics.json").write_text(json.dumps({"description": "<script>x</script>", "cases": {
        "A": {"passed": False, "failures": ["a <b> & c"]}}}))
    page = report_html(tmp_path)
    assert "<script>" not in page and "&lt;script&gt;" in page and "a &lt;b&gt; &amp; c" in page


# -- in Chromium (the viewer suite) -------------------------------------------------------------

SWEEP = sweep_file("tiny", [ETA, ("initial.theta", "values = [-0.2, 0.2]")], controllers=("gsmpc", "lqr"))


@pytest.fixture(scope="module")
def report_folder(tmp_path_factory):
    """A short run of pulse_xd1 with every output (the video where it can be drawn), the GSMPC
    and the LQR policy, and a tiny sweep with its plots: then the report."""
    from viewer_util import video_works

    out = tmp_path_factory.mktemp("report") / "runs"
    out.mkdir()
    video = video_works()
    for extra in (["--scenario", "pulse_xd1", *(["--video"] if video else [])],
                  ["--scenario", "gauss_xd1", "--controller", "policy", "--policy", "gsmpc.control.policy:lqr_policy"]):
        r = subprocess.run([sys.executable, "-m", "gsmpc.sim", *extra, "--duration", "4", "--out", str(out), "--quiet"],
                           capture_output=True, text=True, timeout=900)
        assert r.returncode in (0, 1), r.stderr
    try:
        import dask.distributed  # noqa: F401
        import pyarrow  # noqa: F401
    except ImportError:
        sweep = False
    else:
        spec = out.parent / "tiny.toml"
        spec.write_text(SWEEP)
        data = str(out / "sweeps" / "tiny.parquet")
        for cmd in ([str(spec), "--out", str(out / "sweeps"), "--workers", "1", "--quiet"],
                    *(["plot", data, "--kind", kind, "--x", "plant.eta", "--y", "initial.theta"]
                      for kind in ("heatmap", "roa")), ["plot", data, "--kind", "cdf"]):
            r = subprocess.run([sys.executable, "-m", "gsmpc.sweep", *cmd], capture_output=True, text=True, timeout=900)
            assert r.returncode == 0, r.stderr
        sweep = True
    write_report(out)
    return out, video, sweep


@pytest.mark.viewer
def test_the_report_in_chromium(report_folder, tmp_path):
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service
    from viewer_util import CHROMIUM_FLAGS, chromium

    out, video, sweep = report_folder
    browser, driver_path = chromium()
    options = webdriver.ChromeOptions()
    options.binary_location = browser
    for flag in CHROMIUM_FLAGS + (f"--user-data-dir={tempfile.mkdtemp(dir=tmp_path)}", "--allow-file-access-from-files"):
        options.add_argument(flag)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(driver_path), options=options)
    try:
        driver.set_page_load_timeout(120)
        driver.get((out / "index.html").as_uri())
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:  # every image decoded (or failed)
            if driver.execute_script("return Array.from(document.images).every(i => i.complete)"):
                break
            time.sleep(0.5)
        images = driver.execute_script(
            "return Array.from(document.images).map(i => [i.getAttribute('src'), i.naturalWidth])")
        links = driver.execute_script("return Array.from(document.links).map(a => a.href)")
        videos = driver.execute_script("return Array.from(document.querySelectorAll('video')).map(v => v.src)")
        if video:
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline:
                states = driver.execute_script("return Array.from(document.querySelectorAll('video'))"
                                               ".map(v => [v.readyState, v.error ? v.error.code : 0])")
                if all(s >= 1 or e for s, e in states):
                    break
                time.sleep(0.5)
        keep = os.environ.get("GSMPC_SCREENSHOTS")
        if keep:
            driver.set_window_size(1280, 1400)  # the page's first scenario: figure, table
            Path(keep).mkdir(parents=True, exist_ok=True)
            driver.save_screenshot(str(Path(keep) / "report.png"))
        logs = driver.get_log("browser")
    finally:
        driver.quit()
    errors = [e["message"] for e in logs if e["level"] in ("SEVERE", "ERROR")]
    assert not errors, errors
    srcs = [s for s, _ in images]
    assert "pulse_xd1/pulse_xd1.png" in srcs and "gauss_xd1/gauss_xd1.png" in srcs
    if sweep:
        assert {"sweeps/tiny-heatmap.png", "sweeps/tiny-roa.png", "sweeps/tiny-cdf.png"} <= set(srcs), srcs
    broken = [s for s, w in images if not w > 0]
    assert not broken, broken
    assert links
    for href in links + videos:
        parts = urlsplit(href)
        if parts.scheme == "file" and not parts.path.endswith("index.html"):
            p = Path(unquote(parts.path))
            assert p.is_file(), href
            assert out in p.parents, href  # relative, inside the folder
        else:
            assert parts.scheme == "file" and parts.fragment, href  # only the page's own anchors
    names = {Path(unquote(urlsplit(h).path)).name for h in links}
    assert {"A.csv", "A.mcap", "pulse_xd1.rrd", "metrics.json"} <= names
    if video:
        assert len(videos) == 4 and "A.mp4" in names
        assert all(s >= 1 and not e for s, e in states), states  # Chromium reads the H.264 files
