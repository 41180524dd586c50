"""``python -m gsmpc.play``: one case of a scenario in real time in MuJoCo's viewer, pushed by hand.

The case runs as ``gsmpc.study.loop.closed_loop`` runs it (sensor, estimator, ``decide``, u held
over Ts on the physics step with the scenario's disturbances at every step), one control period
per wall-clock period, with the plant shown in MuJoCo's passive viewer
(``mujoco.viewer.launch_passive``). The loop is ``_Play.run`` below, step by step the same as
``closed_loop`` plus three things:

* **The mouse.** Double-click the cart or the pole to select it, then Ctrl + right-drag pulls it
  with MuJoCo's spring. The viewer applies that pull in ``viewer.sync()``: it clears
  ``data.xfrc_applied`` and writes the perturbation's force and torque into it
  (``mjv_applyPerturbForce``). Right after each sync the loop reads the x component of the force
  on the pole and on the cart, adds it (in gsmpc's sign, > 0 along -x) to the scenario's f_m and
  f_M, held over the next control period, and clears the rest: only the x forces at the bodies'
  centres of mass act, the channels the paper's model has (eq. 14). A rotation drag (Ctrl +
  left-drag) gives a torque only, so it does nothing here. The row's f_m and f_M are what
  acted (the scenario's plus the push); ``f_user_pole`` and ``f_user_cart`` say how much of it
  was the push.
* **The keys** (``KEYS``, printed at the start): Left/Right move the target by ``TARGET_STEP``,
  space pauses and resumes, Up/Down switch the controller through ``gsmpc.control.CONTROLLERS``.
  A controller is built the first time it is asked for (0.01-0.6 s, the loop waits; the clock
  then starts again from there). Digits are not used: the viewer's own shortcuts 0-5 toggle its
  geometry groups (the cart and the pole are group 1).
* **Real time.** After each period the loop sleeps until its wall-clock deadline; a period that
  ends more than ``LAG_PERIODS`` periods late prints one line (at most every
  ``LAG_REPORT_EVERY`` s) and the clock starts again from now (the run slows down instead of
  racing to catch up).

The row is the first controller's (``loop_fields``) plus ``PLAY_FIELDS``; while another
controller decides, the first one's diagnostics it does not report are empty (NaN, -1, false,
""). The case's CSV and MCAP (and the live Rerun stream with ``--rerun-connect``) are the
study's per-case sinks, begun, fed and finished as ``run_case`` does it, into a staging folder
swapped in as ``OUT/SCENARIO/`` when the run ends: closing the window, Ctrl-C, ``--steps`` or
``--duration``. docs/play.md says more.
"""

from __future__ import annotations

import argparse
import math
import os
import queue
import sys
import threading
import time
import uuid
from dataclasses import replace
from pathlib import Path
from typing import Callable, Sequence

if __name__ == "__main__":
    from .command import exit_on_stop_signals

    exit_on_stop_signals("gsmpc.play")  # until the command's own handlers: a signal is a clean exit

import numpy as np  # noqa: E402

from .control.base import CONTROLLERS, Controller
from .logs.files import remove_stage, stage_dir, swap_in
from .logs.records import CONTROLLER_FIELD, Field, record_fields
from .logs.sinks import SinkContext, make_sink
from .plant import constant_runs
from .plant.sensors import Sensor
from .settings import SettingsError
from .study.loop import DIVERGED_STATE, CaseResult, StopToken, Trace, control_steps, finish_sinks, hold_steps
from .study.runner import (RunOptions, case_info, controller_config, estimator_name, estimator_settings)
from .study.scenarios import MAX_DURATION, Scenario
from .study.workshop import WORKSHOP

__all__ = ["play", "main", "drag", "KEYS", "PLAY_FIELDS", "TARGET_STEP", "LAG_PERIODS", "LAG_REPORT_EVERY",
           "PROG", "DEFAULT_OUT"]

