"""Mutation testing of the core, one module at a time against that module's own tests.

Two parts per module:

1. mutmut (function and method bodies), configured by ``[tool.mutmut]`` in pyproject.toml; this
   tool runs it in a scratch copy of the checkout with ``only_mutate`` set to the module and the
   test selection set to the module's own test files (below), so a module's score says what
   *its* tests catch, not what the whole suite catches by accident.
2. A harness for what mutmut does not mutate: module-level constants, class attributes and
   dataclass defaults. Each named value is perturbed in turn (its first numeric literal moved:
   an int by +1, a float x to 1.5 x, 0.0 to 1.0; else a bool flipped or a string changed) by an
   AST rewrite into the scratch copy, and the module's tests are run: the value is "killed" when
   they fail.

A module's own tests are found by the layout of tests/ (docs/testing.md), not listed here: the
tests of ``gsmpc/<pkg>/<mod>.py`` are ``tests/<pkg>/test_<mod>.py``, of a package's
``gsmpc/<pkg>/__init__.py`` ``tests/<pkg>/test_<pkg>.py``, of ``gsmpc/<mod>.py``
``tests/test_<mod>.py`` (``own_test_file``). Every module with that file can be named, by its file
name ('spec') or its path under gsmpc/ ('sweep/spec'); where two such modules share a file name,
each is named by its path ('cli' is gsmpc/cli.py, 'sweep/cli' gsmpc/sweep/cli.py). ``--all`` runs
the core (``CORE``), smallest source first. Where a module's code is also tested through another
module's file, the small ``ALSO`` table adds that file to the module's selection (the controllers'
base and the paper's controller, dlqr in its users, the plant interface and the two plants, the
three parts of scenario reading, a case's disturbances built by its scenario). With it, a test
that calls a module's code on purpose and was in the module's selection before the tests were
laid out by module still is; what left a selection is other modules' tests (eq. 14 against the
Lagrangian, once in the selections of params and of both plants).

Usage (from the checkout's root; slow, CPU-heavy, not in CI)::

    python -m tools.mutation metrics disturbances     # named modules, in the order given
    python -m tools.mutation sweep/spec sweep/cli      # the same by path under gsmpc/
    python -m tools.mutation --all                     # every core module, smallest first
    python -m tools.mutation schedule --constants-only # only the constants harness
    python -m tools.mutation --list                    # the modules and their test files

Results print as a table and go to ``mutation-results.json`` (``--out``); docs/testing.md keeps the
dated scores and the surviving mutants judged equivalent. Re-run after each change to a core module.
"""

from __future__ import annotations

import argparse
import ast
import fnmatch
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from tools.machine import describe

ROOT = Path(__file__).resolve().parents[1]

PACKAGE = ROOT / "gsmpc"
TESTS = ROOT / "tests"

#: The core, what --all mutates: every module with its own test file in these packages, and these
#: modules elsewhere (paths under gsmpc/). It is the paper's loop and the study: the model, the
#: plants, the controllers and their parts, and the study's scenarios, disturbances and metrics.
#: The other modules with tests can be named on the command line (the logs, the sweeps, the study's
#: loop and runner, the command lines: their tests are mostly whole runs).
CORE = ("control", "model", "plant", "sweep", "registry.py", "settings.py", "command.py", "study/metrics.py",
        "study/disturbances.py", "study/scenarios.py", "study/scenario_file.py", "study/scenario_rules.py")
#: In a core package but not mutated by --all: the policy controller runs a user's function, and
#: its tests run the command line.
NOT_CORE = ("control/policy.py",)

#: module -> the other test files that also test it (their tests call its code on purpose).
ALSO: dict[str, tuple[str, ...]] = {
    # the base class's decide and configuration through the paper's controller, and every
    # registered controller (gsmpc and single among them) through the base's checks
    "control/base": ("tests/control/test_gsmpc.py",),
    "control/gsmpc": ("tests/control/test_base.py",),
    # the planner's NLPs through whole plans (the kept solvers, another plant, the uncompiled path)
    "control/plan_nlp": ("tests/control/test_trajectory.py",),
    # dlqr in the LQR's gain and in the MPC's prestabilising gain and terminal cost
    "control/riccati": ("tests/control/test_lqr.py", "tests/control/test_mpc.py"),
    # make_plant with other parameters; what every plant must do (both plants, parametrized)
    "plant": ("tests/plant/test_ode.py", "tests/plant/test_mujoco.py"),
    "plant/ode": ("tests/plant/test_plant.py",),
    "plant/mujoco": ("tests/plant/test_plant.py",),
    # a case's disturbances, built from their specs by its scenario
    "study/disturbances": ("tests/study/test_scenarios.py",),
    # the rules, the file parser and the Scenario are one reader: a rule is reached only through
    # the parser or the Scenario's validation
    "study/scenario_rules": ("tests/study/test_scenario_file.py", "tests/study/test_scenarios.py"),
    "study/scenario_file": ("tests/study/test_scenario_rules.py", "tests/study/test_scenarios.py"),
    "study/scenarios": ("tests/study/test_scenario_rules.py", "tests/study/test_scenario_file.py"),
}


