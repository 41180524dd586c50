"""The plan cache heals itself (docs/reliability.md, "The plan cache"): every broken entry is a miss,
planned again and overwritten, and a later lookup is a hit with the right plan; a folder that
cannot be written or read costs one warning line and the run goes on uncached. Real files, the
real planner (a coarse 0.5 m move, about 0.2 s a plan)."""

from __future__ import annotations

import io
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("casadi", reason="the planner needs CasADi (pip install 'gsmpc[plan]')")

from gsmpc.control import trajectory as tj  # noqa: E402
from gsmpc.model.params import PARAMS  # noqa: E402

FAST = tj.PlanSettings(free_intervals=15, substeps=1)  # coarse (0.2 s): the cache is under test, not the plan
D = 0.5  # [m] the move looked up in every test
OTHER = 1.0  # [m] the move whose entry is put under D's name


@pytest.fixture(autouse=True)
def fresh_warnings(monkeypatch):
    """Each test starts as a new process would: no folder warned about yet."""
    monkeypatch.setattr(tj, "_WARNED", set())


@pytest.fixture(scope="module")
def golden(tmp_path_factory):
    """The entries of D and OTHER as the cache writes them (planned once for the module)."""
    folder = tmp_path_factory.mktemp("golden")
    cache = tj.PlanCache(folder)
    plans = {d: cache.get(d, PARAMS, FAST) for d in (D, OTHER)}
    return {"key": plans[D].key, "plan": plans[D], "raw": cache.path(plans[D].key).read_bytes(),
            "other_raw": cache.path(plans[OTHER].key).read_bytes()}


def arrays(raw: bytes) -> dict:
    with np.load(io.BytesIO(raw), allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def npz(**a) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **a)
    return buf.getvalue()


def leftovers(folder: Path) -> list[Path]:
    return [p for p in folder.iterdir() if p.name.endswith(".part")]


def same_plan(a: tj.Plan, b: tj.Plan) -> bool:
    return (a.X.shape == b.X.shape and a.u.shape == b.u.shape and np.allclose(a.X, b.X, atol=1e-9)
            and np.allclose(a.u, b.u, atol=1e-6) and a.distance == b.distance and a.Ts == b.Ts)


def assert_healed(folder: Path, golden) -> None:
    """A new cache (a later run) finds the right plan in the folder, and nothing half-written."""
    later = tj.PlanCache(folder)
    plan = later.get(D, PARAMS, FAST)
    assert (later.hits, later.misses) == (1, 0) and plan.cached, later.last_miss
    assert same_plan(plan, golden["plan"])
    assert not leftovers(folder), leftovers(folder)


def _forged(g):
    """OTHER's arrays under D's meta: the key checks pass, the plan's end point does not."""
    a = arrays(g["other_raw"])
    a["meta"] = arrays(g["raw"])["meta"]
    return npz(**a)


def _old_format(g):
    """An entry as the cache wrote it before it stored its key's document."""
    a = arrays(g["raw"])
    meta = json.loads(str(a["meta"]))
    del meta["key_doc"]
    return npz(X=a["X"], u=a["u"], meta=np.array(json.dumps(meta)))


def _with(**change):
    def make(g):
        a = arrays(g["raw"])
        for k, f in change.items():
            a[k] = f(a[k].copy())
        return npz(**a)
    return make


