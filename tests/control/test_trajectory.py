"""The planner: its plans satisfy eq. 14 under an independent RK4 and meet their bounds; the cache
is hit on a repeat and missed when anything that shapes a plan changes.

The plan cache heals itself (docs/reliability.md, "The plan cache"): every broken entry is a miss,
planned again and overwritten, and a later lookup is a hit with the right plan; a folder that
cannot be written or read costs one warning line and the run goes on uncached. Real files, the
real planner (a coarse 0.5 m move, about 0.2 s a plan)."""

from __future__ import annotations

import io
import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("casadi", reason="the planner needs CasADi (pip install 'gsmpc[plan]')")

from gsmpc.control import trajectory as tj  # noqa: E402
from gsmpc.model.dynamics import f  # noqa: E402
from gsmpc.model.params import PARAMS  # noqa: E402


#: The independent check: RK4 at 1 ms (the MuJoCo step) against the plan's 4 x 5 ms per Ts.
CHECK_DT = 0.001  # [s]
#: Tolerance of the check on every planned state [m, m/s, rad, rad/s]. The open-loop rollout is
#: unstable (the upright pole), so the plan's 5 ms RK4 error grows along the move: measured
#: 1.2e-4 (1 m) and 3.5e-4 (2 m), mostly in theta_dot. 1e-3 holds that and still catches a wrong
#: model: 1 % on the pole mass moves the rollout by more than 1e-2.
STATE_TOL = 1e-3


def rk4_rollout(u, Ts, dt=CHECK_DT, p=PARAMS, X0=None):
    """Integrate eq. 14 (gsmpc.model.dynamics.f) from X0 (default rest) with u held over each Ts."""
    n_sub = round(Ts / dt)
    X = np.zeros(4) if X0 is None else np.asarray(X0, dtype=float)
    out = [X.copy()]
    fine = [X.copy()]
    for uk in u:
        U = np.array([uk, 0.0, 0.0])
        for _ in range(n_sub):
            k1 = f(X, U, p)
            k2 = f(X + dt / 2 * k1, U, p)
            k3 = f(X + dt / 2 * k2, U, p)
            k4 = f(X + dt * k3, U, p)
            X = X + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            fine.append(X.copy())
        out.append(X.copy())
    return np.array(out), np.array(fine)


def test_casadi_model_is_eq_14():
    F = tj.casadi_dynamics(PARAMS)
    rng = np.random.default_rng(1)
    for _ in range(20):
        X = rng.uniform([-5, -10, -1.4, -8], [5, 10, 1.4, 8])
        u = rng.uniform(-100, 100)
        assert np.allclose(np.asarray(F(X, u)).ravel(), f(X, np.array([u, 0.0, 0.0])), rtol=1e-12, atol=1e-12)


@pytest.fixture(scope="module")
def plans():
    """The default settings' plans for a 1 m and a -2 m move (planned once for the module)."""
    return {d: tj.plan_move(d, PARAMS, tj.PlanSettings()) for d in (1.0, -2.0)}


@pytest.mark.parametrize("distance", [1.0, -2.0])
def test_plan_follows_eq_14_and_meets_its_bounds(distance, plans):
    s = tj.PlanSettings()
    plan = plans[distance]
    X, fine = rk4_rollout(plan.u, plan.Ts)
    assert np.abs(X - plan.X).max() <= STATE_TOL
    assert np.abs(X[-1] - [distance, 0, 0, 0]).max() <= STATE_TOL  # rest at the target
    assert np.abs(plan.X[0]).max() <= 1e-12  # from rest at 0
    assert np.abs(plan.u).max() <= PARAMS.u_max - s.force_reserve + 1e-6
    assert np.abs(plan.u).max() >= PARAMS.u_max - s.force_reserve - 1e-3  # it uses the authority
    # the theta bound holds at the nodes, and between them within what one Ts can add
    assert np.abs(plan.X[:, 2]).max() <= s.theta_limit + 1e-6
    assert np.abs(fine[:, 2]).max() <= s.theta_limit + math.radians(0.5)
    # the grid plan is the free-time optimum rounded up to whole periods
    assert plan.t_min <= plan.duration < plan.t_min + (tj.GRID_RETRIES + 1) * plan.Ts
    assert 0.3 < plan.t_min < 1.5 * math.sqrt(abs(distance))  # a fast move, not a crawl


