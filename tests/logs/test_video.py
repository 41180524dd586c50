"""The rendered video (--video): a frame shows the cart where x says and the pole at theta; the
MP4, the MCAP /video channel and the .rrd's video hold the same frames at their sim times."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from fakes import EVENTS, fake_info, fake_rows

pytestmark = pytest.mark.viewer

START_NS = 1_750_000_000_000_000_000


def _renderer():
    from gsmpc.logs.video import FrameRenderer, VideoError

    try:
        return FrameRenderer(0.5)
    except VideoError as exc:
        pytest.skip(f"no headless OpenGL here: {exc}")


@pytest.fixture(scope="module")
def renderer():
    r = _renderer()
    yield r
    r.close()


def _mask_centroid(mask: np.ndarray) -> tuple[float, float]:
    rows, cols = np.nonzero(mask)
    assert rows.size > 30, "the object is not in the frame"
    return float(cols.mean()), float(rows.mean())


def _cart_mask(img: np.ndarray) -> np.ndarray:
    r, g, b = (img[..., k].astype(int) for k in range(3))
    return (b > 120) & (b > r + 60) & (b > g + 20)  # the cart's blue (0.2, 0.45, 0.8)


def _bob_mask(img: np.ndarray) -> np.ndarray:
    r, g, b = (img[..., k].astype(int) for k in range(3))
    return (r > 150) & (g > 110) & (b < 90) & (r - g < 70)  # the bob's yellow (0.9, 0.75, 0.2)


@pytest.mark.parametrize("x, theta", [(0.0, 0.0), (1.3, 0.3), (-7.45, -0.25)])
def test_a_frame_shows_the_cart_at_x_and_the_pole_at_theta(renderer, x, theta):
    img = renderer.render(x, theta, f"x = {x:g} m   theta = {theta:g} rad")
    keep = os.environ.get("GSMPC_SCREENSHOTS")
    if keep and x == 1.3:
        from PIL import Image

        Path(keep).mkdir(parents=True, exist_ok=True)
        Image.fromarray(img).save(Path(keep) / "video-frame.png")
    assert img.shape == (renderer.height, renderer.width, 3) and img.dtype == np.uint8
    assert img.std() > 10 and len(np.unique(img.reshape(-1, 3), axis=0)) > 50  # not blank
    # the cart's pixels sit where its centre (x, 0, 0) projects through the camera
    cu, cv = _mask_centroid(_cart_mask(img))
    pu, pv = renderer.project((x, 0.0, 0.0))
    assert abs(cu - pu) < 4 and abs(cv - pv) < 6, ((cu, cv), (pu, pv))
    # and the point mass at (x - l sin theta, 0, l cos theta): theta > 0 leans to -x
    bu, bv = _mask_centroid(_bob_mask(img))
    qu, qv = renderer.project((x - 0.5 * math.sin(theta), 0.0, 0.5 * math.cos(theta)))
    assert abs(bu - qu) < 4 and abs(bv - qv) < 4, ((bu, bv), (qu, qv))


def test_the_floor_moves_past_the_followed_cart(renderer):
    """The camera follows the cart, so x shows in the floor behind it: the frames at x and
    x + 0.5 m (half a floor square) differ there, those at x and x + 2 m (a whole checker
    period) do not."""
    a, b, c = (renderer.render(x, 0.0).astype(int) for x in (0.2, 0.7, 2.2))
    floor = slice(int(0.8 * renderer.height), None)
    assert np.abs(a[floor] - b[floor]).mean() > 3
    assert np.abs(a[floor] - c[floor]).mean() < 1


def _case_result(out: Path, rows: list[dict], files: list[Path]):
    names = list(rows[0])
    trace = {n: np.array([r[n] for r in rows]) for n in names}
    return SimpleNamespace(info=fake_info("A", start_time_ns=START_NS), trace=trace,
                           events=[(t, text) for t, text, _ in EVENTS], metrics={"rmse_x": 0.1},
                           interrupted=False, files=files)


@pytest.fixture(scope="module")
def case_with_video(tmp_path_factory):
    from gsmpc.logs.video import VideoError, VideoSink

    out = tmp_path_factory.mktemp("video")
    rows = fake_rows(100)  # 2 s at 50 Hz: 50 frames at 25 fps
    sink = VideoSink(out)
    try:
        sink.begin(fake_info("A", start_time_ns=START_NS))
    except VideoError as exc:
        pytest.skip(f"no headless OpenGL here: {exc}")
    for row in rows:
        sink.record(row)
    files = sink.finish(SimpleNamespace())
    return out, rows, files, sink


def test_the_mp4_has_a_frame_per_period(case_with_video):
    import av

    from gsmpc.logs.video import FRAME_RATE, FRAME_SIZE, annexb_frames

    out, rows, files, sink = case_with_video
    assert files == [out / "A.mp4"] and not list(out.glob("*.part"))
    n = math.floor(rows[-1]["t"] * FRAME_RATE + 1e-9) + 1  # frames at t = 0, 1/rate, ... <= the last row
    assert sink.frames == n
    with av.open(str(files[0])) as c:
        s = c.streams.video[0]
        assert (s.codec_context.name, s.width, s.height) == ("h264", *FRAME_SIZE)
        frames = [f.to_ndarray(format="rgb24") for f in c.decode(s)]
    assert len(frames) == n
    # the decoded first frame shows the cart where row 0's x puts it (x = 0: the image centre)
    cu, _ = _mask_centroid(_cart_mask(frames[0]))
    assert abs(cu - FRAME_SIZE[0] / 2) < 4
    units = list(annexb_frames(files[0]))
    assert [round(t * FRAME_RATE) for t, _, _ in units] == list(range(n))
    assert units[0][2] and units[0][1].startswith(b"\x00\x00\x00\x01")
    assert units[0][1][4] & 0x1F == 7  # a key frame starts with its SPS (NAL type 7)
    assert not any(key for _, _, key in units[1:FRAME_RATE])  # one key frame per second


def test_the_mcap_carries_the_frames_as_compressed_video(case_with_video, tmp_path):
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    from gsmpc.logs.mcap_sink import McapSink
    from gsmpc.logs.video import FRAME_RATE

    out, rows, files, sink = case_with_video
    mcap = McapSink(tmp_path)
    mcap.begin(fake_info("A", start_time_ns=START_NS))
    for row in rows:
        mcap.record(row)
    mcap.finish(_case_result(tmp_path, rows, files))
    with open(tmp_path / "A.mcap", "rb") as f:
        msgs = list(make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(topics=["/video"]))
    assert len(msgs) == sink.frames
    for k, (schema, ch, m, v) in enumerate(msgs):
        assert schema.name == "foxglove.CompressedVideo" and v.format == "h264"
        assert m.log_time == START_NS + round(k / FRAME_RATE * 1e9)
        assert v.timestamp.seconds * 10**9 + v.timestamp.nanos == m.log_time
        assert v.data.startswith(b"\x00\x00\x00\x01")


def test_the_rrd_carries_the_video_on_sim_time(case_with_video, tmp_path):
    import rerun.chunk as rrc

    from gsmpc.logs.rerun_sink import RerunRecorder, replay

    out, rows, files, sink = case_with_video
    rec = RerunRecorder(tmp_path / "s.rrd", "fake_xd40")
    replay(rec, _case_result(tmp_path, rows, files))
    rec.close()
    chunks = rrc.RrdReader(tmp_path / "s.rrd").stream().to_chunks()
    video = [c for c in chunks if c.entity_path == "/video/A"]
    assert any(c.is_static for c in video)
    temporal = [c for c in video if not c.is_static]
    n = sum(c.num_rows for c in temporal)
    assert n == sink.frames
    bp = json.dumps([str(b) for b in rrc.RrdReader(tmp_path / "s.rrd").blueprints()])
    assert bp  # a blueprint came with it


def test_the_cli_switches_the_video_on_only_when_asked(tmp_path):
    from gsmpc.cli import parse_options

    _, opts, *_ = parse_options(["--scenario", "pulse_xd1", "--out", str(tmp_path), "--video"])
    assert "video" in opts.sinks and opts.sinks.index("video") < opts.sinks.index("mcap")
    _, opts, *_ = parse_options(["--scenario", "pulse_xd1", "--out", str(tmp_path)])
    assert "video" not in opts.sinks


def test_video_without_headless_opengl_is_a_clear_error(tmp_path, monkeypatch, capsys):
    import gsmpc.logs.video as video
    from gsmpc.cli import parse_options

    def no_gl(width, height):
        raise video.VideoError("no headless OpenGL for MuJoCo's renderer (egl: missing)")

    monkeypatch.setattr(video, "_gl_context", no_gl)
    with pytest.raises(SystemExit) as exc:
        parse_options(["--scenario", "pulse_xd1", "--out", str(tmp_path), "--video"])
    assert exc.value.code == 2
    assert "--video: no headless OpenGL" in capsys.readouterr().err