def _nan_in_middle(X):
    X[len(X) // 2, 2] = np.nan
    return X


def _inf_u(u):
    u[3] = np.inf
    return u


#: Each broken entry, and what the rejection says (``PlanCache.last_miss``).
FAULTS = {
    "truncated": (lambda g: g["raw"][: len(g["raw"]) // 2], "BadZipFile"),
    "truncated_tail": (lambda g: g["raw"][:-8], "BadZipFile"),
    "garbage": (lambda g: bytes(range(256)) * 8, "pickled"),  # neither zip nor .npy: numpy's pickle refusal
    "garbage_zip_magic": (lambda g: b"PK\x03\x04" + bytes(range(256)) * 8, "BadZipFile"),
    "zero_bytes": (lambda g: b"", "EOFError"),
    "X_one_row_short": (_with(X=lambda X: X[:-1]), "shape"),
    "X_transposed": (_with(X=lambda X: X.T.copy()), "shape"),
    "u_as_column": (_with(u=lambda u: u[:, None]), "shape"),
    "X_nan": (_with(X=_nan_in_middle), "non-finite"),
    "u_inf": (_with(u=_inf_u), "non-finite"),
    "another_keys_plan": (lambda g: g["other_raw"], "another key"),
    "forged_meta": (_forged, "does not go from rest at 0 to rest at 0.5 m"),
    "old_format": (_old_format, "another key"),
}


@pytest.mark.parametrize("fault", list(FAULTS))
def test_a_broken_entry_is_planned_again_and_overwritten(fault, golden, tmp_path, capsys):
    make, why = FAULTS[fault]
    entry = tmp_path / f"{golden['key']}.npz"
    entry.write_bytes(make(golden))
    cache = tj.PlanCache(tmp_path)
    plan = cache.get(D, PARAMS, FAST)
    assert (cache.hits, cache.misses) == (0, 1) and not plan.cached
    assert why in cache.last_miss, cache.last_miss
    assert same_plan(plan, golden["plan"])
    assert cache.problem is None and capsys.readouterr().err == ""  # the folder is fine: no warning
    assert_healed(tmp_path, golden)


def test_the_lookup_checks_the_stored_plant_and_settings(golden, tmp_path):
    """An entry of D whose document names other parameters is refused even under its own key's
    name (the document is compared with the lookup's, not only hashed)."""
    entry = tmp_path / f"{golden['key']}.npz"
    entry.write_bytes(golden["raw"])
    other = tj.plan_key(D, PARAMS.replace(m=1.1), FAST)
    shutil.copy(entry, tmp_path / f"{other}.npz")
    cache = tj.PlanCache(tmp_path)
    assert cache.load(golden["key"], D, PARAMS, FAST) is not None
    assert cache.load(golden["key"], D, PARAMS.replace(m=1.1), FAST) is None
    assert "differ" in cache.last_miss
    assert cache.load(golden["key"], D, PARAMS, tj.PlanSettings(free_intervals=31)) is None
    assert cache.load(other, D, PARAMS.replace(m=1.1), FAST) is None  # D's plan under m = 1.1's name
    assert "another key" in cache.last_miss


@pytest.mark.parametrize("where", ["a_file", "under_a_file"])
def test_a_cache_path_that_is_a_file_warns_once_and_plans_uncached(where, golden, tmp_path, capsys):
    blocker = tmp_path / "cache"
    blocker.write_bytes(b"not a folder")
    folder = blocker if where == "a_file" else blocker / "plans"
    first = tj.PlanCache(folder)
    plan = first.get(D, PARAMS, FAST)
    assert same_plan(plan, golden["plan"]) and not plan.cached
    tj.PlanCache(folder).get(D, PARAMS, FAST)  # a second cache object in the same process: silent
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith(f"gsmpc: warning: plan cache {folder} ") and "is a file, not a folder" in lines[0]
    assert "Traceback" not in lines[0]
    assert blocker.read_bytes() == b"not a folder"  # untouched
    assert first.problem and "file" in first.problem


@pytest.fixture
def read_only(tmp_path):
    """A folder that refuses writes, even root's (a read-only bind mount), holding a garbage entry
    under D's key: yields (the read-only view, the same folder writable)."""
    src, ro = tmp_path / "src", tmp_path / "ro"
    src.mkdir()
    ro.mkdir()
    if hasattr(os, "geteuid") and os.geteuid() == 0:
        # chmod does not stop root; a read-only mount does (EROFS)
        if not shutil.which("mount") or subprocess.run(
                ["mount", "--bind", str(src), str(ro)], capture_output=True).returncode != 0:
            pytest.skip("cannot bind-mount here")
        try:
            if subprocess.run(["mount", "-o", "remount,ro,bind", str(ro)], capture_output=True).returncode != 0:
                pytest.skip("cannot remount read-only here")
            yield ro, src
        finally:
            subprocess.run(["umount", str(ro)], capture_output=True)
    else:
        ro.rmdir()
        ro = src
        ro.chmod(0o555)
        try:
            yield ro, src
        finally:
            src.chmod(0o755)


def test_a_read_only_folder_warns_once_and_heals_when_writable(read_only, golden, capsys):
    ro, rw = read_only
    (rw / f"{golden['key']}.npz").write_bytes(b"garbage")
    with pytest.raises(OSError):  # the folder really refuses this process's writes
        (ro / "probe").write_bytes(b"")
    cache = tj.PlanCache(ro)
    plan = cache.get(D, PARAMS, FAST)
    assert same_plan(plan, golden["plan"]) and cache.misses == 1
    cache.get(D, PARAMS, FAST)  # again: planned again (nothing kept), no second line
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1, lines
    reason = "Read-only file system" if ro != rw else "Permission denied"
    assert lines[0] == f"gsmpc: warning: plan cache {ro} cannot be written ({reason}); plans are not kept"
    assert (rw / f"{golden['key']}.npz").read_bytes() == b"garbage" and not leftovers(rw)
    # writable again, the same folder heals on the next lookup
    cache = tj.PlanCache(rw)
    cache.get(D, PARAMS, FAST)
    assert cache.misses == 1 and capsys.readouterr().err == ""
    assert_healed(rw, golden)


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() == 0,
                    reason="root reads any folder whatever its mode (an unreadable path for root: "
                           "test_a_cache_path_that_is_a_file_warns_once_and_plans_uncached)")
def test_an_unreadable_folder_warns_once_and_plans_uncached(golden, tmp_path, capsys):
    folder = tmp_path / "plans"
    folder.mkdir()
    (folder / f"{golden['key']}.npz").write_bytes(golden["raw"])
    folder.chmod(0)
    try:
        plan = tj.PlanCache(folder).get(D, PARAMS, FAST)
    finally:
        folder.chmod(0o755)
    assert same_plan(plan, golden["plan"]) and not plan.cached
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and "cannot be read (Permission denied)" in lines[0], lines


def cli(cache: Path, out: Path) -> subprocess.CompletedProcess:
    """The red team's command (1 s is enough: the plan is looked up at the first step)."""
    env = {**os.environ, tj.CACHE_ENV: str(cache)}
    return subprocess.run([sys.executable, "-m", "gsmpc.sim", "--scenario", "pulse_xd1", "--case", "A",
                           "--controller", "tracking", "--duration", "1", "--out", str(out),
                           "--quiet", "--no-mcap", "--no-rerun", "--no-figure"],
                          capture_output=True, text=True, timeout=300, env=env)


def test_the_cli_runs_uncached_with_one_warning_line(tmp_path):
    """$GSMPC_CACHE a file: exit 0, one warning line, no traceback."""
    blocker = tmp_path / "cache"
    blocker.write_bytes(b"")
    r = cli(blocker, tmp_path / "runs")
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr, r.stderr
    warnings = [ln for ln in r.stderr.splitlines() if "warning" in ln.lower()]
    assert warnings == [f"gsmpc: warning: plan cache {blocker} cannot be read (it is a file, not a folder); "
                        "planning without it"], r.stderr
    assert blocker.read_bytes() == b""


def test_the_cli_heals_a_truncated_entry(golden, tmp_path):
    """The red team's first finding, end to end: a truncated entry under the run's key."""
    key = tj.plan_key(1.0, PARAMS, tj.PlanSettings())  # pulse_xd1's move with the tracking defaults
    folder = tmp_path / "plans"
    folder.mkdir()
    (folder / f"{key}.npz").write_bytes(golden["raw"][:100])
    r = cli(folder, tmp_path / "runs")
    assert r.returncode == 0 and "Traceback" not in r.stderr and "warning" not in r.stderr, r.stderr
    assert [p.name for p in folder.iterdir()] == [f"{key}.npz"]  # that key, overwritten, nothing else
    later = tj.PlanCache(folder)
    assert later.load(key, 1.0, PARAMS, tj.PlanSettings()) is not None, later.last_miss