def test_the_check_catches_a_wrong_model(plans):
    plan = plans[1.0]
    X, _ = rk4_rollout(plan.u, plan.Ts, p=PARAMS.replace(m=1.01))
    assert np.abs(X - plan.X).max() > 10 * STATE_TOL


@pytest.mark.slow  # long: in the slow suite, which CI runs too
def test_theta_limit_is_met_and_costs_time(plans):
    loose = plans[1.0]  # 55 deg: not reached on a 1 m move
    tight = tj.plan_move(1.0, PARAMS, tj.PlanSettings(theta_limit=math.radians(20.0)))
    assert np.abs(tight.X[:, 2]).max() <= math.radians(20.0) + 1e-6
    assert np.abs(loose.X[:, 2]).max() > math.radians(25.0)
    assert tight.t_min > loose.t_min + 0.05


FAST = tj.PlanSettings(free_intervals=30)  # coarse, for the cache tests


def close(a: tj.Plan, b: tj.Plan, u_tol: float = 1e-9) -> bool:
    """The same plan: length, T*, inputs and states (u to ``u_tol`` N, X 1e-9)."""
    return (a.n == b.n and abs(a.t_min - b.t_min) <= 1e-9 and np.abs(a.u - b.u).max() <= u_tol
            and np.abs(a.X - b.X).max() <= 1e-9)


def fresh_builds(monkeypatch) -> None:
    """From here on, every solve on a solver built for it (plan_nlp's in-process cache bypassed)."""
    monkeypatch.setattr(tj.plan_nlp, "free_time", tj.plan_nlp.free_time.__wrapped__)
    monkeypatch.setattr(tj.plan_nlp, "grid", tj.plan_nlp.grid.__wrapped__)


def test_a_kept_solver_plans_as_a_fresh_build(plans, monkeypatch):
    """The solvers kept in the process (built for the 1 m fixture, used for 0.8 m since) plan 1 m
    as solvers built for it do: nothing of an earlier solve leaks into the next."""
    s = tj.PlanSettings()
    tj.plan_move(0.8, PARAMS, s)
    hits = tj.plan_nlp.free_time.cache_info().hits
    kept = tj.plan_move(1.0, PARAMS, s)
    assert tj.plan_nlp.free_time.cache_info().hits == hits + 1  # it was the kept solver
    fresh_builds(monkeypatch)
    assert close(kept, tj.plan_move(1.0, PARAMS, s))
    assert close(kept, plans[1.0])


def test_one_solver_plans_another_plant_as_its_own(plans, monkeypatch):
    """The plant is an input of the kept solvers: another plant's plan through them is the plan a
    fresh build gives it, follows its model and not the default one, and meets its input bound."""
    s, other = tj.PlanSettings(), PARAMS.replace(M=1.2, eta=12.0, u_max=80.0)
    kept = tj.plan_move(1.0, other, s)
    fresh_builds(monkeypatch)
    assert close(kept, tj.plan_move(1.0, other, s))
    assert np.abs(kept.u).max() <= 80.0 - s.force_reserve + 1e-6
    assert np.abs(rk4_rollout(kept.u, kept.Ts, p=other)[0] - kept.X).max() <= STATE_TOL
    assert np.abs(rk4_rollout(kept.u, kept.Ts)[0] - kept.X).max() > 10 * STATE_TOL
    assert kept.t_min > plans[1.0].t_min  # less force, more mass: slower


def test_the_virtual_machine_plans_as_the_compiled_code(plans, monkeypatch):
    fresh_builds(monkeypatch)
    monkeypatch.setattr(tj.plan_nlp, "COMPILE_FLAGS", None)
    assert close(tj.plan_move(1.0, PARAMS, tj.PlanSettings()), plans[1.0], u_tol=1e-6)