def own_test_file(source: Path, root: Path = ROOT) -> Path:
    """The mirrored path of a module's own tests: gsmpc/<pkg>/<mod>.py -> tests/<pkg>/test_<mod>.py,
    gsmpc/<pkg>/__init__.py -> tests/<pkg>/test_<pkg>.py, gsmpc/<mod>.py -> tests/test_<mod>.py."""
    package = root / PACKAGE.name
    rel = source.relative_to(package)
    name = (rel.parent.name or package.name) if rel.name == "__init__.py" else rel.stem
    return root / TESTS.name / rel.parent / f"test_{name}.py"


def qualified(source: Path, root: Path = ROOT) -> str:
    """A module's name by its path under gsmpc/: 'control/mpc'; a package by its folder: 'plant'."""
    return _qualified(source.relative_to(root / PACKAGE.name))


def _qualified(rel: Path) -> str:
    return (rel.parent.as_posix() if rel.name == "__init__.py" else rel.with_suffix("").as_posix()) or PACKAGE.name


def is_core(source: Path, root: Path = ROOT) -> bool:
    rel = source.relative_to(root / PACKAGE.name).as_posix()
    return rel not in NOT_CORE and any(rel == c or rel.startswith(c + "/") for c in CORE)


def derive_modules(root: Path = ROOT) -> dict[str, tuple[str, tuple[str, ...], bool]]:
    """name -> (source file, its test files, core?) for every module of gsmpc/ with its own test
    file, the core smallest source first (the order of --all), then the others. A name is the
    module's file name without .py ('mpc'), a package's folder name ('plant'), or, where two
    modules with their own test files share that name, each one's qualified name ('cli' for
    gsmpc/cli.py, 'sweep/cli' for gsmpc/sweep/cli.py): names are unique, and ``lookup`` also
    takes every module's qualified name ('sweep/spec', 'study/metrics')."""
    found = []
    for source in sorted((root / PACKAGE.name).rglob("*.py")):
        if "__pycache__" in source.parts or not own_test_file(source, root).is_file():
            continue
        q = qualified(source, root)
        tests = (own_test_file(source, root), *(root / t for t in ALSO.get(q, ())))
        found.append((q, source, tests))
    short = [q.rsplit("/", 1)[-1] for q, _, _ in found]
    found.sort(key=lambda f: (not is_core(f[1], root), f[1].stat().st_size, f[0]))
    out = {}
    for q, source, tests in found:
        name = q.rsplit("/", 1)[-1]
        name = name if short.count(name) == 1 else q
        out[name] = (source.relative_to(root).as_posix(), tuple(t.relative_to(root).as_posix() for t in tests),
                     is_core(source, root))
    return out


def lookup(name: str, modules: dict | None = None) -> str | None:
    """The key in ``modules`` (default MODULES) of a module named by its key ('spec') or by its
    qualified name ('sweep/spec', also 'sweep.spec'); None when no module has that name."""
    modules = MODULES if modules is None else modules
    if name in modules:
        return name
    want = name.replace(".", "/")
    for key, (source, _, _) in modules.items():
        if want == _qualified(Path(source).relative_to(PACKAGE.name)):
            return key
    return None


#: name -> (source file, its test files, core?), derived from the layout (``derive_modules``).
MODULES = derive_modules()


#: Modules whose mutants run in processes forked from a fork server (mutmut's process_isolation =
#: "forkserver") instead of from mutmut's main process: their tests start Dask clusters, and a fork
#: of a process that has run them (mutmut's stats and clean runs) inherits Dask's state without its
#: threads, so that a LocalCluster started in the fork hangs until mutmut's timeout.
FORKSERVER = ("sweep/",)

#: What the scratch copy needs: the package, the MJCF, the tests and the configuration.
COPY = ("gsmpc", "models", "tests", "pyproject.toml")