PROG = "python -m gsmpc.play"
DEFAULT_OUT = Path("runs") / "play"
#: Left/Right move the target x_d by this much [m].
TARGET_STEP = 1.0
#: A control period that ends later than this many periods after its wall-clock deadline is
#: reported (one line) and the clock restarts from it: the run has fallen behind real time.
LAG_PERIODS = 2
#: At most one "behind real time" line per this many wall-clock seconds [s].
LAG_REPORT_EVERY = 5.0

# GLFW's key codes (the viewer's key_callback receives them)
_SPACE, _RIGHT, _LEFT, _DOWN, _UP = 32, 262, 263, 264, 265
#: key code -> (name, what it does), printed at the start.
KEYS: dict[int, tuple[str, str]] = {
    _LEFT: ("Left", f"move the target x_d by -{TARGET_STEP:g} m"),
    _RIGHT: ("Right", f"move the target x_d by +{TARGET_STEP:g} m"),
    _SPACE: ("space", "pause / resume"),
    _UP: ("Up", f"next controller ({', '.join(CONTROLLERS)}; built on first use)"),
    _DOWN: ("Down", "previous controller"),
}

#: The play's own columns, after the study's row.
PLAY_FIELDS: tuple[Field, ...] = (
    Field("f_user_pole", "N", "number",
          "the viewer's mouse pull on the pole (along -x when > 0), held over the step; part of f_m"),
    Field("f_user_cart", "N", "number",
          "the viewer's mouse pull on the cart (along -x when > 0), held over the step; part of f_M"),
    Field("driver", "", "string", "the controller kind that decided this step (Up/Down switch it)"),
)

_EMPTY = {"number": math.nan, "integer": -1, "boolean": False, "string": ""}
_DIVERGED_SQ = DIVERGED_STATE ** 2
#: Row capacity added whenever the trace is full [control steps] (a run's length is not known).
_CHUNK = 3000

#: A scripted push: called before each viewer sync with (step k, sim time t [s], the viewer);
#: it may set ``viewer.perturb`` (under ``viewer.lock()``) as the mouse would.
Perturb = Callable[[int, float, object], None]


def drag(body: str, start: float, stop: float, dx: float) -> Perturb:
    """A scripted mouse drag for tests and scripts: from sim time ``start`` to ``stop`` [s], pull
    ``body`` ("pole" or "cart") at its centre of mass toward a point ``dx`` [m] along +x of where
    it was when the drag began (held there, as a still mouse), through the viewer's own
    perturbation state (``select``, ``localpos``, ``refselpos``, ``active``; ``mjv_initPerturb``
    sets the spring's mass as a double-click and Ctrl + right-drag do). The spring's force is
    ``m.vis.map.stiffness`` (100) x that mass x the stretch: dx = 0.05 m pulls the pole with
    some 15 N at first."""
    import mujoco

    state: dict = {}

    def perturb(k: int, t: float, viewer) -> None:
        m, d, pert = viewer.m, viewer.d, viewer.perturb
        if m is None:
            return
        if start <= t < stop and not state.get("on"):
            scn = state.setdefault("scn", mujoco.MjvScene(m, 1000))
            with viewer.lock():
                mujoco.mjv_updateScene(m, d, viewer.opt, pert, viewer.cam, mujoco.mjtCatBit.mjCAT_ALL, scn)
                pert.select = m.body(body).id
                pert.flexselect = pert.skinselect = -1
                pert.localpos[:] = m.body_ipos[pert.select]  # the centre of mass, in the body's frame
                mujoco.mjv_initPerturb(m, d, scn, pert)
                pert.refselpos[:] = d.xipos[pert.select] + np.array([dx, 0.0, 0.0])
                pert.active = int(mujoco.mjtPertBit.mjPERT_TRANSLATE)
            state["on"] = True
        elif t >= stop and state.get("on"):
            with viewer.lock():
                pert.active = 0
                pert.select = 0
            state["on"] = False

    return perturb


def _grow(trace: Trace) -> None:
    trace.step_time = np.concatenate([trace.step_time, np.zeros(_CHUNK)])