def test_a_failed_compile_warns_once_and_plans_on_the_virtual_machine(monkeypatch, capsys):
    fresh_builds(monkeypatch)
    monkeypatch.setattr(tj.plan_nlp, "COMPILE_FLAGS", ("-no-such-compiler-flag",))
    monkeypatch.setattr(tj.plan_nlp, "_WARNED", [])
    a = tj.plan_move(0.5, PARAMS, FAST)
    b = tj.plan_move(0.5, PARAMS, FAST)
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("gsmpc:")]
    assert len(lines) == 1 and "could not be compiled" in lines[0] and "virtual machine" in lines[0], lines
    monkeypatch.setattr(tj.plan_nlp, "COMPILE_FLAGS", ("-O1",))
    monkeypatch.setattr(tj.plan_nlp, "_WARNED", [])
    assert close(a, b) and close(a, tj.plan_move(0.5, PARAMS, FAST), u_tol=1e-6)


def test_a_guess_from_a_nearby_plan_finds_the_same_optimum(plans):
    near = tj.plan_move(0.9, PARAMS, tj.PlanSettings())
    warm = tj.plan_move(1.0, PARAMS, tj.PlanSettings(), guess=(near.t, near.X, near.u))
    assert warm.n == plans[1.0].n and abs(warm.t_min - plans[1.0].t_min) <= 1e-9
    assert np.abs(warm.u - plans[1.0].u).max() <= 1e-5 and np.abs(warm.X - plans[1.0].X).max() <= 1e-6


def test_a_plan_from_a_moving_start_and_an_infeasible_one():
    """A re-plan mid-move starts where the plant is and ends at rest at the distance; a start the
    theta bound cannot be met from raises PlanError (the robust controller then widens the bound)."""
    start = np.array([0.0, 1.5, 0.2, -0.5])
    plan = tj.plan_move(1.0, PARAMS, tj.PlanSettings(), start=start, max_iter=200)
    assert np.abs(plan.X[0] - start).max() <= 1e-9
    X, _ = rk4_rollout(plan.u, plan.Ts, X0=start)
    assert np.abs(X - plan.X).max() <= STATE_TOL and np.abs(X[-1] - [1.0, 0, 0, 0]).max() <= STATE_TOL
    with pytest.raises(tj.PlanError):  # 75 deg and falling on: 55 deg one period later is out of reach
        tj.plan_move(1.0, PARAMS, tj.PlanSettings(), start=np.array([0.0, 0.0, 1.3, 3.0]), max_iter=50)


def test_cache_hits_on_a_repeat_and_misses_on_each_key(tmp_path, monkeypatch):
    cache = tj.PlanCache(tmp_path)
    assert not cache.holds(0.5, PARAMS, FAST)
    first = cache.get(0.5, PARAMS, FAST)
    assert (cache.hits, cache.misses) == (0, 1) and not first.cached
    assert cache.holds(0.5, PARAMS, FAST) and not cache.holds(0.6, PARAMS, FAST)
    assert not cache.holds(0.5, PARAMS.replace(m=1.1), FAST)
    assert list(tmp_path.glob("*.npz")) == [cache.path(first.key)]
    assert not list(tmp_path.glob("*.part"))  # nothing half-written left behind
    again = cache.get(0.5, PARAMS, FAST)
    assert (cache.hits, cache.misses) == (1, 1) and again.cached
    assert np.array_equal(again.X, first.X) and np.array_equal(again.u, first.u)
    assert again.t_min == first.t_min

    changes = [(0.6, PARAMS, FAST), (0.5, PARAMS.replace(m=1.1), FAST),
               (0.5, PARAMS, tj.PlanSettings(free_intervals=30, force_reserve=20.0)),
               (0.5, PARAMS, tj.PlanSettings(free_intervals=30, theta_limit=math.radians(30.0)))]
    for i, (d, p, s) in enumerate(changes):
        plan = cache.get(d, p, s)
        assert (cache.hits, cache.misses) == (1, 2 + i), (d, p, s)
        assert not plan.cached
    assert len(list(tmp_path.glob("*.npz"))) == 1 + len(changes)
    # a different planner code version misses too
    monkeypatch.setattr(tj, "CODE_VERSION", "another-version")
    cache.get(0.5, PARAMS, FAST)
    assert (cache.hits, cache.misses) == (1, 1 + len(changes) + 1)


def test_cache_folder_from_the_environment(tmp_path, monkeypatch):
    monkeypatch.setenv(tj.CACHE_ENV, str(tmp_path / "plans"))
    assert tj.cache_dir() == tmp_path / "plans"
    monkeypatch.delenv(tj.CACHE_ENV)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert tj.cache_dir() == tmp_path / "gsmpc" / "plans"