#: Extra pytest arguments of every run: quiet, no cache files, stop at the first failure, and
#: without the full 30 s study runs of the fast suite (seconds per mutant; the module's synthetic
#: tests are the ones meant to catch its mutants). As [tool.mutmut]'s pytest_add_cli_args.
PYTEST_ARGS = ["-q", "-x", "-p", "no:cacheprovider", "-n", "0", "-m", "not slow and not viewer and not study_run"]


@dataclass
class Result:
    module: str
    killed: int = 0
    total: int = 0
    survived: list[str] = field(default_factory=list)
    diffs: dict[str, str] = field(default_factory=dict)
    other: dict[str, int] = field(default_factory=dict)  # timeouts, no tests, ...
    constants_killed: int = 0
    constants_total: int = 0
    constants_survived: list[str] = field(default_factory=list)
    constants_skipped: list[str] = field(default_factory=list)
    seconds: float = 0.0

    @property
    def score(self) -> float | None:
        return 100.0 * self.killed / self.total if self.total else None


def scratch_copy(dest: Path) -> None:
    for name in COPY:
        src = ROOT / name
        if src.is_dir():
            shutil.copytree(src, dest / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        else:
            shutil.copy2(src, dest / name)


def clean_env() -> dict[str, str]:
    """The environment of a run: the scratch copy's package must win over any other gsmpc."""
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    return env


def isolation(source: str) -> str | None:
    """mutmut's process_isolation for a module's mutants: "forkserver" for FORKSERVER's, else
    mutmut's default (None)."""
    rel = Path(source).relative_to(PACKAGE.name).as_posix()
    return "forkserver" if any(rel.startswith(prefix) for prefix in FORKSERVER) else None


def set_mutmut_scope(pyproject: Path, source: str, tests: tuple[str, ...]) -> None:
    """Point the scratch copy's [tool.mutmut] at one module and its own tests (and, for the
    modules in FORKSERVER, at mutmut's fork server)."""
    text = pyproject.read_text()
    head, sep, rest = text.partition("[tool.mutmut]")
    if not sep:
        raise SystemExit("pyproject.toml has no [tool.mutmut] table")
    # drop the keys this tool sets, keep the rest of the table (and the tables after it)
    lines, tail, in_table = [], [], True
    for line in rest.splitlines():
        if in_table and line.startswith("["):
            in_table = False
        if in_table and line.split("=")[0].strip() in ("only_mutate", "pytest_add_cli_args_test_selection",
                                                         "process_isolation"):
            continue
        (lines if in_table else tail).append(line)
    scoped = [f"only_mutate = {json.dumps([source])}",
              f"pytest_add_cli_args_test_selection = {json.dumps(list(tests))}"]
    if isolation(source) is not None:
        scoped.append(f"process_isolation = {json.dumps(isolation(source))}")
    pyproject.write_text(head + sep + "\n" + "\n".join(scoped + [ln for ln in lines if ln.strip()]) + "\n\n"
                         + "\n".join(tail) + "\n")


def selected(statuses: dict[str, str], patterns) -> dict[str, str]:
    """The mutants (name -> status) whose names match one of the fnmatch ``patterns``."""
    return {n: st for n, st in statuses.items() if any(fnmatch.fnmatch(n, pat) for pat in patterns)}


def run_mutmut(work: Path, module: str, source: str, tests: tuple[str, ...], jobs: int, res: Result,
               mutants: tuple[str, ...] = (), log: Path | None = None) -> None:
    """mutmut on the module (``mutants``: only the mutants whose names match these fnmatch patterns,
    e.g. ``gsmpc.sweep.engine.x_run_sweep__mutmut_*``; the score then counts those alone). mutmut's
    output goes to ``log``, outside the scratch copy, so that it outlives a run that loses the copy."""
    set_mutmut_scope(work / "pyproject.toml", source, tests)
    env = clean_env()
    log = log or work / "mutmut-run.log"
    with open(log, "w") as fh:
        run = subprocess.run([sys.executable, "-m", "mutmut", "run", "--max-children", str(jobs), *mutants],
                             cwd=work, env=env, stdout=fh, stderr=subprocess.STDOUT, check=False)
    if run.returncode != 0:  # e.g. its forced-fail check broke the test collection: no score at all
        print(log.read_text()[-3000:])
        lost = "" if (work / "pyproject.toml").exists() else "; the scratch copy was deleted during the run"
        raise SystemExit(f"{module}: mutmut run failed (exit {run.returncode}{lost}; log above, whole in {log})")
    subprocess.run([sys.executable, "-m", "mutmut", "export-cicd-stats"], cwd=work, env=env,
                   capture_output=True, check=False)
    stats_file = work / "mutants" / "mutmut-cicd-stats.json"
    if not stats_file.exists():
        print(log.read_text()[-3000:])
        raise SystemExit(f"{module}: mutmut produced no statistics (log above)")
    stats = json.loads(stats_file.read_text())
    res.killed, res.total = stats["killed"], stats["total"]
    res.other = {k: v for k, v in stats.items() if k not in ("killed", "survived", "total") and v}
    out = subprocess.run([sys.executable, "-m", "mutmut", "results", "--all", "true"], cwd=work, env=env,
                         capture_output=True, text=True, check=False).stdout
    statuses = dict(line.strip().rpartition(": ")[::2] for line in out.splitlines() if ": " in line)
    if mutants:  # the selection's own score: the mutants it names
        statuses = selected(statuses, mutants)
        res.killed, res.total = sum(st == "killed" for st in statuses.values()), len(statuses)
        res.other = {st: sum(v == st for v in statuses.values()) for st in set(statuses.values()) - {"killed", "survived"}}
    for name, status in statuses.items():
        if status == "survived":
            res.survived.append(name)
            show = subprocess.run([sys.executable, "-m", "mutmut", "show", name], cwd=work, env=env,
                                  capture_output=True, text=True, check=False).stdout
            res.diffs[name] = "\n".join(ln for ln in show.splitlines()
                                        if ln[:1] in "+-" and ln[:3] not in ("+++", "---"))


# -- the constants harness ---------------------------------------------------------------------------

def _is_dataclass(cls: ast.ClassDef) -> bool:
    for d in cls.decorator_list:
        target = d.func if isinstance(d, ast.Call) else d
        name = target.attr if isinstance(target, ast.Attribute) else getattr(target, "id", "")
        if name == "dataclass":
            return True
    return False


def named_values(tree: ast.Module) -> list[tuple[str, ast.expr]]:
    """(label, value node) of every module-level constant and class attribute with a value."""
    out: list[tuple[str, ast.expr]] = []

    def take(stmt, prefix):
        if isinstance(stmt, ast.Assign) and len(stmt.targets) == 1 and isinstance(stmt.targets[0], ast.Name):
            name = stmt.targets[0].id
        elif isinstance(stmt, ast.AnnAssign) and stmt.value is not None and isinstance(stmt.target, ast.Name):
            name = stmt.target.id
        else:
            return
        if name.startswith("__"):
            return
        out.append((prefix + name, stmt.value))

    for stmt in tree.body:
        take(stmt, "")
        if isinstance(stmt, ast.ClassDef):
            kind = "dataclass " if _is_dataclass(stmt) else ""
            for s in stmt.body:
                take(s, f"{kind}{stmt.name}.")
    return out


def perturb(node: ast.expr) -> str | None:
    """Move the first numeric literal of ``node`` in place (else flip a bool, else change a
    string); the description of the change, or None if there is nothing to move."""
    consts = [n for n in ast.walk(node) if isinstance(n, ast.Constant)]
    for c in consts:
        v = c.value
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            continue
        new = v + 1 if isinstance(v, int) else (v * 1.5 if v != 0 else 1.0)
        c.value = new
        return f"{v!r} -> {new!r}"
    for c in consts:
        if isinstance(c.value, bool):
            c.value = not c.value
            return f"{not c.value!r} -> {c.value!r}"
    for c in consts:
        if isinstance(c.value, str):
            old = c.value
            c.value = old + "_mutated"
            return f"{old!r} -> {c.value!r}"
    return None


def run_tests(work: Path, tests: tuple[str, ...]) -> bool:
    """True when the module's tests pass."""
    r = subprocess.run([sys.executable, "-m", "pytest", *PYTEST_ARGS, *tests], cwd=work, env=clean_env(),
                       capture_output=True, check=False)
    return r.returncode == 0


def run_constants(work: Path, source: str, tests: tuple[str, ...], res: Result) -> None:
    path = work / source
    original = path.read_text()
    count = len(named_values(ast.parse(original)))
    for i in range(count):
        tree = ast.parse(original)
        label, node = named_values(tree)[i]
        change = perturb(node)
        if change is None:
            res.constants_skipped.append(label)
            continue
        path.write_text(ast.unparse(tree))
        try:
            killed = not run_tests(work, tests)
        finally:
            path.write_text(original)
        res.constants_total += 1
        res.constants_killed += killed
        if not killed:
            res.constants_survived.append(f"{label}: {change}")


# -- main ---------------------------------------------------------------------------------------------

def scratch_prefix(module: str) -> str:
    """The prefix of a module's scratch folder: one path component, also for 'sweep/cli'."""
    return f"mutation-{module.replace('/', '-')}-"


def run_module(module: str, jobs: int, do_mutmut: bool, do_constants: bool, keep: Path | None,
               mutants: tuple[str, ...] = (), log: Path | None = None) -> Result:
    source, tests, _ = MODULES[module]
    res = Result(module)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix=scratch_prefix(module)) as tmp:
        work = Path(tmp)
        scratch_copy(work)
        if not run_tests(work, tests):
            raise SystemExit(f"{module}: its tests fail before any mutation: {' '.join(tests)}")
        if do_constants:
            run_constants(work, source, tests, res)
        if do_mutmut:
            run_mutmut(work, module, source, tests, jobs, res, mutants, log)
        if keep is not None:
            shutil.copytree(work, keep / module, dirs_exist_ok=True)
    res.seconds = time.perf_counter() - t0
    return res