def _viewer_threads(before: set) -> list[threading.Thread]:
    return [t for t in threading.enumerate() if t not in before and t is not threading.current_thread()]


class _Play:
    """One interactive case: the state a key or the loop changes between control steps."""

    def __init__(self, scenario: Scenario, case: str, opts: RunOptions, say: Callable[[str], None]):
        self.scenario, self.case, self.opts, self.say = scenario, case, opts, say
        self.kinds = list(CONTROLLERS)
        self.config = controller_config(scenario, opts)
        self.controller = WORKSHOP.controller(self.config)
        self.built: dict[str, Controller] = {self.config.kind: self.controller}
        self.keys: queue.SimpleQueue[int] = queue.SimpleQueue()
        self.x_d = float(scenario.x_d)
        self.paused = False

    # -- keys (the viewer's thread queues them; the loop applies them between steps) ----------

    def on_key(self, key: int) -> None:
        if key in KEYS:
            self.keys.put(key)

    def apply_keys(self, t: float, event: Callable[[float, str], None]) -> bool:
        """Apply the queued keys; True when the clock must restart (a pause, a build)."""
        moves, restart = 0, False
        while True:
            try:
                key = self.keys.get_nowait()
            except queue.Empty:
                break
            if key in (_LEFT, _RIGHT):
                self.x_d += TARGET_STEP if key == _RIGHT else -TARGET_STEP
                event(t, f"target x_d = {self.x_d:g} m (key {KEYS[key][0]})")
            elif key == _SPACE:
                self.paused = not self.paused
                event(t, "paused (space)" if self.paused else "resumed (space)")
                restart = True
            else:
                moves += 1 if key == _UP else -1
        if moves:
            kind = self.kinds[(self.kinds.index(self.controller.config.kind) + moves) % len(self.kinds)]
            restart |= self.switch(kind, t, event)
        return restart

    def switch(self, kind: str, t: float, event: Callable[[float, str], None]) -> bool:
        if kind not in self.built:
            self.say(f"building the {kind} controller...")
            try:
                config = controller_config(self.scenario, replace(self.opts, set=self.opts.set + (("controller.kind", kind),)))
            except SettingsError:  # the run's --set keys are another kind's: this kind's defaults
                config = self.config.with_settings({"kind": kind})
            try:
                c = WORKSHOP.controller(config)
            except Exception as e:  # noqa: BLE001 - a missing extra (CasADi), a bad setting: keep going
                self.say(f"could not build {kind}: {e}; keeping {self.controller.config.kind}")
                return True
            if not math.isclose(c.Ts, self.controller.Ts):
                self.say(f"{kind} runs at Ts = {c.Ts:g} s, this run at {self.controller.Ts:g} s: not switched")
                return True
            self.built[kind] = c
        c = self.built[kind]
        c.reset()
        self.controller = c
        event(t, f"controller {kind}")
        self.say(f"t = {t:.2f} s: controller {kind}")
        return True


