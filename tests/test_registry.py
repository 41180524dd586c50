"""The one registry type behind the package's six name tables (gsmpc.registry)."""

import subprocess
import sys

import pytest

from gsmpc.registry import Entry, Registry, UnknownName


def _reg():
    return Registry("widget", {"b": Entry("collections:OrderedDict", "an ordered dict"),
                               "a": "json:dumps", "c": ("fractions:Fraction", "a fraction")})


def test_a_registry_is_a_read_only_mapping_in_the_order_given():
    reg = _reg()
    assert list(reg) == ["b", "a", "c"] and len(reg) == 3
    assert "a" in reg and "z" not in reg and reg.get("z") is None
    assert reg["b"] == Entry("collections:OrderedDict", "an ordered dict")
    assert reg["a"] == Entry("json:dumps", "") and reg["c"].help == "a fraction"
    assert (reg["c"].module, reg["c"].attr) == ("fractions", "Fraction")
    assert dict(reg.items())["a"].target == "json:dumps"
    with pytest.raises(TypeError):
        reg["d"] = Entry("json:loads")  # type: ignore[index]


def test_load_imports_the_target_and_keeps_it():
    import collections
    import json

    reg = _reg()
    assert reg.load("b") is collections.OrderedDict and reg.load("a") is json.dumps
    assert reg.load("a") is json.dumps and reg.load("b") is collections.OrderedDict  # kept: the same again
    assert reg.name_of("Fraction") == "c" and reg.name_of("Nothing") is None
    assert reg.check("c") == "c"


@pytest.mark.parametrize("call", [lambda r: r["z"], lambda r: r.load("z"), lambda r: r.check("z")])
def test_an_unknown_name_has_one_error_text(call):
    with pytest.raises(UnknownName) as err:
        call(_reg())
    assert str(err.value) == "unknown widget 'z'; valid widgets: b, a, c"
    assert isinstance(err.value, KeyError) and isinstance(err.value, ValueError)
    assert (err.value.what, err.value.name, err.value.valid) == ("widget", "z", ("b", "a", "c"))


def test_an_unhashable_name_is_unknown_too():
    with pytest.raises(UnknownName, match=r"^unknown widget \['z'\]; valid widgets: b, a, c$"):
        _reg()[["z"]]  # type: ignore[index]


@pytest.mark.parametrize("target", ["json", "json:", ":dumps", "a:b:c", ""])
def test_a_target_must_be_module_colon_attr(target):
    with pytest.raises(ValueError, match="must be 'module:attr'"):
        Entry(target)


def test_an_entry_of_another_type_is_refused():
    with pytest.raises(TypeError, match="widget 'x'"):
        Registry("widget", {"x": 3})


def test_loading_a_missing_module_fails_on_use_not_at_definition():
    reg = Registry("widget", {"ghost": "gsmpc_no_such_module:Thing"})
    assert "ghost" in reg
    with pytest.raises(ModuleNotFoundError):
        reg.load("ghost")


def _tables():
    from gsmpc.control.base import CONTROLLERS
    from gsmpc.control.estimator import ESTIMATORS
    from gsmpc.control.qp import QP_SOLVERS
    from gsmpc.logs.sinks import SINKS, SinkSpec
    from gsmpc.plant import PLANTS
    from gsmpc.study.disturbances import DISTURBANCES

    return {"controller": (CONTROLLERS, Entry), "plant": (PLANTS, Entry), "estimator": (ESTIMATORS, Entry),
            "sink": (SINKS, SinkSpec), "QP solver": (QP_SOLVERS, Entry), "disturbance": (DISTURBANCES, Entry)}


@pytest.mark.parametrize("what", ["controller", "plant", "estimator", "sink", "QP solver", "disturbance"])
def test_each_table_is_a_registry_with_the_one_error_text(what):
    reg, kind = _tables()[what]
    assert isinstance(reg, Registry) and reg.what == what and len(reg) > 1
    for name, entry in reg.items():
        assert isinstance(entry, kind) and entry.help and "\n" not in entry.help, name
    with pytest.raises(ValueError) as err:
        reg.load("no-such")
    assert str(err.value) == f"unknown {what} 'no-such'; valid {what}s: {', '.join(reg)}"


def test_the_wrappers_raise_the_registry_error():
    from gsmpc.control.base import ControllerConfig, controller_class
    from gsmpc.control.estimator import make_estimator
    from gsmpc.control.qp import make_qp_solver
    from gsmpc.logs.sinks import SinkContext, make_sink
    from gsmpc.plant import make_plant, plant_class

    calls = [lambda: controller_class("x"), lambda: ControllerConfig(kind="x"), lambda: make_estimator("x"),
             lambda: make_qp_solver("x", None, None, None, None, None), lambda: make_sink("x", SinkContext(".", "s")),
             lambda: make_plant("x"), lambda: plant_class("x")]
    for call in calls:
        with pytest.raises(UnknownName, match=r"^unknown .* 'x'; valid .*s: "):
            call()


def test_the_sink_capabilities_are_fields_of_the_entries():
    from gsmpc.logs.sinks import SINKS
    from gsmpc.study import runner

    assert runner.SINK_ROW_COST == {n: e.row_cost for n, e in SINKS.items() if e.row_cost}
    assert set(runner.SINK_ROW_COST) == {"csv", "mcap"}
    assert runner.BACKGROUND_SINKS == {"figure": ("gsmpc.logs.figure", "matplotlib.pyplot")}
    assert all(SINKS[n].scope == "scenario" for n in runner.BACKGROUND_SINKS)


def test_the_tables_import_nothing_heavy():
    """Defining the six tables (and the CLI's parser from them) imports no target module."""
    code = ("import sys, gsmpc.registry, gsmpc.plant, gsmpc.logs.sinks, gsmpc.study.disturbances, "
            "gsmpc.control.base, gsmpc.control.qp, gsmpc.control.estimator, gsmpc.cli\n"
            "heavy = ['casadi', 'mujoco', 'matplotlib', 'rerun', 'osqp', 'daqp', 'gsmpc.control.nmpc', "
            "'gsmpc.plant.mujoco', 'gsmpc.logs.rerun_sink', 'gsmpc.logs.figure', 'gsmpc.logs.mcap_sink']\n"
            "print([m for m in heavy if m in sys.modules])\n"
            "from gsmpc.plant import PLANTS\n"
            "PLANTS.load('ode')\n"
            "print('gsmpc.plant.ode' in sys.modules, 'mujoco' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split("\n")
    assert out[0] == "[]" and out[1] == "True False"


def test_import_gsmpc_imports_no_registry():
    out = subprocess.run([sys.executable, "-c", "import sys, gsmpc; print(sorted(m for m in sys.modules "
                          "if m.startswith('gsmpc')))"], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "['gsmpc']"
