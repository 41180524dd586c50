"""Rerun log writer: one recording per scenario, the cases side by side.

Entity paths (timeline ``sim_time``, a duration in seconds of simulation time):

* ``cases/<case>/<field>``: ``rr.Scalars`` for every numeric, integer or boolean field of
  the run's fields (``CaseInfo.logged_fields``: x, theta, u, controller, f_m, ...; booleans as 0/1), each with a static
  ``rr.SeriesLines`` naming the series after the case and colouring it by case.
* ``video/<case>`` (with ``--video``): the case's MP4 as ``rr.AssetVideo`` with a
  ``VideoFrameReference`` per frame on sim_time; the blueprint then has a "video" tab beside
  the "3D" one.
* ``cases/<case>/events``: ``rr.TextLog`` at each event() (controller switch, disturbance start or
  end) and at the end of the case (its metrics, or that it was interrupted).
* ``world/<case>``: one 3D scene per case, case k (A, B, C, D) shifted by k * 1 m along y; the
  blueprint gives each case its own 3D view, whose camera frames the cart and the whole pole and
  follows the cart (the view's origin is the cart, ``gsmpc.logs.rerun_blueprint.case_view``).
  Static: ``world/<case>/rail`` (box), ``world/<case>/target`` (a vertical line at x_d),
  ``world/<case>/cart`` (box), ``world/<case>/cart/pole``
  (line from the pivot to the tip) and ``.../pole/bob`` (the point mass). Animated through ``send_columns``: the ``Transform3D`` translation (x, 0, 0) of the cart,
  the rotation of the pole about (0, -1, 0) by theta (as a quaternion), and the force arrow
  ``world/<case>/cart/force`` (``Arrows3D``, 1 m per 100 N).

The rows of a case are buffered and sent at end_case as columns (one ``send_columns`` per entity);
``record_columns`` takes a finished case's columns whole (the replay of a finished case, which is
how the .rrd file is written). A blueprint (a 3D view per case, time series of x, theta, u and controller with the cases overlaid, the
event log; timeline sim_time; ``gsmpc.logs.rerun_blueprint``) is sent with the recording.

The file is written as ``<path>.part`` and renamed to ``<path>`` by close(); a run killed hard
leaves only the ``.part``. With ``connect_url`` the same data is streamed to a running viewer as
well: rows in batches of ``live_every`` as they come. If nothing listens at the URL, one warning
goes to stderr and the run carries on with the file only; the live stream never delays the file.
"""

from __future__ import annotations

import os
import socket
import sys
import threading
import uuid
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from .files import WriteError, commit, discard, temp_path
from .records import CaseInfo, RecorderSink
from .rerun_blueprint import (CAMERA_DISTANCE, CAMERA_HEIGHT, CAMERA_TARGET_HEIGHT,  # noqa: F401
                              PLOTTED_FIELDS, TIMELINE, blueprint, case_view, series_path)
from .rerun_url import DEFAULT_CONNECT_URL, RerunURLError, parse_rerun_url  # noqa: F401
from .scene import ARROW_OFFSET, CASE_COLORS, COLORS, FORCE_SCALE, GEOMETRY

__all__ = ["RerunRecorder", "RerunFileSink", "RerunLiveSink", "probe_viewer", "verify_rrd", "replay",
           "DEFAULT_CONNECT_URL", "TIMELINE", "CASE_SPACING", "series_path", "PLOTTED_FIELDS",
           "CAMERA_DISTANCE", "CAMERA_HEIGHT", "CAMERA_TARGET_HEIGHT"]

#: Distance between the cases' scenes along y [m].
CASE_SPACING = 1.0


_CASE_COLORS = CASE_COLORS
_DEFAULT_CASES = ("A", "B", "C", "D")


def _series_fields(info: CaseInfo):
    """The fields drawn as time series: every logged numeric, integer or boolean one but t."""
    return tuple(f for f in info.logged_fields if f.name != "t" and f.kind in ("number", "integer", "boolean"))


