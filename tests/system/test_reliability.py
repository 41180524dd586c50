"""Nothing lost, nothing silent: injected write failures, concurrent runs, bad inputs, a viewer that
does not answer, and reproducible files (docs/reliability.md lists each promise and its test)."""

from __future__ import annotations

import json
import math
import os
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from gsmpc.model.params import Params
from gsmpc.study.disturbances import HeldGaussian
from rerun_util import silent_server

POSIX_ROOT = hasattr(os, "geteuid") and os.geteuid() == 0


def sim(out, *args, timeout=180, preexec=None):
    cmd = [sys.executable, "-m", "gsmpc.sim", "--out", str(out), "--quiet", *args]
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, preexec_fn=preexec)
    return r, time.perf_counter() - t0


def leftovers(out: Path) -> list[Path]:
    """Temporary files or staging folders anywhere below out."""
    return [p for p in out.rglob("*") if p.name.endswith(".part") or p.name.endswith(".tmp")
            or p.name.endswith(".old")]


# -- a write failure (a full disk) -----------------------------------------------------------------

def _limit_file_size(nbytes):
    def apply():
        resource.setrlimit(resource.RLIMIT_FSIZE, (nbytes, nbytes))  # writes beyond: EFBIG
    return apply


@pytest.mark.parametrize("limit", [40_000, pytest.param(200_000, marks=pytest.mark.slow)])
def test_a_write_failure_is_one_clear_line_and_the_old_run_stays(tmp_path, limit):
    out = tmp_path / "runs"
    args = ["--scenario", "pulse_xd1", "--case", "A", "--duration", "10", "--jobs", "1"]
    r, _ = sim(out, *args)  # a complete earlier run in the folder
    assert r.returncode == 0, r.stderr
    before = {p.name: p.read_bytes() for p in (out / "pulse_xd1").iterdir()}

    r, _ = sim(out, *args, preexec=_limit_file_size(limit))
    assert r.returncode == 1, (r.returncode, r.stderr)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert "Traceback" not in r.stderr, r.stderr
    errors = [ln for ln in lines if ln.startswith("error:")]
    assert len(errors) == 1 and "could not write" in errors[0] and "pulse_xd1" in errors[0], r.stderr
    assert "File too large" in errors[0] or "No space" in errors[0], errors[0]
    assert not leftovers(out), leftovers(out)
    after = {p.name: p.read_bytes() for p in (out / "pulse_xd1").iterdir()}
    assert after == before  # the earlier run is untouched: nothing mixed, nothing cut short


@pytest.mark.skipif(not POSIX_ROOT or not shutil.which("mount"), reason="needs root to mount a small tmpfs")
def test_a_full_disk_is_one_clear_line(tmp_path):
    disk = tmp_path / "disk"
    disk.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=300k", "tmpfs", str(disk)],
                      capture_output=True).returncode != 0:
        pytest.skip("cannot mount a tmpfs here")
    try:
        r, _ = sim(disk / "runs", "--scenario", "pulse_xd1", "--case", "A", "--duration", "10", "--jobs", "1")
        assert r.returncode == 1, r.stderr
        assert "Traceback" not in r.stderr and "No space left on device" in r.stderr, r.stderr
        assert not leftovers(disk), leftovers(disk)
        assert not (disk / "runs" / "pulse_xd1").exists()
    finally:
        subprocess.run(["umount", str(disk)], capture_output=True)


# -- concurrent runs -------------------------------------------------------------------------------

