"""Ctrl-C: SIGINT to a running sim leaves every file readable, nothing half-written under a final name."""

import json
import signal
import subprocess
import sys
import time

import pytest
from mcap.reader import make_reader

from rerun_util import verify


def wait_for(pred, timeout):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if pred():
            return True
        time.sleep(0.05)
    return False


@pytest.mark.parametrize("jobs", [1, 2])
def test_sigint_leaves_readable_files(tmp_path, jobs):
    out = tmp_path / "runs"
    d = out / "gauss_xd20"
    # long cases, so that the signal surely lands in the middle of the run
    cmd = [sys.executable, "-m", "gsmpc.sim", "--scenario", "gauss_xd20", "--out", str(out), "--duration", "300",
           "--jobs", str(jobs), "--quiet", "--no-figure"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        # a case is in progress once its MCAP exists under its temporary name
        assert wait_for(lambda: d.is_dir() and any(d.glob("*.mcap.part")), 60), "no case started"
        time.sleep(1.0)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert "interrupted" in err
    assert not list(d.glob("*.part")), list(d.iterdir())
    mcaps = sorted(d.glob("*.mcap"))
    assert mcaps, list(d.iterdir())
    for f in mcaps:
        with open(f, "rb") as fh:
            reader = make_reader(fh)
            assert reader.get_summary() is not None
            n = sum(1 for _ in reader.iter_messages(topics=["/state"]))
        assert n > 0
        csv = f.with_suffix(".csv")
        assert csv.is_file() and len(csv.read_text().splitlines()) == n + 1  # the CSV has the same rows
    m = json.loads((d / "metrics.json").read_text())
    assert m["interrupted"] is True and set(m["cases"]) == {f.stem for f in mcaps}
    rrd = d / "gauss_xd20.rrd"
    assert rrd.is_file()
    verify(rrd)
