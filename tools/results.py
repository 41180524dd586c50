"""The study's figures quoted in the docs, regenerated from the code.

    python -m tools.results            # run the study, rewrite every marked block
    python -m tools.results --check    # exit 1 if a marked block differs from what the code gives

Each block sits between ``<!-- results:NAME -->`` and ``<!-- /results:NAME -->`` in its file
(``BLOCKS``); the text between the markers is generated, the rest of the file is kept:

- ``README.md`` ``study``: the result sentence (cases passed, case A's settle times), from
  ``python -m gsmpc.sim --scenario all`` as the command runs it (every default);
- ``docs/estimation.md`` ``estimator-cost``: case A of the paper's pulse scenarios with each
  estimator in front of the GSMPC, the exact sensor (what a filter costs where the paper needs none).

The tables of docs/comparison.md and docs/tuning.md have their own generators (``tools/baselines.py``,
``tools/compare.py``, ``tools/tune.py``). The figures are printed at the CLI's rounding (settle
times to 0.01 s), which is also what ``tests/system/test_docs_results.py`` compares.
"""

from __future__ import annotations

import argparse
import re
import sys
import tempfile
from dataclasses import replace
from pathlib import Path
from typing import Callable

ROOT = Path(__file__).resolve().parents[1]

#: The paper's scenarios whose case A the docs quote, by target (x_d = 1, 20, 40 m).
PULSES = ("pulse_xd1", "pulse_xd20", "pulse_xd40")


def marker(name: str) -> tuple[str, str]:
    return f"<!-- results:{name} -->", f"<!-- /results:{name} -->"


def run_paper(estimator: str | None = None, scenarios=None) -> list:
    """The CaseResults of ``--scenario all`` (or of ``scenarios``) with every default but the logs
    (which do not change a figure), and ``estimator`` if given."""
    from gsmpc.study.runner import RunOptions, run_study
    from gsmpc.study.scenarios import SCENARIOS

    with tempfile.TemporaryDirectory() as out:
        opts = RunOptions(out=Path(out), sinks=("csv",), estimator=estimator)
        study = run_study(list(scenarios or SCENARIOS.values()), opts)
    return study.results


def settle_a(results, names=PULSES) -> list[float]:
    """Case A's settle time [s] of each scenario of ``names``, in order."""
    by = {(r.scenario, r.case): r for r in results}
    return [by[(n, "A")].metrics["settle_time"] for n in names]


def study_sentence(results) -> str:
    passed = sum(r.passed for r in results)
    verdict = (f"All {len(results)} cases pass" if passed == len(results)
               else f"{passed} of {len(results)} cases pass")
    t = " / ".join(f"{v:.2f}" for v in settle_a(results))
    return (f"{verdict} the study's criteria on MuJoCo (`python -m gsmpc.sim --scenario all`):\n"
            f"no fall, |u| ≤ 100 N, case A settled (|x − x_d| ≤ 2 % of max(1, x_d), |θ| ≤ 2°) at\n"
            f"**{t} s** for x_d = 1 / 20 / 40 m, every pulse recovered within 5 s, and in the Gaussian\n"
            f"cases RMS(x − x_d) ≤ 0.1 m and RMS θ ≤ 1° over the last 10 s. The paper's cases run on the\n"
            f"exact state, as the paper ran them: no estimator unless a scenario names one\n"
            f"([docs/scenarios.md](docs/scenarios.md)).")


def estimator_cost(_results) -> str:
    from gsmpc.study.scenarios import SCENARIOS

    a_only = [replace(SCENARIOS[n], cases=("A",)) for n in PULSES]
    rows = ["| estimator (exact sensor) | case A settle time, x_d = 1 / 20 / 40 m [s] | against none |",
            "|---|---|---|"]
    base = None
    for est in ("none", "kalman", "ekf"):
        t = settle_a(run_paper(est, a_only))
        base = base or t
        rel = " / ".join(f"{(v - b) / b * 100:+.0f} %" for v, b in zip(t, base))
        rows.append(f"| `{est}` | {' / '.join(f'{v:.2f}' for v in t)} | {rel if est != 'none' else '-'} |")
    return "\n".join(rows)


#: (file, block name, generator(results of --scenario all) -> the block's text)
BLOCKS: list[tuple[str, str, Callable[[list], str]]] = [
    ("README.md", "study", study_sentence),
    ("docs/estimation.md", "estimator-cost", estimator_cost),
]


def block(text: str, name: str) -> str | None:
    """The generated text of block ``name`` in ``text`` (None: no such block)."""
    a, b = marker(name)
    m = re.search(re.escape(a) + r"\n(.*?)\n" + re.escape(b), text, re.S)
    return m.group(1) if m else None


def replace_block(text: str, name: str, body: str) -> str:
    a, b = marker(name)
    if block(text, name) is None:
        raise ValueError(f"no {a} ... {b} block")
    return re.sub(re.escape(a) + r"\n.*?\n" + re.escape(b), lambda _: f"{a}\n{body}\n{b}", text, flags=re.S)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tools.results", description=__doc__.split("\n")[0])
    ap.add_argument("--check", action="store_true", help="change nothing; exit 1 if a block is out of date")
    args = ap.parse_args(argv)
    results = run_paper()
    stale = []
    for file, name, gen in BLOCKS:
        path = ROOT / file
        text = path.read_text(encoding="utf-8")
        body = gen(results)
        if block(text, name) != body:
            stale.append(f"{file} [{name}]")
            if not args.check:
                path.write_text(replace_block(text, name, body), encoding="utf-8")
        print(f"{file} [{name}]:\n{body}\n")
    if stale:
        print(("out of date: " if args.check else "rewritten: ") + ", ".join(stale))
    return 1 if (stale and args.check) else 0


if __name__ == "__main__":
    sys.exit(main())