def play(scenario: Scenario, case: str | None = None, opts: RunOptions | None = None, *, steps: int | None = None,
         duration: float | None = None, realtime: bool = True, perturb: Perturb | None = None,
         stop: StopToken | None = None, say: Callable[[str], None] | None = None,
         show_ui: bool = False) -> CaseResult:
    """Run ``case`` (default: the scenario's first) of ``scenario`` in MuJoCo's passive viewer
    until the window closes, ``stop`` is set, ``steps`` control steps or ``duration`` [s] of
    simulated time have run (at most MAX_DURATION), or the plant diverges; then write the case's
    CSV and MCAP into ``opts.out / scenario.name`` and return the CaseResult (``files``: what was
    written; ``interrupted``: stopped by ``stop``). ``perturb`` (e.g. ``drag``) is called before
    every viewer sync, as a script's hand on the mouse. ``realtime`` False runs as fast as it can."""
    import mujoco
    import mujoco.viewer

    opts = opts or RunOptions(out=DEFAULT_OUT)
    case = case or scenario.cases[0]
    if case not in scenario.cases:
        raise ValueError(f"case {case!r} is not one of scenario {scenario.name!r}'s cases ({', '.join(scenario.cases)})")
    say = say or (lambda text: print(text, flush=True))
    stop = stop or StopToken()
    if opts.plant != "mujoco":
        raise ValueError("the viewer shows the MuJoCo plant: opts.plant must be 'mujoco'")
    sc = scenario
    p = _Play(sc, case, opts, say)
    first = p.controller
    Ts = first.Ts
    plant = WORKSHOP.plant("mujoco", sc.plant_params)
    dt = plant.dt
    n_hold = hold_steps(Ts, dt)
    limit = min(MAX_DURATION if duration is None else duration, MAX_DURATION)
    n_max = control_steps(limit, Ts)
    if steps is not None:
        n_max = min(n_max, int(steps))
    f_m, f_M = sc.disturbances(case, opts.seed, n_max * Ts)
    events = sorted(f_m.events() + f_M.events())
    sensor = Sensor(sc.sensor, Ts, sc.seed if opts.seed is None else opts.seed)
    estimator = WORKSHOP.estimator(estimator_name(sc, opts), sc.sensor, p.config, estimator_settings(sc, opts))
    fields = record_fields(first.FIELDS, tuple(estimator.fields) + PLAY_FIELDS)
    names = {f.name for f in fields}
    empty = {f.name: _EMPTY[f.kind] for f in first.FIELDS if f is not CONTROLLER_FIELD}
    trace = Trace(min(n_max, _CHUNK), fields)
    info = replace(case_info(sc, case, opts, first, n_max * Ts, time.time_ns(), estimator), fields=fields)

    url = opts.rerun_connect
    if url:
        from .logs.viewer_probe import viewer_problem

        why = viewer_problem(url)
        if why is not None:
            say(f"warning: not streaming to a Rerun viewer at {url}: {why}")
            url = None
    final_dir = Path(opts.out) / sc.name
    stage = stage_dir(final_dir)
    ctx = SinkContext(stage, sc.name, str(uuid.uuid4()), url)
    sinks = tuple(make_sink(n, ctx) for n in ("csv", "mcap", *(("rerun-live",) if url else ())))
    logged: list[tuple[float, str]] = []

    def event(t: float, text: str) -> None:
        logged.append((t, text))
        for s in sinks:
            s.event(t, text)

    model, data = plant.model, plant.data
    pole, cart = model.body("pole").id, model.body("cart").id
    xfrc = data.xfrc_applied
    plant.reset(np.asarray(sc.initial, dtype=float))
    first.reset()
    sensor.reset()
    estimator.reset()
    before = set(threading.enumerate())
    viewer = mujoco.viewer.launch_passive(model, data, key_callback=p.on_key, show_left_ui=show_ui,
                                          show_right_ui=show_ui)
    with viewer.lock():
        viewer.cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
        viewer.cam.trackbodyid = cart
        viewer.cam.distance, viewer.cam.azimuth, viewer.cam.elevation = 4.0, 90.0, -12.0
    say(f"{sc.name} case {case}: {first.config.kind} at Ts = {Ts:g} s, x_d = {p.x_d:g} m. Keys:")
    for name, what in KEYS.values():
        say(f"  {name:6s} {what}")
    say("  mouse: double-click the cart or the pole, then Ctrl + right-drag pulls it; close the window to end")

    started: list = []
    u, k, fu_pole, fu_cart = 0.0, 0, 0.0, 0.0
    pushing = {"pole": False, "cart": False}
    lag_max, lag_said, reports = 0.0, -math.inf, 0
    t_wall0 = time.perf_counter()
    try:
        for s in sinks:
            s.begin(info)
            started.append(s)
        clock, k_clock = time.perf_counter(), 0
        while k < n_max and viewer.is_running() and not (k and stop.is_set()):
            t = k * Ts
            if p.apply_keys(t, event):
                clock, k_clock = time.perf_counter(), k
            if p.paused:
                _overlay(viewer, p, t, 0.0, 0.0)
                viewer.sync()  # keep the window alive; no physics, no row
                time.sleep(Ts)
                clock, k_clock = time.perf_counter(), k
                continue
            if perturb is not None:
                perturb(k, t, viewer)
            _target_marker(viewer, p.x_d)
            viewer.sync()  # draws the state at t; writes the mouse's pull into xfrc_applied
            fu_pole, fu_cart = -float(xfrc[pole, 0]), -float(xfrc[cart, 0])  # gsmpc's sign: > 0 along -x
            xfrc[:] = 0.0  # only the x forces act, through the plant (below), as f_m and f_M do
            for body, f in (("pole", fu_pole), ("cart", fu_cart)):
                if (f != 0.0) != pushing[body]:
                    pushing[body] = f != 0.0
                    event(t, f"user pull on the {body} {'starts' if pushing[body] else 'ends'}")

            X = plant.state  # the true state (logged)
            if not X.dot(X) < _DIVERGED_SQ:
                trace.diverged = t
                say(f"t = {t:.2f} s: the plant's state diverged; stopping")
                break
            y = sensor.read(X)  # measure
            est = estimator.update(y, u)  # estimate
            c = p.controller
            t0 = time.perf_counter()
            d = c.decide(est.X, p.x_d, est.d)  # decide
            step_time = time.perf_counter() - t0
            u = d.u
            t_phys = (k * n_hold + np.arange(n_hold)) * dt  # as closed_loop's, period by period
            fm, fM = f_m(t_phys) + fu_pole, f_M(t_phys) + fu_cart
            plant.hold(u, constant_runs(fm, fM, n_hold)[0])  # apply: u over Ts, f_m and f_M each physics step

            diag = d.diagnostics if c is first else {**empty, **{n: v for n, v in d.diagnostics.items() if n in names}}
            row = {"t": t, "x": X[0], "x_dot": X[1], "theta": X[2], "theta_dot": X[3], "u": u,
                   "f_m": fm[0], "f_M": fM[0], "x_ref": p.x_d, **diag, **estimator.row(y, est),
                   "f_user_pole": fu_pole, "f_user_cart": fu_cart, "driver": c.config.kind}
            if trace.n == len(trace.step_time):
                _grow(trace)
            trace.step_time[trace.n] = step_time
            trace.append(row)
            while events and events[0][0] <= t + 1e-9:
                event(*events.pop(0))
            if d.event is not None:
                event(t, d.event)
            for s in sinks:
                s.record(row)
            if k % 5 == 0:
                _overlay(viewer, p, t, fu_pole, fu_cart)
            k += 1

            if realtime:  # sleep to the period's wall-clock deadline
                deadline = clock + (k - k_clock) * Ts
                late = time.perf_counter() - deadline
                if late > 0:
                    lag_max = max(lag_max, late)
                    if late > LAG_PERIODS * Ts:
                        now = time.perf_counter()
                        reports += 1
                        if now - lag_said >= LAG_REPORT_EVERY:
                            say(f"t = {t:.2f} s: behind real time by {late * 1e3:.0f} ms (> {LAG_PERIODS} "
                                f"periods of {Ts * 1e3:g} ms); slowing down")
                            lag_said = now
                        clock, k_clock = now, k
                else:
                    time.sleep(-late)
        if not viewer.is_running():
            say("the viewer was closed")
        interrupted = bool(stop.is_set())
        arrays = trace.arrays()
        metrics = _metrics(arrays, trace, lag_max, reports)
        result = CaseResult(sc.name, case, arrays, metrics, [], time.perf_counter() - t_wall0, interrupted,
                            logged, info)
        finish_sinks(sinks, result)
    except BaseException:
        for s in started:
            s.abort()
        remove_stage(stage)
        raise
    finally:
        viewer.close()
        for th in _viewer_threads(before):  # the viewer's thread ends before the interpreter does
            th.join(10.0)
    try:
        swap_in(stage, final_dir)
    finally:
        remove_stage(stage)
    result.files = [final_dir / Path(f).name for f in result.files]
    return result