def test_unreadable_cache_file_is_planned_again(tmp_path):
    cache = tj.PlanCache(tmp_path)
    key = tj.plan_key(0.5, PARAMS, FAST)
    cache.path(key).write_bytes(b"not a plan")
    plan = cache.get(0.5, PARAMS, FAST)
    assert cache.misses == 1 and plan.n > 0
    assert tj.PlanCache(tmp_path).load(key) is not None


from gsmpc.control import trajectory as tj  # noqa: E402
from gsmpc.model.params import PARAMS  # noqa: E402


COARSE = tj.PlanSettings(free_intervals=15, substeps=1)  # coarse (0.2 s): the cache is under test, not the plan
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
    plans = {d: cache.get(d, PARAMS, COARSE) for d in (D, OTHER)}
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
    plan = later.get(D, PARAMS, COARSE)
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
        for k, fn in change.items():
            a[k] = fn(a[k].copy())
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
    plan = cache.get(D, PARAMS, COARSE)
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
    other = tj.plan_key(D, PARAMS.replace(m=1.1), COARSE)
    shutil.copy(entry, tmp_path / f"{other}.npz")
    cache = tj.PlanCache(tmp_path)
    assert cache.load(golden["key"], D, PARAMS, COARSE) is not None
    assert cache.load(golden["key"], D, PARAMS.replace(m=1.1), COARSE) is None
    assert "differ" in cache.last_miss
    assert cache.load(golden["key"], D, PARAMS, tj.PlanSettings(free_intervals=31)) is None
    assert cache.load(other, D, PARAMS.replace(m=1.1), COARSE) is None  # D's plan under m = 1.1's name
    assert "another key" in cache.last_miss


@pytest.mark.parametrize("where", ["a_file", "under_a_file"])
def test_a_cache_path_that_is_a_file_warns_once_and_plans_uncached(where, golden, tmp_path, capsys):
    blocker = tmp_path / "cache"
    blocker.write_bytes(b"not a folder")
    folder = blocker if where == "a_file" else blocker / "plans"
    first = tj.PlanCache(folder)
    plan = first.get(D, PARAMS, COARSE)
    assert same_plan(plan, golden["plan"]) and not plan.cached
    tj.PlanCache(folder).get(D, PARAMS, COARSE)  # a second cache object in the same process: silent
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
    plan = cache.get(D, PARAMS, COARSE)
    assert same_plan(plan, golden["plan"]) and cache.misses == 1
    cache.get(D, PARAMS, COARSE)  # again: planned again (nothing kept), no second line
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1, lines
    reason = "Read-only file system" if ro != rw else "Permission denied"
    assert lines[0] == f"gsmpc: warning: plan cache {ro} cannot be written ({reason}); plans are not kept"
    assert (rw / f"{golden['key']}.npz").read_bytes() == b"garbage" and not leftovers(rw)
    # writable again, the same folder heals on the next lookup
    cache = tj.PlanCache(rw)
    cache.get(D, PARAMS, COARSE)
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
        plan = tj.PlanCache(folder).get(D, PARAMS, COARSE)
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


def test_plans_from_two_threads_are_solved_one_at_a_time_and_are_the_same(monkeypatch):
    """A plan beside the loop (a thread) and one in the loop's thread share the kept solvers: the
    planner solves one at a time, and each thread gets the plan it would get alone."""
    import threading

    inside, most = [0], [0]
    real = tj._solve

    def counted(*args):
        inside[0] += 1
        most[0] = max(most[0], inside[0])
        try:
            return real(*args)
        finally:
            inside[0] -= 1

    monkeypatch.setattr(tj, "_solve", counted)
    alone = {d: tj.plan_move(d, PARAMS, FAST) for d in (0.6, 0.7)}
    got = {}
    threads = [threading.Thread(target=lambda d=d: got.update({d: tj.plan_move(d, PARAMS, FAST)})) for d in (0.6, 0.7)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert most[0] == 1 and set(got) == {0.6, 0.7}
    for d in got:
        assert got[d].n == alone[d].n and np.array_equal(got[d].u, alone[d].u) and np.array_equal(got[d].X, alone[d].X)
