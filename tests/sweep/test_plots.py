"""The figures of a sweep's dataset (sweep/plots.py)."""

import math

import pytest

pytest.importorskip("pyarrow", reason="the sweep extra is not installed: pip install '.[sweep]'")
pytest.importorskip("matplotlib")

from gsmpc.sweep import dataset, plots  # noqa: E402
from gsmpc.sweep.plots import Results  # noqa: E402


def test_y_alone_puts_the_first_other_axis_on_x(tmp_path):
    """--y initial.theta on a sweep whose first axis is initial.theta: x is the other axis (it was
    the first axis, and the heatmap refused "--x and --y are both 'initial.theta'" though no --x
    was given)."""
    root = dataset.dataset_path(tmp_path, "r")
    rows = [{"initial.theta": a, "initial.theta_dot": b, **{k: (False if t == "bool" else "none" if t == "string"
                                                               else math.nan) for k, (t, _, _) in dataset.METRICS.items()}}
            for a in (0.0, 0.1) for b in (0.0, 1.0)]
    dataset.write_part(root, "gsmpc", rows, {"initial.theta": "float64", "initial.theta_dot": "float64"})
    res = Results(root)
    assert plots._check_axes(res, None, "initial.theta") == ("initial.theta_dot", "initial.theta")
    assert plots._check_axes(res, None, "initial.theta_dot") == ("initial.theta", "initial.theta_dot")
    assert plots.plot_results(root, y="initial.theta") == [tmp_path / "r-heatmap.png"]
