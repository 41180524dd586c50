"""The rendered video of a case (opt-in, ``--video``): the MJCF drawn by MuJoCo's offscreen renderer
from its ``track`` camera, H.264 in ``<out_dir>/<case>.mp4``.

A per-case sink. ``record()`` renders a frame whenever the row's sim time reaches the next frame
time (FRAME_RATE), from the row's x and theta set into the sink's own copy of the model (the
plant's state is not touched), and encodes it at once; ``finish()`` closes the MP4 under its
final name. The MCAP and Rerun sinks put the same frames into their logs, on their timelines:
``annexb_frames`` gives each frame's sim time and H.264 access unit in Annex B form (what
``foxglove.CompressedVideo`` carries), and the .rrd embeds the MP4 as ``rr.AssetVideo``.

Rendering is headless: through EGL (``libegl1`` with Mesa's ``libegl-mesa0``, software
rendering without a GPU) or OSMesa (``libosmesa6``). ``MUJOCO_GL=egl`` or ``osmesa`` picks one;
otherwise EGL is tried first. The encoder is PyAV's (FFmpeg in its wheels): ``libx264`` when the
wheel has it, else ``libopenh264``, else FFmpeg's own ``h264`` encoder name. Nothing here is
imported by a run without ``--video``.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from .files import WriteError, commit, discard, temp_path
from .records import CaseInfo

__all__ = ["VideoSink", "FrameRenderer", "VideoError", "check_video", "FRAME_RATE", "FRAME_SIZE", "CAMERA", "CRF",
           "H264_ENCODERS", "annexb_frames", "video_path", "gl_backends"]

#: Frames per second [1/s]. 25 divides the 50 Hz control rate, so every frame shows a row
#: exactly at its time (every second row); 25 fps is smooth for a cart moving < 5 m/s.
FRAME_RATE = 25
#: Width and height [px]: 640 x 360 (16:9) shows the cart, the 1 m pole and the floor's squares
#: clearly, and keeps software rendering near 10 ms a frame. At most the MJCF's offscreen
#: buffer (<visual><global offwidth offheight>, 1280 x 720).
FRAME_SIZE = (640, 360)
#: The MJCF camera the video is drawn from (models/cips.xml: it follows the cart).
CAMERA = "track"
#: x264's constant rate factor: 23 is its default, visually clean for flat shaded scenes.
CRF = 23
#: H.264 encoders, the first one the PyAV wheel has is used.
H264_ENCODERS = ("libx264", "libopenh264", "h264")
#: Key frame every this many frames (1 s at 25 fps): a seek in a viewer decodes at most 1 s.
GOP = FRAME_RATE


class VideoError(RuntimeError):
    """The video cannot be made here (no headless OpenGL, no H.264 encoder)."""


def video_path(out_dir: Path, case: str) -> Path:
    return Path(out_dir) / f"{case}.mp4"


def gl_backends() -> tuple[str, ...]:
    """The headless OpenGL backends to try, in order (MUJOCO_GL=egl or osmesa picks one)."""
    chosen = os.environ.get("MUJOCO_GL", "").strip().lower()
    return (chosen,) if chosen in ("egl", "osmesa") else ("egl", "osmesa")


def _gl_context(width: int, height: int):
    errors = []
    for name in gl_backends():
        try:
            if name == "egl":
                from mujoco.egl import GLContext
            else:
                from mujoco.osmesa import GLContext
            ctx = GLContext(width, height)
            ctx.make_current()
            return name, ctx
        except Exception as exc:  # a missing library shows up as ImportError, OSError, RuntimeError
            errors.append(f"{name}: {exc}")
    raise VideoError("no headless OpenGL for MuJoCo's renderer (" + "; ".join(errors) + "). Install EGL "
                     "(Debian: libegl1 libegl-mesa0) or OSMesa (libosmesa6), or set MUJOCO_GL=egl/osmesa")


class FrameRenderer:
    """Draws the cart-pole at a given (x, theta) from the MJCF's CAMERA into an RGB array."""

    def __init__(self, pole_half_length: float | None = None, size: tuple[int, int] = FRAME_SIZE,
                 camera: str = CAMERA) -> None:
        import mujoco

        from ..model.params import PARAMS
        from ..plant.mujoco import MujocoPlant

        params = PARAMS if pole_half_length is None else PARAMS.replace(l=float(pole_half_length))
        self._plant = MujocoPlant(params)  # the model, its pole drawn at length 2 l
        self.model, self.data = self._plant.model, self._plant.data
        self.width, self.height = map(int, size)
        vis = self.model.vis.global_
        if self.width > vis.offwidth or self.height > vis.offheight:
            raise VideoError(f"frame size {self.width} x {self.height} exceeds the MJCF's offscreen buffer "
                             f"{vis.offwidth} x {vis.offheight}")
        self.backend, self._ctx = _gl_context(self.width, self.height)
        self._mj = mujoco
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self.camera.fixedcamid = self.model.camera(camera).id
        self._opt = mujoco.MjvOption()
        self._scene = mujoco.MjvScene(self.model, maxgeom=100)
        self._con = mujoco.MjrContext(self.model, mujoco.mjtFontScale.mjFONTSCALE_150)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._con)
        self._rect = mujoco.MjrRect(0, 0, self.width, self.height)
        self._rgb = np.empty((self.height, self.width, 3), dtype=np.uint8)

    def render(self, x: float, theta: float, label: str = "") -> np.ndarray:
        """The frame at cart position x [m] and pole angle theta [rad]: (height, width, 3) uint8,
        row 0 at the top; ``label`` is written in the top left corner."""
        mj = self._mj
        self._ctx.make_current()
        self._plant.set_state((x, 0.0, theta, 0.0))
        mj.mj_kinematics(self.model, self.data)
        mj.mj_camlight(self.model, self.data)
        mj.mjv_updateScene(self.model, self.data, self._opt, None, self.camera, mj.mjtCatBit.mjCAT_ALL,
                           self._scene)
        mj.mjr_render(self._rect, self._scene, self._con)
        if label:
            mj.mjr_overlay(mj.mjtFont.mjFONT_NORMAL, mj.mjtGridPos.mjGRID_TOPLEFT, self._rect, label, "",
                           self._con)
        mj.mjr_readPixels(self._rgb, None, self._rect, self._con)
        return self._rgb[::-1].copy()

    def project(self, point) -> tuple[float, float]:
        """Pixel (column, row) of a world point [m] in the last rendered frame (row 0 at the top)."""
        d, m = self.data, self.model
        cam = self.camera.fixedcamid
        pos, rot = d.cam_xpos[cam], d.cam_xmat[cam].reshape(3, 3)  # columns: camera x, y, z in world
        p = rot.T @ (np.asarray(point, dtype=float) - pos)  # camera frame: looks along -z
        f = 0.5 * self.height / np.tan(np.deg2rad(m.cam_fovy[cam]) / 2)
        return 0.5 * self.width + f * p[0] / -p[2], 0.5 * self.height - f * p[1] / -p[2]

    def close(self) -> None:
        ctx, self._ctx = self._ctx, None
        if ctx is not None:
            self._con.free()
            ctx.free()


