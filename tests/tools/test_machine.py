"""tools/ is one package with one description of the machine (tools.machine)."""

import ast
import importlib
import subprocess
import sys
from pathlib import Path

import pytest

import tools
from tools import machine as mach

TOOLS = Path(tools.__file__).resolve().parent
MODULES = sorted(p.stem for p in TOOLS.glob("*.py") if p.stem != "__init__") + ["bench"]


def test_describe_is_one_line_with_the_cores_the_versions_and_the_load():
    m = mach.machine()
    line = mach.describe(m)
    assert "\n" not in line
    assert f"{m['cores']} cores" in line and f"Python {m['python']}" in line and m["date"] in line
    assert f"numpy {m['versions']['numpy']}" in line and "load average " in line
    assert m["versions"]["gsmpc"] != mach.NOT_INSTALLED


def test_split_load_reads_both_stored_forms():
    line = mach.describe()
    head, load = mach.split_load(line)
    assert "load" not in head and head and load == line.split("; load average ")[1].split(";")[0]
    assert mach.split_load("x86_64, 2 CPUs, Python 3.11.7, load average 15.4 / 15.5 / 12.7") == \
        ("x86_64, 2 CPUs, Python 3.11.7", "15.4 / 15.5 / 12.7")
    assert mach.split_load("a machine") == ("a machine", "unknown")


@pytest.mark.parametrize("name", MODULES)
def test_every_tool_imports_as_a_module_of_the_package(name):
    mod = importlib.import_module(f"tools.{name}")
    assert Path(mod.__file__).resolve().is_relative_to(TOOLS)


def test_no_tool_patches_sys_path_or_describes_the_machine_itself():
    patched, own = [], []
    for f in sorted(TOOLS.rglob("*.py")):
        if f.name == "machine.py" and f.parent == TOOLS:
            continue
        tree = ast.parse(f.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute):
                target = ast.unparse(node.func)
                if target in ("sys.path.insert", "sys.path.append"):
                    patched.append(str(f.relative_to(TOOLS)))
                if target in ("os.getloadavg", "platform.processor", "platform.node"):
                    own.append((str(f.relative_to(TOOLS)), target))
            if isinstance(node, ast.FunctionDef) and node.name in ("machine", "cpu_model", "loadavg", "load"):
                own.append((str(f.relative_to(TOOLS)), node.name))
    assert patched == [] and own == []


def test_a_tool_runs_from_the_root_as_python_dash_m():
    run = subprocess.run([sys.executable, "-m", "tools.tracking_bench", "--help"], cwd=TOOLS.parent,
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0 and "usage:" in run.stdout
