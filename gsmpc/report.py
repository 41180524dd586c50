"""The report page: ``DIR/index.html``, one static page of every run in an output folder.

``python -m gsmpc.report [DIR]`` (default ``runs/``) writes it, and every study run writes it at
its end (``gsmpc.study.runner.run_study``). For each scenario folder ``DIR/NAME/`` (one with a
``metrics.json``): its figure ``NAME.png``, the cases' figures with pass/fail and the failed
criteria, each case's events (read from its MCAP's ``/log``), links to the CSV, MCAP, ``.rrd``
and MP4 files, and the video inline when there is one. For each sweep dataset
``DIR/sweeps/NAME.parquet``: its PNGs from ``python -m gsmpc.sweep plot`` (``NAME-heatmap.png``,
``NAME-roa.png``, ``NAME-cdf.png``) and its spec (``_sweep.json``). Static HTML, no script,
relative links only: it opens from disk, and the folder can be moved or archived whole. Written
atomically (``gsmpc.files.atomic_write``), as every other output.
"""

from __future__ import annotations

import argparse
import html
import json
import math
import sys
from pathlib import Path
from typing import Any, Sequence
from urllib.parse import quote

from .logs.files import WriteError, atomic_write

__all__ = ["write_report", "report_html", "main", "REPORT_NAME", "SWEEP_PLOTS"]

REPORT_NAME = "index.html"
#: The PNGs ``python -m gsmpc.sweep plot`` writes beside a sweep dataset: suffix -> title.
SWEEP_PLOTS = {"heatmap": "heatmap", "roa": "region of attraction", "cdf": "distributions (CDF)"}
SWEEP_META = "_sweep.json"

#: The metrics table: (metrics.json key, heading, unit, scale, digits).
COLUMNS = (
    ("settle_time", "settle", "s", 1.0, 2),
    ("overshoot", "overshoot", "m", 1.0, 3),
    ("peak_theta", "peak |θ|", "deg", 180 / math.pi, 1),
    ("peak_u", "peak |u|", "N", 1.0, 1),
    ("iae_x", "IAE x", "m·s", 1.0, 2),
    ("iae_theta", "IAE θ", "rad·s", 1.0, 3),
    ("final_x_err", "final |x − x_d|", "m", 1.0, 4),
    ("final_theta", "final |θ|", "deg", 180 / math.pi, 3),
    ("switches", "switches", "", 1.0, 0),
    ("wall_time", "wall", "s", 1.0, 2),
)

CSS = """
body { font: 14px/1.45 system-ui, sans-serif; margin: 1.5em auto; max-width: 1200px; padding: 0 1em; color: #222; }
h1 { font-size: 1.5em; } h2 { margin-top: 2em; border-bottom: 1px solid #ccc; } h3 { margin-bottom: .3em; }
table { border-collapse: collapse; margin: .5em 0; } td, th { border: 1px solid #ddd; padding: 2px 8px; text-align: right; }
th { background: #f3f3f3; } td.l, th.l { text-align: left; }
.pass { color: #176f2c; font-weight: bold; } .fail { color: #b00020; font-weight: bold; }
img.fig { max-width: 100%; border: 1px solid #eee; } .run > .figure img { width: 640px; }
table { font-size: 13px; } td.why { max-width: 30em; font-size: 92%; } video { max-width: 480px; margin: .3em 1em .3em 0; }
.files a { margin-right: .8em; } .muted { color: #777; } pre { background: #f7f7f7; padding: .6em; overflow-x: auto; }
nav a { margin-right: 1em; } ul.events { margin: .2em 0 .8em; max-height: 14em; overflow-y: auto; }
"""


def _e(v: Any) -> str:
    return html.escape(str(v), quote=True)


def _href(path: Path, root: Path) -> str:
    return quote(path.relative_to(root).as_posix())


def _num(v, scale: float, digits: int) -> str:
    if v is None:
        return "–"
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return _e(v)
    return f"{v * scale:.{digits}f}"