def check_video() -> None:
    """Raise VideoError, naming what to install, unless a video can be made here: PyAV with an
    H.264 encoder, and a headless OpenGL context (created and freed at once)."""
    try:
        import av  # noqa: F401
    except ImportError:
        raise VideoError("needs PyAV: pip install 'gsmpc[video]'") from None
    _encoder()
    _, ctx = _gl_context(16, 16)
    ctx.free()


def _encoder() -> str:
    import av

    for name in H264_ENCODERS:
        if name in av.codecs_available:
            return name
    raise VideoError(f"this PyAV has no H.264 encoder (looked for {', '.join(H264_ENCODERS)})")


class VideoSink:
    """The video of one case, ``<out_dir>/<case>.mp4`` (see the module docstring)."""

    @classmethod
    def for_run(cls, ctx) -> "VideoSink":
        return cls(ctx.out_dir)

    def __init__(self, out_dir: Path, *, rate: int = FRAME_RATE, size: tuple[int, int] = FRAME_SIZE) -> None:
        self.out_dir = Path(out_dir)
        self.rate, self.size = int(rate), tuple(map(int, size))
        self.frames = 0
        self.backend = ""  # the headless OpenGL used ("egl" or "osmesa"), once begun
        self.render_seconds = 0.0  # time spent rendering [s]
        self.encode_seconds = 0.0  # time spent encoding and writing [s]
        self._renderer: FrameRenderer | None = None
        self._container = None
        self._part: Path | None = None

    def begin(self, info: CaseInfo) -> None:
        import av

        self.info = info
        self.final_path = video_path(self.out_dir, info.case)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self._renderer = FrameRenderer(info.pole_half_length, self.size)
        self.backend = self._renderer.backend
        self._part = temp_path(self.final_path)
        self._container = av.open(str(self._part), mode="w", format="mp4")
        stream = self._container.add_stream(_encoder(), rate=self.rate)
        stream.width, stream.height = self.size
        stream.pix_fmt = "yuv420p"
        # no B-frames: every packet is one frame in display order, as foxglove.CompressedVideo
        # needs; a key frame every GOP frames
        stream.codec_context.max_b_frames = 0
        stream.codec_context.gop_size = GOP
        stream.options = {"crf": str(CRF), "preset": "veryfast", "bf": "0", "g": str(GOP)} \
            if stream.codec_context.name == "libx264" else {"bf": "0", "g": str(GOP)}
        self._stream = stream

    def record(self, row: dict[str, Any]) -> None:
        t = float(row["t"])
        if t * self.rate < self.frames - 1e-6:  # not yet the next frame's time
            return
        import av

        t0 = time.perf_counter()
        x, theta = float(row["x"]), float(row["theta"])
        if not (np.isfinite(x) and np.isfinite(theta)):
            x, theta = 0.0, 0.0
        rgb = self._renderer.render(x, theta, f"case {self.info.case}   t = {t:6.2f} s   x = {x:7.3f} m")
        t1 = time.perf_counter()
        frame = av.VideoFrame.from_ndarray(rgb, format="rgb24")
        frame.pts = self.frames
        self._container.mux(self._stream.encode(frame))
        self.frames += 1
        self.render_seconds += t1 - t0
        self.encode_seconds += time.perf_counter() - t1

    def event(self, t: float, text: str, level: str = "info") -> None:
        pass

    def finish(self, result: Any) -> list[Path]:
        t0 = time.perf_counter()
        try:
            self._container.mux(self._stream.encode(None))
            self._container.close()
        except BaseException as exc:
            self.abort()
            if isinstance(exc, (KeyboardInterrupt, SystemExit)):
                raise
            raise WriteError(f"could not write {self.final_path}: {exc}") from exc
        finally:
            self._close_renderer()
        self.encode_seconds += time.perf_counter() - t0
        if self.frames == 0:
            discard(self._part)
            return []
        return [commit(self._part, self.final_path, verify_mp4)]

    def abort(self) -> None:
        container, self._container = self._container, None
        if container is not None:
            try:
                container.close()
            except Exception:
                pass
        self._close_renderer()
        discard(self._part)

    def _close_renderer(self) -> None:
        r, self._renderer = self._renderer, None
        if r is not None:
            r.close()