def _metrics(arrays: dict, trace: Trace, lag_max: float, reports: int) -> dict:
    n = trace.n
    out: dict = {"steps": n, "diverged": trace.diverged, "lag_max": round(lag_max, 4), "lag_reports": reports}
    if n:
        out.update(peak_theta=float(np.max(np.abs(arrays["theta"]))), peak_u=float(np.max(np.abs(arrays["u"]))),
                   peak_f_user_pole=float(np.max(np.abs(arrays["f_user_pole"]))),
                   peak_f_user_cart=float(np.max(np.abs(arrays["f_user_cart"]))))
    return out


def _target_marker(viewer, x_d: float) -> None:
    """A green post at the target x_d, in the viewer's own scene (user_scn)."""
    import mujoco

    scn = viewer.user_scn
    if scn is None:
        return
    with viewer.lock():
        scn.ngeom = 0
        mujoco.mjv_initGeom(scn.geoms[0], mujoco.mjtGeom.mjGEOM_BOX, np.array([0.015, 0.15, 0.12]),
                            np.array([x_d, 0.0, 0.0]), np.eye(3).ravel(), np.array([0.2, 0.8, 0.3, 0.8], dtype=np.float32))
        scn.ngeom = 1


def _overlay(viewer, p: _Play, t: float, fu_pole: float, fu_cart: float) -> None:
    state = "PAUSED" if p.paused else p.controller.config.kind
    viewer.set_texts((None, None, "t\nx_d\ncontroller\npull pole\npull cart",
                      f"{t:.2f} s\n{p.x_d:g} m\n{state}\n{fu_pole + 0.0:+.1f} N\n{fu_cart + 0.0:+.1f} N"))


