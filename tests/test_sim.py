"""Short closed-loop runs of each family through the CLI, and the output contract."""

import csv
import json
import math

import numpy as np
import pytest

from gsmpc.control.estimator import ESTIMATE_FIELDS
from gsmpc.control.gsmpc import SCHEDULE_FIELDS
from gsmpc.logs.records import csv_columns, record_fields
from gsmpc.study.scenarios import get_scenario
from gsmpc.cli import main

CONTRACT = ["t", "x", "x_dot", "theta", "theta_dot", "u", "f_m", "f_M", "x_ref", "controller"]


def run_cli(tmp_path, *args):
    return main(["--out", str(tmp_path), "--no-mcap", "--no-rerun", "--quiet", *args])


@pytest.mark.parametrize("name, duration", [("pulse_xd1", 10.0), ("gauss_xd1", 4.0)])
def test_short_run_of_each_family(tmp_path, name, duration, capsys):
    assert run_cli(tmp_path, "--scenario", name, "--case", "D", "--duration", str(duration)) == 0
    out = capsys.readouterr().out
    assert "settle [s]" in out and "switches" in out  # the summary table
    d = tmp_path / name
    with open(d / "D.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0].keys())[: len(CONTRACT)] == CONTRACT
    # the paper's scenario, exact sensor: no estimator by default, the diagnostics end the row
    assert tuple(rows[0].keys()) == csv_columns(record_fields(SCHEDULE_FIELDS, ()))
    assert not {f.name for f in ESTIMATE_FIELDS} & set(rows[0])
    Ts = float(rows[1]["t"]) - float(rows[0]["t"])
    assert len(rows) == round(duration / Ts)
    t = np.array([float(r["t"]) for r in rows])
    u = np.array([float(r["u"]) for r in rows])
    ctrl = np.array([int(r["controller"]) for r in rows])
    assert np.all(np.abs(u) <= 100.0) and set(ctrl) <= set(range(7)) and len(set(ctrl)) > 1
    assert all(float(r["x_ref"]) == 1.0 for r in rows)
    # the disturbance columns are the scenario's disturbances at the control instants
    f_m, f_M = get_scenario(name).disturbances("D")
    np.testing.assert_allclose([float(r["f_m"]) for r in rows], f_m(t), atol=1e-12)
    np.testing.assert_allclose([float(r["f_M"]) for r in rows], f_M(t), atol=1e-12)
    m = json.loads((d / "metrics.json").read_text())
    assert m["scenario"] == name and set(m["cases"]) == {"D"}
    assert m["cases"]["D"]["peak_u"] == pytest.approx(np.abs(u).max())
    assert (d / f"{name}.png").stat().st_size > 10_000
    assert not list(d.glob("*.part"))


def test_single_controller_and_ode_plant(tmp_path):
    assert run_cli(tmp_path, "--scenario", "pulse_xd1", "--case", "A", "--duration", "3",
                   "--controller", "single", "--plant", "ode") == 0
    with open(tmp_path / "pulse_xd1" / "A.csv", newline="") as fh:
        assert {int(r["controller"]) for r in csv.DictReader(fh)} == {0}
    m = json.loads((tmp_path / "pulse_xd1" / "metrics.json").read_text())
    assert m["plant"] == "ode" and m["controller"]["kind"] == "single"


def test_the_figure_has_the_four_cases(tmp_path):
    assert run_cli(tmp_path, "--scenario", "gauss_xd1", "--duration", "2") == 0
    for c in "ABCD":
        assert (tmp_path / "gauss_xd1" / f"{c}.csv").is_file()
    m = json.loads((tmp_path / "gauss_xd1" / "metrics.json").read_text())
    assert set(m["cases"]) == set("ABCD")
    assert all(math.isfinite(m["cases"][c]["peak_theta"]) for c in "ABCD")


def test_daqp_backend_from_the_cli(tmp_path):
    pytest.importorskip("daqp")
    assert run_cli(tmp_path, "--scenario", "pulse_xd1", "--case", "A", "--duration", "3", "--qp-solver", "daqp") == 0
    m = json.loads((tmp_path / "pulse_xd1" / "metrics.json").read_text())
    assert m["controller"]["mpc"]["solver"] == "daqp" and m["cases"]["A"]["fallbacks"] == 0
