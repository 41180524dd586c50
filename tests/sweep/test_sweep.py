"""The sweep package (gsmpc/sweep/__init__.py): its public names, each its module's own object,
imported on first use (``import gsmpc.sweep`` alone imports none of its modules) and kept."""

import importlib
import subprocess
import sys

import pytest

pytest.importorskip("pyarrow", reason="the sweep extra is not installed: pip install '.[sweep]'")

import gsmpc.sweep as sweep  # noqa: E402

WHERE = {"SweepSpec": "spec", "Axis": "spec", "load_sweep": "spec", "parse_sweep": "spec", "SweepFileError": "spec",
         "shipped_sweeps": "spec", "run_sweep": "engine", "SweepResult": "engine", "read_table": "dataset",
         "plot_results": "plots"}


def test_the_names_and_where_they_come_from():
    assert sweep.__all__ == sorted(WHERE)
    for name, module in WHERE.items():
        want = getattr(importlib.import_module(f"gsmpc.sweep.{module}"), name)
        assert getattr(sweep, name) is want, name
        assert vars(sweep)[name] is want, name  # kept: the next use does not ask again


def test_an_unknown_name_is_an_attribute_error():
    with pytest.raises(AttributeError) as e:
        sweep.no_such_name  # noqa: B018
    assert str(e.value) == "module 'gsmpc.sweep' has no attribute 'no_such_name'"
    assert e.value.__cause__ is None and e.value.__suppress_context__  # not the KeyError behind it
    assert not hasattr(sweep, "engine_") and getattr(sweep, "nope", 7) == 7


def test_nothing_is_imported_before_its_first_use():
    code = ("import sys, gsmpc.sweep as s\n"
            "before = sorted(m for m in sys.modules if m.startswith('gsmpc.sweep.'))\n"
            "s.read_table\n"
            "after = sorted(m for m in sys.modules if m.startswith('gsmpc.sweep.'))\n"
            "print(before, 'read_table' in vars(s), 'load_sweep' in vars(s), after)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out[0] == "[]" and out[1:3] == ["True", "False"], out
    assert "'gsmpc.sweep.dataset'" in " ".join(out[3:]) and "'gsmpc.sweep.engine'" not in " ".join(out[3:])