# -- the command ------------------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=PROG, description="Run one case of a scenario in real time in MuJoCo's viewer: "
                                 "push the cart or the pole with the mouse, move the target, switch the controller "
                                 "(docs/play.md).")
    ap.add_argument("--scenario", help="a scenario's name (python -m gsmpc.sim --list), or one of --scenario-file's")
    ap.add_argument("--scenario-file", type=Path, metavar="FILE", help="a TOML file of [[scenario]] tables")
    ap.add_argument("--case", help="the case to run (default: the scenario's first)")
    ap.add_argument("--controller", help=f"the controller to start with: {', '.join(CONTROLLERS)} (default: the "
                                         "scenario's, else gsmpc)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a setting over the scenario's, as python -m gsmpc.sim --set (repeatable)")
    ap.add_argument("--seed", type=int, help="noise seed (default: the scenario's)")
    ap.add_argument("--duration", type=float,
                    help=f"stop after this many simulated seconds (default: when the window closes; at most "
                         f"{MAX_DURATION:g})")
    ap.add_argument("--steps", type=int, help="stop after N control steps (scripts and tests)")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"output folder (default: {DEFAULT_OUT}/)")
    ap.add_argument("--rerun-connect", metavar="URL", help="also stream live to a running Rerun viewer")
    ap.add_argument("--drag", action="append", default=[], metavar="BODY:START:STOP:DX",
                    help="a scripted mouse drag (repeatable): pull the pole or the cart from START to STOP [s] "
                         "toward DX [m] along +x, e.g. pole:1:1.3:0.05 (gsmpc.play.drag)")
    ap.add_argument("--no-realtime", action="store_true", help="run as fast as possible (scripts and tests)")
    ap.add_argument("--show-ui", action="store_true", help="show the viewer's side panels")
    return ap