def verify_mp4(path: Path) -> None:
    """Raise unless ``path`` opens as an MP4 with one H.264 video stream that has frames."""
    import av

    try:
        with av.open(str(path)) as c:
            (s,) = c.streams.video
            if s.codec_context.name != "h264" or not s.frames:
                raise WriteError(f"{path}: not an H.264 video with frames")
    except (av.FFmpegError, ValueError) as exc:
        raise WriteError(f"{path}: not a complete MP4 ({exc})") from exc


def _avcc_parameter_sets(extradata: bytes) -> list[bytes]:
    """The SPS and PPS NAL units of an avcC box (ISO 14496-15)."""
    sets = []
    n_sps = extradata[5] & 0x1F
    k = 6
    for _ in range(n_sps):
        size = int.from_bytes(extradata[k:k + 2], "big")
        sets.append(extradata[k + 2:k + 2 + size])
        k += 2 + size
    n_pps = extradata[k]
    k += 1
    for _ in range(n_pps):
        size = int.from_bytes(extradata[k:k + 2], "big")
        sets.append(extradata[k + 2:k + 2 + size])
        k += 2 + size
    return sets


def annexb_frames(path: Path) -> Iterator[tuple[float, bytes, bool]]:
    """(sim time [s], the frame's H.264 access unit in Annex B form, key frame) of every frame of
    an MP4 written by VideoSink, in order. Key frames carry the SPS and PPS first, so that a
    decoder can start at any of them (foxglove.CompressedVideo's rule)."""
    import av

    start = b"\x00\x00\x00\x01"
    with av.open(str(path)) as c:
        stream = c.streams.video[0]
        extradata = bytes(stream.codec_context.extradata or b"")
        avcc = extradata[:1] == b"\x01"
        params = b"".join(start + s for s in _avcc_parameter_sets(extradata)) if avcc else b""
        for packet in c.demux(stream):
            if packet.size == 0 or packet.pts is None:
                continue
            data = bytes(packet)
            if avcc:
                units, k = [], 0
                n = (extradata[4] & 0x03) + 1  # the NAL length field's size
                while k < len(data):
                    size = int.from_bytes(data[k:k + n], "big")
                    units.append(start + data[k + n:k + n + size])
                    k += n + size
                data = (params if packet.is_keyframe else b"") + b"".join(units)
            yield float(packet.pts * stream.time_base), data, bool(packet.is_keyframe)
