"""The logs of a short run in real viewers: every MCAP read by Foxglove's official TypeScript reader
(@mcap/core, node), the .rrd loaded in Rerun's web viewer in headless Chromium (Selenium with
Debian's chromium-driver), and the .rrd opened in Rerun's native viewer under Xvfb (software
Vulkan: Mesa's lavapipe). Each test skips, naming what is missing, where a tool is absent.

``GSMPC_SCREENSHOTS=DIR`` keeps the viewers' screenshots there (docs/img/ comes from them).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
from google.protobuf import json_format
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from rerun_util import free_port, rerun_exe
from viewer_util import CHROMIUM_FLAGS, chromium, video_works

pytestmark = pytest.mark.viewer

JS_DIR = Path(__file__).resolve().parents[1] / "js"
SCENARIO, DURATION = "pulse_xd1", "4"
#: How long the web viewer may take to load and draw the recording [s] (software rendering on a
#: loaded 2-core machine takes minutes; an idle one well under one).
VIEWER_TIMEOUT = 300.0


def stop_group(proc: subprocess.Popen) -> None:
    """End a tool started in its own session: TERM to its group, KILL if it lingers."""
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, 15)
    try:
        proc.wait(10)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, 9)
        proc.wait(10)


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    """pulse_xd1, its four cases for 4 s, every log on (the video too where it can be drawn)."""
    out = tmp_path_factory.mktemp("run")
    video = video_works()
    cmd = [sys.executable, "-m", "gsmpc.sim", "--scenario", SCENARIO, "--duration", DURATION, "--out", str(out),
           "--quiet", "--no-figure", *(["--video"] if video else [])]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    assert r.returncode in (0, 1), r.stderr
    return out / SCENARIO, video


# -- Foxglove's TypeScript reader -------------------------------------------------------------------


def _node_modules(tmp_path_factory) -> Path:
    """tests/js's packages installed with `npm ci` into a cache folder keyed by the lock file."""
    node, npm = shutil.which("node"), shutil.which("npm")
    if node is None or npm is None:
        pytest.skip("node and npm are not installed (Debian: apt-get install nodejs npm)")
    lock = (JS_DIR / "package-lock.json").read_bytes()
    key = hashlib.sha256(lock + (JS_DIR / "package.json").read_bytes()).hexdigest()[:16]
    cache = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "gsmpc-viewer-tests" / key
    if not (cache / "node_modules" / "@mcap" / "core").is_dir():
        cache.mkdir(parents=True, exist_ok=True)
        for name in ("package.json", "package-lock.json"):
            shutil.copy(JS_DIR / name, cache / name)
        r = subprocess.run([npm, "ci", "--no-audit", "--no-fund", "--loglevel=error"], cwd=cache,
                           capture_output=True, text=True, timeout=600)
        if r.returncode != 0:
            pytest.skip(f"npm ci failed (no registry here?): {r.stderr.strip()[-300:]}")
    shutil.copy(JS_DIR / "read_mcap.mjs", cache / "read_mcap.mjs")
    return cache


def _python_side(path: Path) -> dict:
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        counts: dict[str, int] = {}
        for _, channel, _ in reader.iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
        f.seek(0)
        first: dict[str, object] = {}
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, message, decoded in reader.iter_decoded_messages(topics=["/scene", "/tf"]):
            if channel.topic not in first:
                first[channel.topic] = (message.log_time, json_format.MessageToDict(
                    decoded, preserving_proto_field_name=True, always_print_fields_with_no_presence=True))
        f.seek(0)
        metadata = {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}
    return {"summary": summary, "counts": counts, "first": first, "metadata": metadata}