def parse_args(argv: Sequence[str] | None = None):
    """(args, scenario, RunOptions); exits 2 naming a bad option. The study's options are checked
    by ``gsmpc.cli.parse_options``, as ``python -m gsmpc.sim`` checks them."""
    from . import cli

    ap = build_parser()
    a = ap.parse_args(argv)
    if a.scenario is None or a.scenario == "all":
        ap.error("--scenario NAME is required: one scenario (python -m gsmpc.sim --list names them)")
    if a.steps is not None and a.steps < 1:
        ap.error(f"--steps must be >= 1, got {a.steps}")
    if a.controller is not None and a.controller not in CONTROLLERS:
        ap.error(f"--controller {a.controller!r}: valid controllers: {', '.join(CONTROLLERS)}")
    a.drags = []
    for item in a.drag:
        body, *nums = item.split(":")
        try:
            start, stop, dx = (float(v) for v in nums)
        except ValueError:
            ap.error(f"--drag {item!r}: give BODY:START:STOP:DX, e.g. pole:1:1.3:0.05")
        if body not in ("pole", "cart") or not (0 <= start < stop and math.isfinite(stop) and math.isfinite(dx)):
            ap.error(f"--drag {item!r}: BODY is pole or cart, 0 <= START < STOP, DX finite [m]")
        a.drags.append(drag(body, start, stop, dx))
    sim = ["--scenario", a.scenario, "--out", str(a.out)]
    for opt, v in (("--scenario-file", a.scenario_file), ("--case", a.case), ("--controller", a.controller),
                   ("--seed", a.seed), ("--duration", a.duration), ("--rerun-connect", a.rerun_connect)):
        if v is not None:
            sim += [opt, str(v)]
    for item in a.set:
        sim += ["--set", item]
    if a.out == DEFAULT_OUT:
        DEFAULT_OUT.parent.mkdir(exist_ok=True)
    scenarios, opts, _, _, _, notes = cli.parse_options(sim, prog=PROG)
    for n in notes:
        print(f"note: {n}", file=sys.stderr)
    return a, scenarios[0], opts


def _all(perturbs: list[Perturb]) -> Perturb | None:
    if not perturbs:
        return None

    def perturb(k: int, t: float, viewer) -> None:
        for f in perturbs:
            f(k, t, viewer)

    return perturb


def _display_problem() -> str | None:
    """Why no window can open here, or None."""
    try:
        import glfw  # noqa: F401 - MuJoCo's viewer opens its window through it
    except ImportError:
        return "MuJoCo's viewer needs the glfw package: pip install glfw"
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return "no display (DISPLAY is not set): run it on a desktop, or under xvfb-run for a headless run"
    return None


def main(argv: Sequence[str] | None = None) -> int:
    from rich.console import Console

    from .command import EXIT_BAD_INPUT, EXIT_FAILED, StopOnSignals, error
    from .logs.files import WriteError

    a, scenario, opts = parse_args(argv)
    why = _display_problem()
    if why is not None:
        return error(PROG, why, EXIT_BAD_INPUT)
    err = Console(stderr=True, highlight=False, soft_wrap=True)
    stop = StopToken()
    with StopOnSignals(stop, PROG, "stopping at the next control step and writing every file...",
                       say=lambda text: err.print(text, markup=False)) as sig:
        try:
            result = play(scenario, a.case, opts, steps=a.steps, duration=a.duration, realtime=not a.no_realtime,
                          perturb=_all(a.drags), stop=stop, show_ui=a.show_ui)
        except WriteError as e:
            return error(PROG, str(e), EXIT_FAILED)
    m = result.metrics
    print(f"{m['steps']} steps ({m['steps'] * result.info.Ts:g} s simulated) in "
          f"{result.wall_time:.1f} s; peak |theta| {math.degrees(m.get('peak_theta', 0.0)):.1f} deg, "
          f"peak pull pole {m.get('peak_f_user_pole', 0.0):.1f} N, cart {m.get('peak_f_user_cart', 0.0):.1f} N")
    for f in result.files:
        print(f"-> {f}")
    return sig.code()


if __name__ == "__main__":
    sys.exit(main())