def report(results: list[Result]) -> None:
    print(f"\n{'module':14s} {'mutmut':>16s} {'constants':>11s} {'time':>7s}")
    for r in results:
        score = f"{r.score:.1f} % ({r.killed}/{r.total})" if r.total else "-"
        const = f"{r.constants_killed}/{r.constants_total}" if r.constants_total else "-"
        print(f"{r.module:14s} {score:>16s} {const:>11s} {r.seconds:6.0f}s")
    for r in results:
        for name in r.survived:
            print(f"\n{r.module}: survived {name}\n{r.diffs.get(name, '')}")
        for c in r.constants_survived:
            print(f"{r.module}: constant survived {c}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("modules", nargs="*", help=f"any of: {', '.join(MODULES)} (or a path under gsmpc/: sweep/spec)")
    ap.add_argument("--all", action="store_true", help="every core module, smallest first")
    ap.add_argument("--list", action="store_true", help="list the modules and their tests (the core first)")
    ap.add_argument("--jobs", type=int, default=1, help="mutmut worker processes (default 1: the machine is shared)")
    ap.add_argument("--constants-only", action="store_true")
    ap.add_argument("--no-constants", action="store_true")
    ap.add_argument("--out", type=Path, default=Path("mutation-results.json"))
    ap.add_argument("--keep", type=Path, help="keep each module's scratch copy (mutmut's mutants/) here")
    ap.add_argument("--mutants", action="append", default=[], metavar="PATTERN",
                    help="only the mutants matching this fnmatch pattern (repeatable), e.g. "
                         "'gsmpc.sweep.engine.x_run_sweep__mutmut_*'; the score counts them alone")
    a = ap.parse_args(argv)
    if a.list:
        for m, (src, tests, core) in MODULES.items():
            print(f"{m:18s} {'core' if core else '    '} {src:32s} {' '.join(tests)}")
        return 0
    mods = [m for m, (_, _, core) in MODULES.items() if core] if a.all else [lookup(m) or m for m in a.modules]
    bad = [m for m in mods if m not in MODULES]
    if bad or not mods:
        ap.error(f"unknown module(s) {bad}; valid: {', '.join(MODULES)}" if bad else "name a module or --all")
    print(f"machine: {describe()}")
    results = []
    for m in mods:
        print(f"{m}: running...", flush=True)
        log = a.out.with_name(f"{a.out.stem}-{m.replace('/', '-')}.log")  # beside the results, outliving the scratch
        print(f"{m}: mutmut's output goes to {log}", flush=True)
        results.append(run_module(m, a.jobs, not a.constants_only, not a.no_constants, a.keep, tuple(a.mutants),
                                  log.resolve()))
        report(results[-1:])
    report(results)
    doc = {r.module: {"score": r.score, "killed": r.killed, "total": r.total, "survived": r.diffs, "other": r.other,
                      "constants_killed": r.constants_killed, "constants_total": r.constants_total,
                      "constants_survived": r.constants_survived, "constants_skipped": r.constants_skipped,
                      "seconds": r.seconds} for r in results}
    a.out.write_text(json.dumps(doc, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
