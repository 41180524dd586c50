"""tools/mutation.py: its constants harness (which named values it finds and how it moves them) and
its map of modules to test files, derived from the layout of tests/ (docs/testing.md)."""

import ast
import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def tool():
    spec = importlib.util.spec_from_file_location("mutation_tool", ROOT / "tools" / "mutation.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # its dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


SOURCE = '''
import math
from dataclasses import dataclass
__all__ = ["A"]
A = 3
B: float = math.radians(2.0)
C = "text"
D = True
E = some_call()
@dataclass(frozen=True)
class K:
    x: float = 0.0
    y: int = -4
    z: float
class Plain:
    name = "osqp"
'''


def test_named_values_are_the_constants_and_defaults(tool):
    labels = [label for label, _ in tool.named_values(ast.parse(SOURCE))]
    assert labels == ["A", "B", "C", "D", "E", "dataclass K.x", "dataclass K.y", "Plain.name"]


@pytest.mark.parametrize("label, moved", [
    ("A", "A = 4"), ("B", "B: float = math.radians(3.0)"), ("C", "C = 'text_mutated'"), ("D", "D = False"),
    ("dataclass K.x", "x: float = 1.0"), ("dataclass K.y", "y: int = -5"),
])
def test_perturb_moves_the_first_literal(tool, label, moved):
    tree = ast.parse(SOURCE)
    node = dict(tool.named_values(tree))[label]
    assert tool.perturb(node) is not None
    assert moved in ast.unparse(tree)


def test_nothing_to_move_is_reported(tool):
    tree = ast.parse(SOURCE)
    assert tool.perturb(dict(tool.named_values(tree))["E"]) is None


#: The modules mutated by --all before the map was derived from the layout of tests/.
CORE_BEFORE = ("governor", "registry", "metrics", "params", "ode", "plant", "gsmpc", "dynamics", "mujoco", "linearize",
               "schedule", "base", "disturbances", "scenario_rules", "scenario_file", "scenarios", "mpc", "sensors",
               "mjcf", "qp", "lqr", "riccati", "fields", "estimator", "trajectory", "tracking", "nmpc")


def test_every_module_with_its_test_file_is_in_the_map(tool):
    sources = {source for source, _, _ in tool.MODULES.values()}
    for source in sorted((ROOT / "gsmpc").rglob("*.py")):
        if tool.own_test_file(source).is_file():
            assert source.relative_to(ROOT).as_posix() in sources, source


def test_every_listed_file_exists_and_the_own_file_comes_first(tool):
    for name, (source, tests, _) in tool.MODULES.items():
        assert (ROOT / source).is_file(), name
        assert all((ROOT / t).is_file() for t in tests), name
        assert ROOT / tests[0] == tool.own_test_file(ROOT / source), name
        assert len(set(tests)) == len(tests), name


def test_the_mirrored_paths(tool):
    tests = ROOT / "tests"
    assert tool.own_test_file(ROOT / "gsmpc" / "control" / "mpc.py") == tests / "control" / "test_mpc.py"
    assert tool.own_test_file(ROOT / "gsmpc" / "plant" / "__init__.py") == tests / "plant" / "test_plant.py"
    assert tool.own_test_file(ROOT / "gsmpc" / "cli.py") == tests / "test_cli.py"
    assert tool.qualified(ROOT / "gsmpc" / "plant" / "__init__.py") == "plant"
    assert tool.qualified(ROOT / "gsmpc" / "logs" / "files.py") == "logs/files"


def test_every_test_file_outside_system_and_tools_is_a_modules_own(tool):
    """The layout rule, both ways: a test file in a mirrored folder names a module that exists."""
    for path in sorted((ROOT / "tests").rglob("test_*.py")):
        rel = path.relative_to(ROOT / "tests")
        if rel.parts[0] in ("system", "tools"):
            continue
        folder, name = rel.parent, rel.stem.removeprefix("test_")
        module = ROOT / "gsmpc" / folder / f"{name}.py"
        package = ROOT / "gsmpc" / folder / "__init__.py"
        assert module.is_file() or (folder.name == name and package.is_file()), rel
    for path in sorted((ROOT / "tests" / "tools").glob("test_*.py")):
        assert (ROOT / "tools" / f"{path.stem.removeprefix('test_')}.py").is_file(), path


def test_the_also_table_names_modules_with_their_own_file(tool):
    by_name = {tool.qualified(ROOT / source): tests for source, tests, _ in tool.MODULES.values()}
    for name, files in tool.ALSO.items():
        assert name in by_name, name
        assert by_name[name][1:] == files, name


def test_all_runs_the_core_smallest_source_first(tool):
    core = [name for name, (_, _, is_core) in tool.MODULES.items() if is_core]
    assert set(CORE_BEFORE) <= set(core)
    assert "policy" in tool.MODULES and "policy" not in core  # NOT_CORE
    sizes = [(ROOT / tool.MODULES[name][0]).stat().st_size for name in core]
    assert sizes == sorted(sizes)
    assert list(tool.MODULES)[:len(core)] == core  # the core first in --list


def test_modules_that_share_a_file_name_are_named_by_their_path(tool, tmp_path):
    """gsmpc/cli.py and gsmpc/sweep/cli.py, both with their own test file: 'cli' and 'sweep/cli';
    a file name only one module has stays short. The same rule on the real layout."""
    for rel in ("gsmpc/cli.py", "gsmpc/sweep/cli.py", "gsmpc/sweep/spec.py", "gsmpc/logs/files.py",
                "tests/test_cli.py", "tests/sweep/test_cli.py", "tests/sweep/test_spec.py"):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text("x = 1\n")
    (tmp_path / "gsmpc/files.py").write_text("x = 1\n")  # no test file: no clash with logs/files
    modules = tool.derive_modules(tmp_path)
    assert sorted(modules) == ["cli", "spec", "sweep/cli"]
    assert modules["cli"] == ("gsmpc/cli.py", ("tests/test_cli.py",), False)
    assert modules["sweep/cli"] == ("gsmpc/sweep/cli.py", ("tests/sweep/test_cli.py",), True)
    assert modules["spec"][:2] == ("gsmpc/sweep/spec.py", ("tests/sweep/test_spec.py",))
    assert tool.lookup("sweep.cli", modules) == tool.lookup("sweep/cli", modules) == "sweep/cli"
    assert tool.lookup("sweep/spec", modules) == "spec" and tool.lookup("logs/files", modules) is None

    real = tool.MODULES
    assert real["cli"][0] == "gsmpc/cli.py" and real["sweep/cli"][0] == "gsmpc/sweep/cli.py"
    for name in ("spec", "dataset", "sweep/cli", "plots", "engine", "cluster"):
        source, tests, core = real[name]
        assert core and source.startswith("gsmpc/sweep/") and tests[0].startswith("tests/sweep/test_"), name
    assert tool.lookup("sweep/engine") == "engine" and tool.lookup("study/metrics") == "metrics"


def test_a_qualified_name_makes_one_scratch_folder(tool):
    assert tool.scratch_prefix("sweep/cli") == "mutation-sweep-cli-"
    assert "/" not in tool.scratch_prefix("study/metrics")


def test_list_names_every_module_once(tool, capsys):
    assert tool.main(["--list"]) == 0
    names = [ln.split()[0] for ln in capsys.readouterr().out.splitlines()]
    assert names == list(tool.MODULES) and len(set(names)) == len(names)
    assert "cli" in names and "sweep/cli" in names


def test_an_unknown_module_is_refused_with_the_valid_names(tool, capsys):
    with pytest.raises(SystemExit) as e:
        tool.main(["nope"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "unknown module(s) ['nope']" in err and "sweep/cli" in err


def test_the_sweeps_mutants_run_from_a_fork_server(tool, tmp_path):
    """A sweep module's tests start Dask clusters: its mutants are forked from mutmut's fork
    server; every other module keeps mutmut's default. The rest of [tool.mutmut] is kept."""
    text = (ROOT / "pyproject.toml").read_text()
    for source, want in [("gsmpc/sweep/cli.py", 'process_isolation = "forkserver"'), ("gsmpc/control/mpc.py", None)]:
        p = tmp_path / "pyproject.toml"
        p.write_text(text)
        tool.set_mutmut_scope(p, source, ("tests/x/test_a.py",))
        table = p.read_text().partition("[tool.mutmut]")[2].split("\n[")[0]
        assert f'only_mutate = ["{source}"]' in table and 'pytest_add_cli_args_test_selection = ["tests/x/test_a.py"]' in table
        assert ('process_isolation' in table) == (want is not None) and (want is None or want in table)
        assert 'source_paths = ["gsmpc"]' in table and "[tool.pytest.ini_options]" in p.read_text()
        tool.set_mutmut_scope(p, source, ("tests/x/test_a.py",))  # again: one of each key
        table = p.read_text().partition("[tool.mutmut]")[2].split("\n[")[0]
        assert table.count("only_mutate") == 1 and table.count("process_isolation") == (want is not None)
    assert tool.isolation("gsmpc/sweep/engine.py") == "forkserver" and tool.isolation("gsmpc/settings.py") is None


def test_a_selection_of_mutants_is_scored_on_the_names_it_matches(tool):
    statuses = {"m.x_run__mutmut_1": "killed", "m.x_run__mutmut_2": "survived", "m.x_run__mutmut_3": "timeout",
                "m.x_other__mutmut_1": "not checked", "m.x__run_locked__mutmut_1": "killed"}
    assert tool.selected(statuses, ("m.x_run__*",)) == {k: statuses[k] for k in list(statuses)[:3]}
    assert set(tool.selected(statuses, ("m.x_run__*", "m.x__run_locked__*"))) == set(statuses) - {"m.x_other__mutmut_1"}
    assert tool.selected(statuses, ()) == {}