def _same(a, b, path="") -> None:
    """protobufjs's toObject against protobuf's MessageToDict: the same tree, numbers equal
    (MessageToDict writes a Timestamp or Duration as its JSON string: compared in ns)."""
    if isinstance(a, dict) and set(a) == {"seconds", "nanos"} and isinstance(b, str):
        from google.protobuf.duration_pb2 import Duration
        from google.protobuf.timestamp_pb2 import Timestamp

        wkt = Timestamp() if "T" in b else Duration()
        wkt.FromJsonString(b)
        assert int(a["seconds"]) * 10**9 + int(a["nanos"]) == wkt.seconds * 10**9 + wkt.nanos, path
    elif isinstance(a, dict) and isinstance(b, dict):
        a = {k: v for k, v in a.items() if v is not None}  # protobufjs: an unset sub-message as null
        assert set(a) == set(b), f"{path}: {sorted(set(a) ^ set(b))}"
        for k in a:
            _same(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list) and isinstance(b, list):
        assert len(a) == len(b), path
        for k, (x, y) in enumerate(zip(a, b)):
            _same(x, y, f"{path}[{k}]")
    elif isinstance(a, (int, float, str)) and isinstance(b, (int, float, str)) and not (
            isinstance(a, str) and isinstance(b, str)):
        assert float(a) == float(b), f"{path}: {a!r} != {b!r}"
    else:
        assert a == b, f"{path}: {a!r} != {b!r}"