def read_events(mcap: Path) -> list[tuple[float, str]]:
    """(simulation time [s], text) of a case's events: its MCAP's /log messages (their times
    less the run's start, the ``case`` metadata's ``start_time_ns``). [] when unreadable."""
    try:
        from mcap.reader import make_reader
        from mcap_protobuf.decoder import DecoderFactory

        with open(mcap, "rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            start = 0
            for m in reader.iter_metadata():
                if m.name == "case":
                    start = int(m.metadata.get("start_time_ns", 0))
            return [((msg.log_time - start) / 1e9, str(proto.message))
                    for _, _, msg, proto in reader.iter_decoded_messages(topics=["/log"])]
    except Exception:  # a foreign or damaged file: the page goes on without its events
        return []


def _scenario_section(folder: Path, root: Path) -> str:
    name = folder.name
    try:
        doc = json.loads((folder / "metrics.json").read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        return f'<h2 id="{_e(name)}">{_e(name)}</h2><p class="fail">metrics.json cannot be read: {_e(e)}</p>'
    cases: dict = doc.get("cases", {})
    n_pass = sum(bool(c.get("passed")) for c in cases.values())
    ctrl = doc.get("controller", {})
    kind = ctrl.get("kind", "?") if isinstance(ctrl, dict) else ctrl
    out = [f'<h2 id="{_e(name)}">{_e(name)}</h2>',
           f'<p>{_e(doc.get("description", ""))}<br><span class="muted">controller {_e(kind)}'
           + (f' ({_e(ctrl["settings"]["policy"])})' if isinstance(ctrl, dict)
              and isinstance(ctrl.get("settings"), dict) and ctrl["settings"].get("policy") else "")
           + f', plant {_e(doc.get("plant", "?"))}, seed {_e(doc.get("seed", "?"))}, '
           f'{_num(doc.get("duration"), 1, 2)} s per case{", interrupted" if doc.get("interrupted") else ""}'
           f' — {n_pass}/{len(cases)} cases pass</span></p>']
    files = [folder / f"{name}.rrd", folder / "metrics.json", folder / f"{name}.png"]
    links = [f'<a href="{_href(p, root)}">{_e(p.name)}</a>' for p in files if p.is_file()]
    out.append(f'<p class="files">{" ".join(links)}</p>')
    fig = folder / f"{name}.png"
    out.append('<div class="run">')
    if fig.is_file():
        out.append(f'<div class="figure"><a href="{_href(fig, root)}"><img class="fig" src="{_href(fig, root)}" '
                   f'alt="{_e(name)}: x, ẋ, θ, θ̇ and u against time"></a></div>')
    out.append('<div class="facts">')
    head = "".join(f"<th>{_e(h)}{f' [{_e(u)}]' if u else ''}</th>" for _, h, u, _, _ in COLUMNS)
    rows = []
    for case, c in cases.items():
        verdict = ('<span class="pass">pass</span>' if c.get("passed") else
                   '<span class="fail">FAIL</span>')
        why = "; ".join(c.get("failures") or [])
        cells = "".join(f"<td>{_num(c.get(k), s, d)}</td>" for k, _, _, s, d in COLUMNS)
        case_files = [folder / f"{case}{ext}" for ext in (".csv", ".mcap", ".mp4")]
        flinks = " ".join(f'<a href="{_href(p, root)}">{_e(p.name)}</a>' for p in case_files if p.is_file())
        rows.append(f'<tr><td class="l">{_e(case)}</td><td class="l">{verdict}</td>{cells}'
                    f'<td class="l why">{_e(why)}</td><td class="l files">{flinks}</td></tr>')
    out.append(f'<table><tr><th class="l">case</th><th class="l">result</th>{head}'
               f'<th class="l">failed criteria</th><th class="l">files</th></tr>{"".join(rows)}</table>')
    videos = [folder / f"{case}.mp4" for case in cases if (folder / f"{case}.mp4").is_file()]
    if videos:
        out.append("<div>" + "".join(
            f'<figure style="display:inline-block;margin:0"><video controls muted preload="metadata" '
            f'src="{_href(v, root)}"></video><figcaption>case {_e(v.stem)}</figcaption></figure>'
            for v in videos) + "</div>")
    for case in cases:
        mcap = folder / f"{case}.mcap"
        if not mcap.is_file():
            continue
        events = read_events(mcap)
        items = "".join(f"<li>{t:.2f} s: {_e(text)}</li>" for t, text in events) or "<li class='muted'>none</li>"
        out.append(f"<h3>case {_e(case)}: events</h3><ul class='events'>{items}</ul>")
    if not any((folder / f"{c}.mcap").is_file() for c in cases):
        out.append('<p class="muted">events: in the MCAP logs, which this run did not write (--no-mcap)</p>')
    out.append("</div></div>")
    return "\n".join(out)


def _sweep_section(dataset: Path, root: Path) -> str:
    name = dataset.name.removesuffix(".parquet")
    out = [f'<h2 id="sweep-{_e(name)}">sweep {_e(name)}</h2>']
    meta = dataset / SWEEP_META
    spec: dict = {}
    if meta.is_file():
        try:
            spec = json.loads(meta.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            spec = {}
        out.append(f'<p class="files"><a href="{_href(meta, root)}">{_e(dataset.name)}/{SWEEP_META}</a></p>')
    plots = [(dataset.parent / f"{name}-{suffix}.png", title) for suffix, title in SWEEP_PLOTS.items()]
    plots = [(p, t) for p, t in plots if p.is_file()]
    for p, title in plots:
        out.append(f'<h3>{_e(title)}</h3><img class="fig" src="{_href(p, root)}" alt="{_e(name)}: {_e(title)}">')
    if not plots:
        out.append(f'<p class="muted">no plots yet: <code>python -m gsmpc.sweep plot {_e(dataset.as_posix())}</code></p>')
    if spec:
        out.append(f"<h3>spec</h3><pre>{_e(json.dumps(spec, indent=2))}</pre>")
    return "\n".join(out)


def report_html(root: Path) -> str:
    """The page for output folder ``root`` (nothing written)."""
    root = Path(root)
    scenarios = sorted(d for d in root.iterdir() if d.is_dir() and not d.name.startswith(".")
                       and (d / "metrics.json").is_file()) if root.is_dir() else []
    sweeps_dir = root / "sweeps"
    sweeps = sorted(d for d in sweeps_dir.iterdir() if d.is_dir() and d.name.endswith(".parquet")) \
        if sweeps_dir.is_dir() else []
    nav = " ".join([f'<a href="#{_e(d.name)}">{_e(d.name)}</a>' for d in scenarios]
                   + [f'<a href="#sweep-{_e(d.name.removesuffix(".parquet"))}">sweep {_e(d.name.removesuffix(".parquet"))}</a>'
                      for d in sweeps])
    body = [_scenario_section(d, root) for d in scenarios] + [_sweep_section(d, root) for d in sweeps]
    if not body:
        body = ['<p class="muted">No runs here yet: <code>python -m gsmpc.sim --scenario all</code></p>']
    return ("<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
            "<meta name='viewport' content='width=device-width, initial-scale=1'>"
            "<link rel='icon' href='data:,'><title>gsmpc runs</title>"
            f"<style>{CSS}</style></head><body>\n<h1>gsmpc runs</h1>\n<nav>{nav}</nav>\n"
            + "\n".join(body) + "\n</body></html>\n")


def write_report(root: Path) -> Path:
    """Write ``root/index.html`` (atomically) and return its path; WriteError if it cannot."""
    root = Path(root)
    text = report_html(root)
    with atomic_write(root / REPORT_NAME, "w", encoding="utf-8") as fh:
        fh.write(text)
    return root / REPORT_NAME


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m gsmpc.report",
                                 description="Write DIR/index.html: every scenario's figure, metrics, events "
                                             "and files, and every sweep's plots, as one static page.")
    ap.add_argument("dir", nargs="?", type=Path, default=Path("runs"), help="output folder (default: runs/)")
    a = ap.parse_args(argv)
    if not a.dir.is_dir():
        ap.error(f"{a.dir}: no such folder")
    try:
        path = write_report(a.dir)
    except WriteError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