def _rgb(name: str) -> tuple[int, int, int]:
    return tuple(int(round(255 * c)) for c in COLORS[name])

_STEP_FIELDS = {"controller", "fallback", "qp_iter"}
_LEVELS = {"debug": rr.TextLogLevel.DEBUG, "info": rr.TextLogLevel.INFO,
           "warn": rr.TextLogLevel.WARN, "warning": rr.TextLogLevel.WARN,
           "error": rr.TextLogLevel.ERROR, "fatal": rr.TextLogLevel.CRITICAL,
           "critical": rr.TextLogLevel.CRITICAL}


def _warn(text: str) -> None:
    print(f"gsmpc: warning: {text}", file=sys.stderr, flush=True)


def _normalize_url(url: str) -> str:
    """A bare port as the local viewer's URL (as `rerun --connect <port>` accepts); else as given."""
    try:
        return parse_rerun_url(url).url
    except RerunURLError:
        return url.strip()  # _probe says why


def probe_viewer(url: str, timeout: float = 0.5) -> str | None:
    """None if a viewer may listen at ``url`` (something accepts TCP there), else the reason."""
    return _probe(_normalize_url(url), timeout)


def _probe(url: str, timeout: float) -> str | None:
    """None if something accepts TCP connections at the URL's host and port, else the reason."""
    try:
        _, host, port = parse_rerun_url(url)
    except RerunURLError as exc:
        return f"invalid URL: {exc}"
    try:
        with socket.create_connection((host, port), timeout=timeout):
            return None
    except OSError as exc:
        return f"nothing accepts connections at {host}:{port} ({exc.strerror or exc})"


class _Case:
    def __init__(self, info: CaseInfo, index: int) -> None:
        self.info = info
        self.name = info.case
        # the y offset of its scene: by letter for A-D, so that cases logged by separate
        # processes still stand side by side
        self.index = _DEFAULT_CASES.index(self.name) if self.name in _DEFAULT_CASES else index
        self.color = _CASE_COLORS[index % len(_CASE_COLORS)]
        self.series = _series_fields(info)
        self.cols: dict[str, list[Any]] = {"t": [], **{f.name: [] for f in self.series}}
        self.arrays: dict[str, np.ndarray] | None = None  # the columns given whole (record_columns)
        self.live_sent = 0  # rows already streamed live

    @property
    def rows(self) -> int:
        return len(self.cols["t"]) if self.arrays is None else len(self.arrays["t"])

    def column(self, name: str, start: int) -> np.ndarray:
        """Rows ``start:`` of a column, as float64."""
        if self.arrays is not None:
            return np.asarray(self.arrays[name][start:], dtype=np.float64)
        return np.asarray(self.cols[name][start:], dtype=np.float64)