def test_the_official_typescript_reader_reads_every_mcap(short_run, tmp_path_factory):
    run, video = short_run
    files = sorted(run.glob("*.mcap"))
    assert [p.stem for p in files] == ["A", "B", "C", "D"]
    modules = _node_modules(tmp_path_factory)
    r = subprocess.run(["node", str(modules / "read_mcap.mjs"), *map(str, files)], cwd=modules,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    ts = json.loads(r.stdout)
    for path in files:
        js, py = ts[str(path)], _python_side(path)
        stats = py["summary"].statistics
        topics = {ch.id: ch.topic for ch in py["summary"].channels.values()}
        # the counts: read message by message on both sides, and the summary's
        assert js["counts"] == py["counts"]
        assert int(js["message_count"]) == stats.message_count == sum(py["counts"].values())
        assert {t: int(n) for t, n in js["channel_message_counts"].items()} == {
            topics[c]: n for c, n in stats.channel_message_counts.items()}
        expected = {"/tf", "/scene", "/log", "/state"} | ({"/video"} if video else set())
        assert set(js["counts"]) == expected
        assert js["counts"]["/tf"] == js["counts"]["/state"] == 4 / 0.02
        assert js["log_time_ordered"]
        # log times: the run's wall-clock start + sim time
        start = int(py["metadata"]["case"]["start_time_ns"])
        assert int(js["first_log_time"]) == start == stats.message_start_time
        assert js["metadata"] == py["metadata"]
        # the first SceneUpdate and FrameTransforms, decoded by protobufjs from the file's own
        # descriptors, equal protobuf's decoding
        for topic in ("/scene", "/tf"):
            log_time, message = py["first"][topic]
            assert int(js["first"][topic]["log_time"]) == log_time
            _same(js["first"][topic]["message"], message, topic)
        scene = js["first"]["/scene"]["message"]
        assert {e["id"] for e in scene["entities"]} == {"rail", "target", "cart", "pole", "force"}
        assert all(e["frame_locked"] for e in scene["entities"])


# -- Rerun's web viewer in Chromium -----------------------------------------------------------------


@contextlib.contextmanager
def _web_viewer(rrd: Path):
    """`rerun --web-viewer FILE` on free ports; yields the page's URL. Stopped with its children."""
    web, grpc = free_port(), free_port()
    env = dict(os.environ, BROWSER="true")  # serve only: open no browser of its own
    proc = subprocess.Popen([rerun_exe(), "--web-viewer", str(rrd), "--web-viewer-port", str(web), "--port", str(grpc)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        import socket

        while time.monotonic() < deadline:
            with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", web), timeout=1):
                break
            if proc.poll() is not None:
                pytest.fail(f"rerun --web-viewer exited: {proc.stderr.read().decode()[-500:]}")
            time.sleep(0.2)
        yield f"http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc}%2Fproxy"
    finally:
        stop_group(proc)


def _screenshot(driver) -> np.ndarray:
    from io import BytesIO

    from PIL import Image

    return np.asarray(Image.open(BytesIO(driver.get_screenshot_as_png())).convert("RGB"))


def _busy(driver, what: str):
    """Run ``what(driver)``, retrying while the renderer is too busy to answer (software WebGL)."""
    from selenium.common.exceptions import TimeoutException

    for _ in range(10):
        try:
            return what(driver)
        except TimeoutException:
            time.sleep(2)
    return what(driver)


#: The region of the 1280 x 800 window where the blueprint puts the 3D view of case A: the top
#: left of the viewport, right of the sources and blueprint panel (fractions of width, height).
VIEW_A = (0.17, 0.33, 0.10, 0.40)


def _view_region(img: np.ndarray) -> np.ndarray:
    h, w, _ = img.shape
    x0, x1, y0, y1 = VIEW_A
    return img[int(y0 * h):int(y1 * h), int(x0 * w):int(x1 * w)]


def _drawn(region: np.ndarray) -> bool:
    """Not blank: many colours, and case A's blue cart (shaded, so: blue well above red and green)
    among them."""
    colours = len(np.unique(region.reshape(-1, 3) // 8, axis=0))
    r, g, b = (region[..., k].astype(int) for k in range(3))
    blue = ((b > r + 40) & (b > g + 10)).sum()
    return colours > 40 and blue > 30


def test_the_rrd_in_rerun_web_viewer(short_run, tmp_path):
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    browser, driver_path = chromium()
    run, _ = short_run
    rrd = run / f"{SCENARIO}.rrd"
    options = webdriver.ChromeOptions()
    options.binary_location = browser
    for flag in CHROMIUM_FLAGS + (f"--user-data-dir={tempfile.mkdtemp(dir=tmp_path)}",):
        options.add_argument(flag)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    with _web_viewer(rrd) as url:
        driver = webdriver.Chrome(service=Service(driver_path), options=options)
        try:
            driver.set_page_load_timeout(120)
            driver.get(url)
            deadline = time.monotonic() + VIEWER_TIMEOUT
            img, loaded = None, False
            while time.monotonic() < deadline:
                time.sleep(2)
                state = _busy(driver, lambda d: d.execute_script(
                    "var c = document.getElementById('center_text');"
                    "var v = document.querySelector('canvas');"
                    "return [c ? c.innerText : '', v ? v.width : 0, document.body.innerText];"))
                loading_text, canvas_width, text = state
                assert not any(w in text.lower() for w in ("error", "panic", "failed")), text
                if loading_text.strip() or canvas_width < 600:
                    continue  # the application bundle is still loading
                loaded = True
                img = _busy(driver, _screenshot)
                if _drawn(_view_region(img)):
                    break
            keep = os.environ.get("GSMPC_SCREENSHOTS")
            if keep and img is not None:
                from PIL import Image

                Path(keep).mkdir(parents=True, exist_ok=True)
                Image.fromarray(img).save(Path(keep) / "rerun-web-viewer.png")
            assert loaded, "the web viewer did not finish loading"
            assert img is not None and _drawn(_view_region(img)), "the 3D view of case A stayed blank"
            logs = driver.get_log("browser")
            # the viewer's own log lines at level ERROR, and Rust panics (its DEBUG lines may quote
            # shader code, so only the level token counts)
            panics = [e["message"] for e in logs if "panicked" in e["message"]
                      or re.search(r'"\s?ERROR\s', e["message"])]
            assert not panics, panics
            # (the viewer's telemetry and example-manifest requests fail offline: harmless, allowed)
        finally:
            driver.quit()


# -- Rerun's native viewer under Xvfb ---------------------------------------------------------------

#: The native viewer's window (logical points; its screenshot has 2 pixels per point), and where
#: the blueprint puts each case's 3D view in it, below the view's title bar (fractions of width,
#: height: x0, x1, y0, y1), without and with the video (whose "3D | video" tabs take a row).
NATIVE_WINDOW = "1280x800"
NATIVE_VIEWS = {
    False: {"A": (0.16, 0.30, 0.085, 0.30), "B": (0.315, 0.455, 0.085, 0.30),
            "C": (0.16, 0.30, 0.35, 0.565), "D": (0.315, 0.455, 0.35, 0.565)},
    True: {"A": (0.16, 0.30, 0.12, 0.32), "B": (0.315, 0.455, 0.12, 0.32),
           "C": (0.16, 0.30, 0.37, 0.565), "D": (0.315, 0.455, 0.37, 0.565)},
}
#: How long the native viewer may take to start, load the file and take its screenshot [s].
NATIVE_TIMEOUT = 300.0
#: Words in the viewer's output when it found no graphics adapter to draw with.
_NO_GPU = re.compile(r"adapter|gpu|vulkan|egl|glx|opengl|surface", re.IGNORECASE)


@contextlib.contextmanager
def _xvfb():
    """An Xvfb server on a free display; yields its DISPLAY. Stopped at the end."""
    exe = shutil.which("Xvfb")
    if exe is None:
        pytest.skip("Xvfb is not installed (Debian: apt-get install xvfb)")
    read, write = os.pipe()
    log = tempfile.TemporaryFile()
    proc = subprocess.Popen([exe, "-displayfd", str(write), "-screen", "0", "1600x1000x24", "-nolisten", "tcp"],
                            pass_fds=(write,), stdout=subprocess.DEVNULL, stderr=log, start_new_session=True)
    os.close(write)
    try:
        with os.fdopen(read) as f:
            number = f.readline().strip()  # the display's number, written once it accepts clients
        if not number.isdigit():
            log.seek(0)
            pytest.skip(f"Xvfb did not start: {log.read().decode(errors='replace')[-300:]}")
        yield f":{number}"
    finally:
        stop_group(proc)
        log.close()


def _native_screenshot(rrd: Path, display: str, out: Path, tmp_path: Path) -> tuple[np.ndarray, str]:
    """`rerun FILE.rrd --window-size W x H --screenshot-to PNG` (the command a user types, plus the
    screenshot the viewer takes of itself and quits), on a free port: the image and the renderer
    that drew it. Vulkan first (Mesa's lavapipe without a GPU), then GL (llvmpipe); skips when
    neither finds an adapter."""
    from PIL import Image

    runtime = tmp_path / "xdg-runtime"
    runtime.mkdir(mode=0o700, exist_ok=True)
    # A fresh home for the viewer's persisted state (~/.local/share/rerun: its window, zoom and the
    # blueprints it saved when it last quit), so that what is checked is the file's own layout as a
    # first opening shows it, not what an earlier run of the viewer left behind.
    home = Path(tempfile.mkdtemp(prefix="rerun-home-", dir=tmp_path))
    env = dict(os.environ, DISPLAY=display, XDG_RUNTIME_DIR=str(runtime), BROWSER="true", HOME=str(home),
               XDG_DATA_HOME=str(home / "data"), XDG_CONFIG_HOME=str(home / "config"), XDG_CACHE_HOME=str(home / "cache"))
    env.pop("WAYLAND_DISPLAY", None)
    errors = []
    for renderer in ("vulkan", "gl"):
        out.unlink(missing_ok=True)
        cmd = [rerun_exe(), str(rrd), "--window-size", NATIVE_WINDOW, "--screenshot-to", str(out),
               "--renderer", renderer, "--port", str(free_port()), "--bind", "127.0.0.1", "--hide-welcome-screen"]
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env,
                                start_new_session=True)
        try:
            _, err = proc.communicate(timeout=NATIVE_TIMEOUT)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, 9)
            _, err = proc.communicate()
            pytest.fail(f"the native viewer took no screenshot in {NATIVE_TIMEOUT:.0f} s ({renderer})")
        finally:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, 9)  # its children, if any are left
        text = err.decode(errors="replace")
        if proc.returncode == 0 and out.is_file():
            assert "panicked" not in text, text[-2000:]
            return np.asarray(Image.open(out).convert("RGB")), renderer
        tail = "\n".join(line for line in text.splitlines() if "ERROR" in line or "rror" in line)[-600:] or text[-600:]
        if not _NO_GPU.search(text):
            pytest.fail(f"the native viewer ({renderer}) exited with {proc.returncode}: {tail}")
        errors.append(f"{renderer}: {tail}")
    pytest.skip("no graphics backend for the native viewer (Debian: apt-get install mesa-vulkan-drivers "
                "libvulkan1, or libgl1-mesa-dri libegl1): " + " | ".join(errors))


def _native_view(img: np.ndarray, case: str, video: bool) -> np.ndarray:
    h, w, _ = img.shape
    x0, x1, y0, y1 = NATIVE_VIEWS[video][case]
    return img[int(y0 * h):int(y1 * h), int(x0 * w):int(x1 * w)].astype(int)


def _pole_pixels(view: np.ndarray) -> np.ndarray:
    """Where the pole's colour is (lines are drawn unshaded: within 30 per channel)."""
    from gsmpc.logs.scene import COLORS

    pole = np.array([round(255 * c) for c in COLORS["pole"]])
    return np.abs(view - pole).max(axis=2) < 30


def _framing(view: np.ndarray) -> list[str]:
    """What is wrong with how a case's 3D view frames its pole (an empty list: nothing). The pole
    (1 m) is drawn, wholly inside the view (its pixels keep off the view's border), long enough to
    see (a fifth of the view's height or more) and thin (its rows at most 4 % of the view's width;
    the old view, 0.36 m from the cart, drew it as a bar 12 % wide and cut at the top)."""
    h, w, _ = view.shape
    pole = _pole_pixels(view)
    if pole.sum() < 100:
        return [f"no pole drawn ({pole.sum()} pixels of its colour)"]
    ys, xs = np.nonzero(pole)
    problems = []
    if ys.min() < 3 or xs.min() < 3 or ys.max() > h - 4 or xs.max() > w - 4:
        problems.append(f"the pole reaches the view's border (rows {ys.min()}-{ys.max()} of {h}, "
                        f"columns {xs.min()}-{xs.max()} of {w})")
    if ys.max() - ys.min() < 0.2 * h:
        problems.append(f"the pole is {ys.max() - ys.min()} px high in a view {h} px high: too far away")
    rows = pole.sum(axis=1)
    width = float(np.median(rows[rows > 0]))
    if width > 0.04 * w:
        problems.append(f"the pole is {width:.0f} px thick in a view {w} px wide: a bar, too close")
    return problems


def _cart_a(view: np.ndarray) -> tuple[int, float]:
    """Case A's blue cart (shaded): its pixel count, and the mean row it is in."""
    r, g, b = (view[..., k] for k in range(3))
    blue = (b > r + 40) & (b > g + 10)
    ys, _ = np.nonzero(blue)
    return int(blue.sum()), float(ys.mean()) if len(ys) else float("nan")


NATIVE_ATTEMPTS = 3


def test_the_rrd_in_rerun_native_viewer_frames_cart_and_pole(short_run, tmp_path):
    run, video = short_run
    rrd = run / f"{SCENARIO}.rrd"
    # The viewer takes its screenshot after a few frames; on a loaded machine the recording may not
    # have been drawn yet (no pole at all), so such a screenshot is taken again, up to
    # NATIVE_ATTEMPTS times. A pole drawn in the wrong place is a failure at once.
    with _xvfb() as display:
        for _ in range(NATIVE_ATTEMPTS):
            img, renderer = _native_screenshot(rrd, display, tmp_path / "native.png", tmp_path)
            problems = {case: _framing(_native_view(img, case, video)) for case in NATIVE_VIEWS[video]}
            if not any(p.startswith("no pole drawn") for ps in problems.values() for p in ps):
                break
    keep = os.environ.get("GSMPC_SCREENSHOTS")
    if keep:
        Path(keep).mkdir(parents=True, exist_ok=True)
        shutil.copy(tmp_path / "native.png", Path(keep) / "rerun-native-viewer.png")
    assert not any(problems.values()), f"{renderer}: {problems}"
    # case A's cart (and its blue label) in view below the pole's top, and small: not filling the view
    view = _native_view(img, "A", video)
    blue, row = _cart_a(view)
    top = np.nonzero(_pole_pixels(view))[0].min()
    assert 0.005 * view[..., 0].size < blue < 0.1 * view[..., 0].size, (blue, view.shape)
    assert row > top, (row, top)
