"""The signal table of docs/reliability.md, measured: each stop signal (INT, TERM, HUP) sent to the
main process or to the run's whole process group, for ``python -m gsmpc.sim`` (1 and 2 jobs) and
``python -m gsmpc.sweep`` (1 and 2 workers), through the public command lines only.

    python -m tools.signal_matrix [--only sim|sweep] [--signals INT,TERM] [--targets main,group] [--n 1,2]

Each run is started in its own session (as a terminal starts a command: its own process group),
signalled in the middle of its work, and then judged: the exit code (128 + the signal is the
promise), whether every file is valid (sim: every started case's CSV and MCAP, metrics.json, the
figure and the .rrd; sweep: the Parquet dataset reads back, with rows, and no temporary file),
a traceback on stderr, and the processes of the run's session still alive 5 s after it exited.
Linux only (it reads /proc). Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

LINGER = 5.0  # [s] after the run exits, the processes of its session must be gone by then

def sweep_file(name: str, points: int) -> str:
    """A sweep of 1 s runs of two controllers over ``points`` values of eta: long enough that a
    signal lands in the middle of it, with finished rows to keep."""
    return f"""
[sweep]
name = "{name}"
scenario = "pulse_xd1"
case = "A"
controllers = ["gsmpc", "single"]
set = {{ duration = 1.0 }}

[[sweep.axis]]
key = "plant.eta"
grid = {{ start = 5.0, stop = 15.0, num = {points} }}
"""


SWEEP = sweep_file("matrix", 200)


def session_members(sid: int) -> list[int]:
    """The live (not zombie) processes whose session id is ``sid``."""
    out = []
    for p in os.listdir("/proc"):
        if not p.isdigit():
            continue
        try:
            with open(f"/proc/{p}/stat") as fh:
                fields = fh.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[3]) == sid and fields[0] != "Z":
            out.append(int(p))
    return out


def wait_for(pred, timeout: float) -> bool:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if pred():
            return True
        time.sleep(0.05)
    return False


def sim_files_valid(d: Path) -> tuple[bool, str]:
    from mcap.reader import make_reader

    if list(d.parent.rglob("*.part")) or list(d.parent.glob(".*.tmp")):
        return False, "a .part or staging folder is left"
    mcaps = sorted(d.glob("*.mcap"))
    if not mcaps:
        return False, "no MCAP"
    for f in mcaps:
        with open(f, "rb") as fh:
            reader = make_reader(fh)
            if reader.get_summary() is None:
                return False, f"{f.name}: no summary"
            n = sum(1 for _ in reader.iter_messages(topics=["/state"]))
        csv = f.with_suffix(".csv")
        if n == 0 or not csv.is_file() or len(csv.read_text().splitlines()) != n + 1:
            return False, f"{f.name}: {n} rows, CSV disagrees"
    m = json.loads((d / "metrics.json").read_text())
    if set(m["cases"]) != {f.stem for f in mcaps}:
        return False, "metrics.json cases differ"
    png = d / f"{d.name}.png"
    if not png.is_file() or png.stat().st_size == 0:
        return False, "no figure"
    rerun = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    r = subprocess.run([rerun, "rrd", "verify", str(d / f"{d.name}.rrd")], capture_output=True, text=True,
                       timeout=60)
    if r.returncode != 0 or "1 file verified without error" not in r.stdout + r.stderr:
        return False, ".rrd does not verify"
    return True, f"{len(mcaps)} case(s)"


def sweep_files_valid(root: Path) -> tuple[bool, str]:
    import pyarrow.dataset as ds

    if list(root.rglob("*.tmp")):
        return False, "a temporary file is left"
    try:
        n = ds.dataset(root, format="parquet", partitioning="hive",
                       exclude_invalid_files=True).count_rows()
    except Exception as e:  # noqa: BLE001 - reported in the table
        return False, f"unreadable: {e}"
    return n > 0, f"{n} row(s)"


def run_one(kind: str, n: int, sig: signal.Signals, target: str, tmp: Path) -> dict:
    out = tmp / f"{kind}-{n}-{sig.name}-{target}"
    env = dict(os.environ)
    if kind == "sim":
        cmd = [sys.executable, "-m", "gsmpc.sim", "--scenario", "gauss_xd20", "--duration", "3600", "--jobs", str(n),
               "--quiet", "--out", str(out)]

        def ready():
            return len(list(out.glob(".gauss_xd20.*.tmp/*.mcap.part"))) >= n
    else:
        spec = tmp / "matrix.toml"
        spec.write_text(SWEEP)
        cmd = [sys.executable, "-m", "gsmpc.sweep", str(spec), "--out", str(out), "--workers", str(n), "--batch", "1",
               "--flush", "0", "--quiet"]

        def ready():
            return bool(list((out / "matrix.parquet").glob("controller=*/part-*.parquet")))
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            start_new_session=True)
    try:
        started = wait_for(ready, 120)
        time.sleep(0.5)
        if target == "group":
            os.killpg(proc.pid, sig)
        else:
            proc.send_signal(sig)
        try:
            _, err = proc.communicate(timeout=120)
        except subprocess.TimeoutExpired:
            proc.kill()
            _, err = proc.communicate()
            err += "\n(killed: no exit within 120 s)"
        t_exit = time.monotonic()
        time.sleep(max(0.0, LINGER - (time.monotonic() - t_exit)))
        left = session_members(proc.pid)
    finally:
        for p in session_members(proc.pid):  # the table's own cleanup
            try:
                os.kill(p, signal.SIGKILL)
            except OSError:
                pass
    valid, why = (sim_files_valid(out / "gauss_xd20") if kind == "sim" else sweep_files_valid(out / "matrix.parquet"))
    return {"kind": kind, "n": n, "sig": sig.name, "target": target, "code": proc.returncode,
            "expected": 128 + sig, "valid": valid, "why": why if started else "the run never got going",
            "left": len(left), "traceback": "Traceback" in err, "err": err}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", choices=("sim", "sweep"))
    ap.add_argument("--signals", default="INT,TERM,HUP")
    ap.add_argument("--targets", default="main,group")
    ap.add_argument("--n", default="1,2", help="jobs (sim) / workers (sweep)")
    ap.add_argument("--verbose", action="store_true", help="print each run's stderr")
    a = ap.parse_args(argv)
    kinds = [a.only] if a.only else ["sim", "sweep"]
    rows = []
    print("| command | n | signal | to | exit | files valid | traceback | left after 5 s |")
    print("|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory(prefix="signal-matrix-") as t:
        for kind in kinds:
            for n in (int(x) for x in a.n.split(",")):
                for s in a.signals.split(","):
                    for target in a.targets.split(","):
                        r = run_one(kind, n, signal.Signals["SIG" + s], target, Path(t))
                        rows.append(r)
                        ok = r["code"] == r["expected"]
                        print(f"| {'sim --jobs' if kind == 'sim' else 'sweep --workers'} | {n} | {r['sig']} | "
                              f"{target} | {r['code']}{'' if ok else ' (want ' + str(r['expected']) + ')'} | "
                              f"{'yes' if r['valid'] else 'no'} ({r['why']}) | {'yes' if r['traceback'] else 'no'} | "
                              f"{r['left']} |", flush=True)
                        if a.verbose:
                            print("    " + r["err"].strip().replace("\n", "\n    "), flush=True)
    bad = [r for r in rows if r["code"] != r["expected"] or not r["valid"] or r["left"] or r["traceback"]]
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