def test_two_runs_into_one_folder_never_mix(tmp_path):
    out = tmp_path / "runs"
    cmds = [[sys.executable, "-m", "gsmpc.sim", "--out", str(out), "--quiet", "--scenario", "gauss_xd1",
             "--duration", "3", "--jobs", "1", "--no-figure", "--seed", str(seed)] for seed in (5, 6)]
    procs = [subprocess.Popen(c, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for c in cmds]
    for p in procs:
        _, err = p.communicate(timeout=180)
        assert p.returncode == 0, err
    d = out / "gauss_xd1"
    m = json.loads((d / "metrics.json").read_text())
    seed = m["seed"]
    assert seed in (5, 6) and set(m["cases"]) == set("ABCD")
    for case in "BD":  # the CSV's f_m is the noise of the run that metrics.json names
        rows = (d / f"{case}.csv").read_text().splitlines()[1:]
        f_m = [float(r.split(",")[6]) for r in rows]
        ref = HeldGaussian(0.5, 0.01, seed, 4.0, stream=0)
        assert f_m[:50] == [ref(k * 0.02) for k in range(50)]
    for case in "ABCD":  # every MCAP is the same run's
        with open(d / f"{case}.mcap", "rb") as fh:
            meta = {r.name: dict(r.metadata) for r in make_reader(fh).iter_metadata()}
        assert meta["case"]["seed"] == str(seed)
        assert meta["case"]["start_time_ns"] == str(m["start_time_ns"])
    assert not leftovers(out)


# -- inputs validated before any work -------------------------------------------------------------

@pytest.mark.parametrize("out_kind, needle", [
    ("file", "exists and is not a directory"),
    ("missing_parent", "does not exist"),
    ("proc", "--out"),
    ("long", "longer than 255 bytes"),
])
def test_bad_out_paths_exit_2_naming_the_option(tmp_path, out_kind, needle):
    if out_kind == "file":
        out = tmp_path / "a_file"
        out.write_text("x")
    elif out_kind == "missing_parent":
        out = tmp_path / "no" / "such" / "runs"
    elif out_kind == "proc":
        out = Path("/proc/gsmpc-runs")
        if not Path("/proc").is_dir():
            pytest.skip("no /proc")
    else:
        out = tmp_path / ("x" * 300)
    r, _ = sim(out, "--scenario", "pulse_xd1", "--case", "A", "--duration", "1")
    assert r.returncode == 2, r.stderr
    assert "--out" in r.stderr and needle in r.stderr and "Traceback" not in r.stderr, r.stderr


@pytest.mark.parametrize("args, needle", [
    (["--duration", "0.001"], "--duration must be at least 0.1 s (two control periods of 0.02 s, and MIN_DURATION)"),
    (["--duration", "1e6"], "--duration must be at most 3600 s"),
    (["--duration", "nan"], "--duration must be at least 0.1 s"),
    (["--seed", str(2**63)], "--seed must be an integer in 0 .. 2**63-1"),
    (["--rerun-connect", "http//nowhere"], "--rerun-connect 'http//nowhere': expected rerun+http://"),
    (["--rerun-connect", "rerun+http://127.0.0.1:99999/proxy"], "--rerun-connect"),
    (["--rerun-connect", "70000"], "a port must be 1-65535"),
    (["--jobs", "0"], "--jobs must be >= 1"),
    (["--jobs", "many"], "--jobs must be a positive integer or 'auto'"),
    (["--governor", "inf"], "--governor must be a lead in metres"),
])
def test_bad_values_exit_2_before_any_work(tmp_path, args, needle):
    out = tmp_path / "runs"
    r, _ = sim(out, "--scenario", "pulse_xd1", "--case", "A", *args)
    assert r.returncode == 2, r.stderr
    assert needle in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert not (out / "pulse_xd1").exists()


def test_a_duration_between_periods_is_rounded_and_said_once(tmp_path):
    r, _ = sim(tmp_path, "--scenario", "pulse_xd1", "--case", "A", "--duration", "1.013", "--no-mcap",
               "--no-rerun", "--no-figure", "--jobs", "1")
    assert r.returncode == 0, r.stderr
    notes = [ln for ln in r.stderr.splitlines() if "not a whole number of control periods" in ln]
    assert len(notes) == 1 and "running 1.02 s" in notes[0], r.stderr
    d = tmp_path / "pulse_xd1"
    assert len((d / "A.csv").read_text().splitlines()) == 51 + 1
    m = json.loads((d / "metrics.json").read_text())
    assert m["duration"] == pytest.approx(1.02) and m["duration_requested"] == 1.013
    assert m["cases"]["A"]["duration"] == pytest.approx(1.02)


def test_jobs_above_the_cpus_is_capped_and_said(tmp_path):
    r, _ = sim(tmp_path, "--scenario", "pulse_xd1", "--duration", "1", "--jobs", "1000", "--no-mcap", "--no-rerun",
               "--no-figure")
    assert r.returncode == 0, r.stderr
    cpus = os.cpu_count()
    assert f"--jobs 1000 is more than the {cpus} CPUs here: using {cpus}" in r.stderr, r.stderr


@pytest.mark.parametrize("bad", [dict(l=math.inf), dict(M=True), dict(u_max=math.inf), dict(m=math.nan),
                                 dict(eta="10"), dict(g=-1.0), dict(M=0.0)])
def test_non_finite_or_boolean_parameters_are_refused(bad):
    with pytest.raises(ValueError, match=f"Params.{next(iter(bad))} must be"):
        Params(**bad)


@pytest.mark.parametrize("x_d", [math.nan, math.inf, -math.inf])
def test_a_non_finite_target_is_refused(x_d):
    from gsmpc.control import Controller
    from gsmpc.plant.ode import OdePlant
    from gsmpc.study.disturbances import Zero
    from gsmpc.study.loop import closed_loop

    with pytest.raises(ValueError, match="the target x_d must be a finite number"):
        closed_loop(OdePlant(), Controller(), x_d, Zero(), Zero(), 1.0)


# -- a viewer that does not answer ------------------------------------------------------------------

def test_a_silent_viewer_costs_one_bounded_wait_per_run(tmp_path):
    with silent_server() as port:
        r, elapsed = sim(tmp_path, "--scenario", "gauss_xd1", "--duration", "1", "--jobs", "2", "--no-figure",
                         "--rerun-connect", f"rerun+http://127.0.0.1:{port}/proxy")
    assert r.returncode == 0, r.stderr
    warnings = [ln for ln in r.stderr.splitlines() if "warning" in ln.lower()]
    assert len(warnings) == 1 and "did not answer within 1 s" in warnings[0], r.stderr
    assert elapsed < 30  # one probe, not a close timeout per case


# -- reproducible files ----------------------------------------------------------------------------

def _payloads(path: Path, topic: str) -> list[bytes]:
    with open(path, "rb") as fh:
        return [m.data for _, _, m in make_reader(fh).iter_messages(topics=[topic])]


def test_the_same_command_gives_the_same_files_with_1_or_2_jobs(tmp_path):
    runs = {}
    for jobs in ("1", "2", "1"):
        out = tmp_path / f"j{jobs}-{len(runs)}"
        r, _ = sim(out, "--scenario", "gauss_xd1", "--duration", "2", "--jobs", jobs, "--no-rerun", "--no-figure")
        assert r.returncode == 0, r.stderr
        runs[out] = out / "gauss_xd1"
    first, *others = runs.values()
    for d in others:
        for case in "ABCD":
            assert (d / f"{case}.csv").read_bytes() == (first / f"{case}.csv").read_bytes()
            assert _payloads(d / f"{case}.mcap", "/state") == _payloads(first / f"{case}.mcap", "/state")
            assert len(_payloads(d / f"{case}.mcap", "/tf")) == len(_payloads(first / f"{case}.mcap", "/tf"))


def test_timings_are_a_separate_column_set(tmp_path):
    r, _ = sim(tmp_path, "--scenario", "pulse_xd1", "--case", "A", "--duration", "1", "--timings", "--no-rerun",
               "--no-figure", "--no-mcap")
    assert r.returncode == 0, r.stderr
    header = (tmp_path / "pulse_xd1" / "A.csv").read_text().splitlines()[0].split(",")
    assert "solve_time" in header
    m = json.loads((tmp_path / "pulse_xd1" / "metrics.json").read_text())
    assert m["cases"]["A"]["step_time_median"] > 0  # wall-clock figures live in metrics.json