class RerunRecorder:
    """Writes one Rerun recording per scenario to ``path`` (see the module docstring).

    Implements the recorder interface (begin_case, record, event, end_case, close). ``connect_url`` (e.g. ``DEFAULT_CONNECT_URL``, or just
    a port) also streams to a running viewer. ``close()`` is idempotent and finishes the file,
    including a case still in progress.
    """

    def __init__(self, path: Path | None, scenario: str, connect_url: str | None = None, *,
                 recording_id: str | None = None, live_every: int = 50, probe_timeout: float = 0.5,
                 close_timeout: float = 3.0) -> None:
        # path None: live only (a worker process streaming its case while the parent writes the
        # file). Recorders given the same recording_id add to one recording in the viewer.
        self.path = None if path is None else Path(path)
        self.part_path = None if path is None else temp_path(self.path)
        self.scenario = scenario
        self.recording_id = recording_id or str(uuid.uuid4())
        self.live = False  # True while streaming to a viewer
        self._live_every = max(1, int(live_every))
        self._close_timeout = float(close_timeout)
        self._cases: list[_Case] = []
        self._case: _Case | None = None
        self._closed = False
        self._blueprint_cases: tuple[str, ...] = _DEFAULT_CASES
        self._video_cases: tuple[str, ...] = ()

        self._file: rr.RecordingStream | None = None
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            # In memory, written by us: a failing write is then our error to report, not a
            # Rust writer thread's (whose death made the stream's destructor block the exit).
            self._file = self._new_stream()
            self._binary = self._file.binary_stream()
        self._live: rr.RecordingStream | None = None
        if connect_url:
            self._connect(_normalize_url(connect_url), probe_timeout)
        self._setup()

    # -- streams -------------------------------------------------------------------------------

    def _new_stream(self) -> rr.RecordingStream:
        s = rr.RecordingStream(application_id="gsmpc", recording_id=self.recording_id)
        # Only sim_time: the wall-clock timelines log_time / log_tick would only clutter.
        s.set_log_time_enabled(False)
        s.set_log_tick_enabled(False)
        return s

    def _connect(self, url: str, probe_timeout: float) -> None:
        reason = _probe(url, probe_timeout)
        if reason is None:
            try:
                live = self._new_stream()
                live.set_sinks(rr.GrpcSink(url))
            except Exception as exc:
                reason = str(exc)
            else:
                self._live = live
                self.live = True
                return
        _warn(f"not streaming to a Rerun viewer at {url}: {reason}. "
              f"Writing {self.path} only (start a viewer with `rerun` first to watch live).")

    def _streams(self) -> list[rr.RecordingStream]:
        return [s for s in (self._file, self._live) if s is not None]

    # -- static content ------------------------------------------------------------------------

    def _setup(self) -> None:
        for s in self._streams():
            s.send_recording_name(self.scenario)
            s.send_property("scenario", rr.AnyValues(name=self.scenario))
        self._send_blueprint()

    def blueprint(self) -> rrb.Blueprint:
        """The layout sent with the recording (``rerun_blueprint.blueprint``)."""
        return blueprint(self._blueprint_cases, self._video_cases)

    case_view = staticmethod(case_view)

    def _send_blueprint(self) -> None:
        bp = self.blueprint()
        for s in self._streams():
            s.send_blueprint(bp, make_active=True, make_default=True)

    def _log_case_statics(self, case: _Case) -> None:
        info, c, color = case.info, case.name, case.color
        l = float(info.pole_half_length)
        x_d = float(info.x_d)
        y = case.index * CASE_SPACING
        statics: list[tuple[str, Any]] = [
            (f"world/{c}", rr.Transform3D(translation=[0.0, y, 0.0])),
            (f"world/{c}/rail", rr.Boxes3D(centers=[GEOMETRY.rail_center], half_sizes=[GEOMETRY.rail_half_size],
                                           colors=[_rgb("rail")],
                                           fill_mode=rr.components.FillMode.Solid)),
            (f"world/{c}/target", rr.LineStrips3D([[[x_d, 0.0, -0.1], [x_d, 0.0, 2 * l + 0.3]]],
                                                  radii=0.015, colors=[_rgb("target")],
                                                  labels=[f"{c}: x_d = {x_d:g} m"])),
            (f"world/{c}/cart", rr.Boxes3D(half_sizes=[GEOMETRY.cart_half_size], colors=[color],
                                           labels=[c], fill_mode=rr.components.FillMode.Solid)),
            (f"world/{c}/cart/pole", rr.LineStrips3D([[[0.0, 0.0, 0.0], [0.0, 0.0, 2 * l]]],
                                                     radii=GEOMETRY.pole_radius, colors=[_rgb("pole")])),
            (f"world/{c}/cart/pole/bob", rr.Points3D([[0.0, 0.0, l]], radii=GEOMETRY.bob_radius,
                                                     colors=[_rgb("bob")])),
        ]
        for field in case.series:
            interp = (rr.components.InterpolationMode.StepAfter if field.name in _STEP_FIELDS
                      else rr.components.InterpolationMode.Linear)
            statics.append((series_path(c, field.name),
                            rr.SeriesLines(names=[c], colors=[color], widths=[1.5],
                                           interpolation_mode=interp)))
        props = {
            "plant": info.plant, "controller": info.controller, "seed": int(info.seed),
            "x_d": x_d, "duration": float(info.duration), "Ts": float(info.Ts),
            **info.controller_info,
            "pole_half_length": l,
            "start_time_ns": int(info.start_time_ns),
        }
        props.update({f"setting_{k}": str(v) for k, v in info.settings.items()})
        props.update({f"version_{k}": str(v) for k, v in info.versions.items()})
        for s in self._streams():
            for path, arch in statics:
                s.log(path, arch, static=True)
            s.send_property(f"case_{c}", rr.AnyValues(**props))

    # -- Recorder ------------------------------------------------------------------------------

    def begin_case(self, info: CaseInfo) -> None:
        if self._closed:
            raise RuntimeError("RerunRecorder is closed")
        if self._case is not None:
            self.end_case({}, interrupted=True)
        case = _Case(info, len(self._cases))
        self._cases.append(case)
        self._case = case
        if case.name not in self._blueprint_cases:
            self._blueprint_cases = self._blueprint_cases + (case.name,)
            self._send_blueprint()
        self._log_case_statics(case)

    def record(self, row: dict[str, Any]) -> None:
        case = self._case
        if case is None:
            raise RuntimeError("RerunRecorder: no case in progress (call begin_case first)")
        cols = case.cols
        try:
            values = [(name, row[name]) for name in cols]
        except KeyError as exc:
            missing = [name for name in cols if name not in row]
            raise KeyError(f"record(): row lacks the field(s) {missing}") from exc
        if case.arrays is not None:
            raise RuntimeError("RerunRecorder: record() after record_columns() in one case")
        for name, v in values:
            cols[name].append(v)
        if self._live is not None and case.rows - case.live_sent >= self._live_every:
            self._send_rows(case, [self._live], case.live_sent)
            case.live_sent = case.rows

    def record_columns(self, columns: dict[str, Any]) -> None:
        """All rows of the case in progress at once: ``columns`` maps each field name to its
        values (the case's trace). The same content as one record() per row, without the rows."""
        case = self._case
        if case is None:
            raise RuntimeError("RerunRecorder: no case in progress (call begin_case first)")
        missing = [name for name in case.cols if name not in columns]
        if missing:
            raise KeyError(f"record_columns(): the columns lack the field(s) {missing}")
        if case.rows:
            raise RuntimeError("RerunRecorder: record_columns() after record() in one case")
        case.arrays = {name: np.asarray(columns[name]) for name in case.cols}
        if self._live is not None:
            self._send_rows(case, [self._live], 0)
            case.live_sent = case.rows

    def log_video(self, path: Path) -> None:
        """The rendered video of the case in progress (an MP4 from gsmpc.logs.video, frame k at
        sim time k / rate): ``video/<case>`` holds the MP4 as ``rr.AssetVideo`` and a
        ``VideoFrameReference`` per frame on the sim_time timeline; the blueprint gets a "video"
        tab beside the "3D" one."""
        case = self._case
        if case is None:
            raise RuntimeError("RerunRecorder: no case in progress (call begin_case first)")
        asset = rr.AssetVideo(path=str(path))
        ns = np.asarray(asset.read_frame_timestamps_nanos(), dtype=np.int64)
        entity = f"video/{case.name}"
        for s in self._streams():
            s.log(entity, asset, static=True)
            s.send_columns(entity, indexes=[rr.TimeColumn(TIMELINE, duration=ns * 1e-9)],
                           columns=rr.VideoFrameReference.columns_nanos(ns))
        if case.name not in self._video_cases:
            self._video_cases += (case.name,)
            self._send_blueprint()

    def event(self, t: float, text: str, level: str = "info") -> None:
        path = f"cases/{self._case.name}/events" if self._case is not None else "events"
        prefix = f"[{self._case.name}] " if self._case is not None else ""
        lvl = _LEVELS.get(str(level).lower(), rr.TextLogLevel.INFO)
        for s in self._streams():
            s.set_time(TIMELINE, duration=float(t))
            s.log(path, rr.TextLog(prefix + str(text), level=lvl))

    def end_case(self, metrics: dict[str, Any], interrupted: bool = False) -> None:
        case = self._case
        if case is None:
            return
        self._case = None
        if self._file is not None:
            self._send_rows(case, [self._file], 0)
        if self._live is not None:
            self._send_rows(case, [self._live], case.live_sent)
            case.live_sent = case.rows
        metrics = dict(metrics or {})
        t_end = float(case.column("t", case.rows - 1)[0]) if case.rows else 0.0
        summary = ", ".join(f"{k} = {v}" for k, v in metrics.items())
        if interrupted:
            text = f"[{case.name}] interrupted after {case.rows} steps" + (
                f": {summary}" if summary else "")
            lvl = rr.TextLogLevel.WARN
        else:
            text = f"[{case.name}] finished: {summary}" if summary else f"[{case.name}] finished"
            lvl = rr.TextLogLevel.INFO
        result = {str(k): (v if isinstance(v, (bool, int, float, str)) else str(v))
                  for k, v in metrics.items()}
        result["interrupted"] = bool(interrupted)
        result["rows"] = case.rows
        for s in self._streams():
            s.set_time(TIMELINE, duration=t_end)
            s.log(f"cases/{case.name}/events", rr.TextLog(text, level=lvl))
            s.send_property(f"result_{case.name}", rr.AnyValues(**result))

    def _send_rows(self, case: _Case, streams: list[rr.RecordingStream], start: int) -> None:
        n = case.rows - start
        if n <= 0 or not streams:
            return
        t = case.column("t", start)
        time_col = [rr.TimeColumn(TIMELINE, duration=t)]
        series = {f.name: case.column(f.name, start) for f in case.series}
        # The 3D view gets finite numbers only (a diverged run may carry NaN); the plots get all.
        x, theta, u = (np.nan_to_num(series[k], nan=0.0, posinf=0.0, neginf=0.0)
                       for k in ("x", "theta", "u"))
        zeros = np.zeros(n)
        c = case.name
        cart = rr.Transform3D.columns(translation=np.column_stack([x, zeros, zeros]))
        # Rotation about (0, -1, 0) by theta = rotation about +y by -theta; quaternions are xyzw.
        half = 0.5 * theta
        pole = rr.Transform3D.columns(
            quaternion=np.column_stack([zeros, -np.sin(half), zeros, np.cos(half)]))
        force = rr.Arrows3D.columns(vectors=np.column_stack([u * FORCE_SCALE, zeros, zeros]),
                                    origins=np.tile(ARROW_OFFSET, (n, 1)))
        for s in streams:
            for name, values in series.items():
                s.send_columns(series_path(c, name), indexes=time_col,
                               columns=rr.Scalars.columns(scalars=values))
            s.send_columns(f"world/{c}/cart", indexes=time_col, columns=cart)
            s.send_columns(f"world/{c}/cart/pole", indexes=time_col, columns=pole)
            s.send_columns(f"world/{c}/cart/force", indexes=time_col, columns=force)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            if self._case is not None:
                self.end_case({}, interrupted=True)
        finally:
            try:
                self._close_file()
            finally:
                self._close_live()

    def _close_file(self) -> None:
        """Encode the recording, write it under a temporary name, verify it, then give it its
        final name; on any failure (a full disk included) nothing is left and WriteError raised."""
        if self._file is None:
            return
        stream, self._file = self._file, None
        data = self._binary.read(flush=True, flush_timeout_sec=max(self._close_timeout, 1.0)) or b""
        stream.disconnect()
        try:
            with open(self.part_path, "wb") as fh:
                fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())
        except OSError as exc:
            discard(self.part_path)
            raise WriteError(f"could not write {self.path}: {exc.strerror or exc}") from exc
        commit(self.part_path, self.path, verify_rrd)

    def abandon(self) -> None:
        """Close without finishing: the temporary file is removed."""
        self._closed = True
        stream, self._file = self._file, None
        if stream is not None:
            try:
                stream.disconnect()
            except Exception:
                pass
        self._close_live()

    def _close_live(self) -> None:
        live, self._live = self._live, None
        if live is None:
            return
        self.live = False
        errors: list[BaseException] = []

        def shutdown() -> None:
            try:
                live.flush(timeout_sec=self._close_timeout)
            except Exception as exc:  # the viewer went away: nothing to do about it
                errors.append(exc)
            try:
                live.disconnect()
            except Exception as exc:
                errors.append(exc)

        th = threading.Thread(target=shutdown, name="gsmpc-rerun-live-close", daemon=True)
        th.start()
        th.join(self._close_timeout + 1.0)
        if th.is_alive():
            # A peer that accepted the TCP connection but does not speak gRPC can block the
            # disconnect indefinitely, and Rerun's atexit hook would then block the exit of the
            # process as well. The file is complete already, so give up on the live stream.
            rr.unregister_shutdown()
            _warn("the Rerun viewer did not take the live stream; gave up on it "
                  f"({self.path} is complete)")
        elif errors:
            _warn(f"streaming to the Rerun viewer failed: {errors[0]} ({self.path} is complete)")

    def __enter__(self) -> RerunRecorder:
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        self.close()


def verify_rrd(path: Path) -> None:
    """Raise unless ``path`` is a complete Rerun recording: every chunk decodes and the file
    ends with its footer (a file cut short, e.g. by a full disk, does not)."""
    import warnings

    import rerun.chunk as rrc

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            chunks = rrc.RrdReader(Path(path)).stream().to_chunks()
        except Exception as exc:  # a warning raised as an error names what is wrong
            raise WriteError(f"{path}: not a complete Rerun recording ({exc})") from exc
    if not chunks:
        raise WriteError(f"{path}: the Rerun recording holds no data")


def replay(rec: RerunRecorder, res: Any) -> None:
    """Feed a finished case (a CaseResult with ``info``, ``trace``, ``events``) to a recorder:
    its events, then its rows as columns (the events carry their own times, so the recording is
    the same as with the rows and events interleaved)."""
    rec.begin_case(res.info)
    for ev in res.events:
        rec.event(*ev)
    rec.record_columns(res.trace)
    for path in getattr(res, "files", ()):
        if Path(path).suffix == ".mp4":  # the case's rendered video (gsmpc.logs.video)
            rec.log_video(Path(path))
    rec.end_case(res.metrics, interrupted=res.interrupted)


class RerunFileSink:
    """The scenario's Rerun recording, ``<out_dir>/<scenario>.rrd``: the finished cases replayed
    side by side (written by the parent process, whatever ran the cases)."""

    @classmethod
    def for_run(cls, ctx) -> "RerunFileSink":
        return cls(ctx.out_dir, ctx.recording_id)

    def __init__(self, out_dir: Path, recording_id: str | None = None) -> None:
        self.out_dir = Path(out_dir)
        self.recording_id = recording_id

    def write(self, run: Any) -> list[Path]:
        path = self.out_dir / f"{run.scenario.name}.rrd"
        rec = RerunRecorder(path, run.scenario.name, recording_id=self.recording_id)
        try:
            for res in run.results:
                replay(rec, res)
        except BaseException:
            rec.abandon()
            raise
        rec.close()
        return [path]


class RerunLiveSink(RecorderSink):
    """The live stream of one case to a running viewer (``--rerun-connect``), as it runs."""

    @classmethod
    def for_run(cls, ctx) -> "RerunLiveSink":
        return cls(ctx.scenario, ctx.connect_url, ctx.recording_id)

    def __init__(self, scenario: str, url: str, recording_id: str | None = None) -> None:
        super().__init__(RerunRecorder(None, scenario, url, recording_id=recording_id))
        self.target = f"the live stream to {url}"
