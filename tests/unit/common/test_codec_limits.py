"""Decompression bombs: a small payload must not make a receiver allocate a large array before it is
refused (PNG/JPEG dimensions read from their own headers, lz4/zlib blobs bounded by the format's ratio)."""

from __future__ import annotations

import json
import struct
import subprocess
import sys
import textwrap
import zlib

import cv2
import numpy as np
import pytest

from services.common.codec import CodecError, _PREFIX, decode, encode, image_size_px
from services.common.geometry import camera_pose
from services.common.messages import CameraInfo, Frame, Pose2D


def frame(width_px: int = 320, height_px: int = 240) -> Frame:
    cam = CameraInfo(width_px=width_px, height_px=height_px, fx_px=300.0, fy_px=300.0, cx_px=width_px / 2,
                     cy_px=height_px / 2)
    return Frame(episode_id="ep", step=0, robot="r0", camera=cam, pose=Pose2D(x_m=0, y_m=0, yaw_rad=0),
                 T_world_cam=camera_pose(0, 0, 0, 0.88).tolist(), camera_height_m=0.88)


def forged(msg: Frame, blobs: dict[str, tuple[str, bytes]]) -> bytes:
    """A payload whose array table declares the message's own shapes but carries other bytes."""
    h, w = msg.camera.height_px, msg.camera.width_px
    shapes = {"rgb": ("uint8", [h, w, 3]), "depth": ("uint16", [h, w])}
    metas = [{"name": n, "dtype": shapes[n][0], "shape": shapes[n][1], "encoding": enc, "nbytes": len(b)}
             for n, (enc, b) in blobs.items()]
    head = json.dumps({"type": "Frame", "header": msg.model_dump(mode="json"), "arrays": metas}).encode()
    return b"".join([_PREFIX.pack(b"CNAV", 1, len(head)), head, *(b for _, b in blobs.values())])


def black_png(width_px: int, height_px: int) -> bytes:
    """An RGB PNG of black pixels built row by row (never the whole image in memory)."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
    z, row, idat = zlib.compressobj(9), bytes(1 + 3 * width_px), []
    for _ in range(height_px):
        idat.append(z.compress(row))
    idat.append(z.flush())
    ihdr = struct.pack(">IIBBBBB", width_px, height_px, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", b"".join(idat)) + chunk(b"IEND", b"")


def test_images_say_their_size_in_their_headers() -> None:
    img = np.zeros((37, 53, 3), np.uint8)
    for ext, enc, flags in ((".png", "png", []), (".jpg", "jpeg", []),
                            (".jpg", "jpeg", [cv2.IMWRITE_JPEG_PROGRESSIVE, 1])):
        ok, buf = cv2.imencode(ext, img, flags)
        assert ok and image_size_px(buf.tobytes(), enc) == (37, 53)
    ok, buf = cv2.imencode(".png", np.zeros((9, 700), np.uint16))
    assert image_size_px(buf.tobytes(), "png") == (9, 700)
    for bad, enc in ((b"\x89PNG\r\n\x1a\n" + bytes(8), "png"), (b"\xff\xd8\xff\xda\x00\x02", "jpeg"), (b"GIF8", "jpeg")):
        with pytest.raises(CodecError, match="corrupt"):
            image_size_px(bad, enc)


def test_an_image_larger_than_declared_is_refused_unread(monkeypatch) -> None:
    msg = frame()
    depth = encode(msg, {"rgb": np.zeros((240, 320, 3), np.uint8), "depth": np.zeros((240, 320), np.uint16)})
    assert decode(depth, Frame)[1]["rgb"].shape == (240, 320, 3)       # the honest payload still decodes
    ok, big = cv2.imencode(".png", np.zeros((480, 640, 3), np.uint8))
    ok2, dep = cv2.imencode(".png", np.zeros((240, 320), np.uint16))
    payload = forged(msg, {"rgb": ("png", big.tobytes()), "depth": ("png", dep.tobytes())})
    calls = []
    monkeypatch.setattr(cv2, "imdecode", lambda *a: calls.append(a) or None)
    with pytest.raises(CodecError, match=r"png is 480x640 px .* header says 240x320"):
        decode(payload, Frame)
    assert calls == []                 # refused before OpenCV saw a byte


def test_a_compressed_blob_too_short_for_its_shape_is_refused() -> None:
    msg = frame()
    for enc in ("lz4", "zlib"):
        payload = forged(msg, {"rgb": ("raw", bytes(240 * 320 * 3)), "depth": (enc, bytes(100))})
        with pytest.raises(CodecError, match=f"100 bytes of {enc} cannot inflate"):
            decode(payload, Frame)


BOMB_PROBE = textwrap.dedent("""
    import resource, sys, time
    sys.path[:0] = {paths!r}
    from tests.unit.common.test_codec_limits import black_png, forged, frame
    from services.common.codec import CodecError, decode
    from services.common.messages import Frame
    import cv2, numpy
    payload = forged(frame(), {{"rgb": ("png", black_png(12000, 12000)), "depth": ("raw", bytes(240 * 320 * 2))}})
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0 = time.process_time()
    try:
        decode(payload, Frame)
    except CodecError as exc:
        print(len(payload), (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) // 1024,
              round(time.process_time() - t0, 3), exc)
""")


def test_a_png_bomb_costs_the_receiver_no_memory() -> None:
    """In a fresh process: a 12000x12000 black PNG declared as a 320x240 frame's colour image (about 0.4 MB;
    decoded it is 432 MB): peak RSS may not grow by more than 32 MB before the refusal (the CPU seconds are
    printed on failure). (An lz4 blob's declared size is bounded before the allocation, above; an
    allocation that is never written does not show in RSS, so RSS cannot tell that case.)"""
    paths = [p for p in sys.path if p]
    done = subprocess.run([sys.executable, "-c", BOMB_PROBE.format(paths=paths)], capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    size_b, grown_mb, cpu_s, why = done.stdout.split(" ", 3)
    assert int(grown_mb) < 32, f"{size_b} B payload: peak RSS +{grown_mb} MB, {cpu_s} s CPU: {why}"
    assert "png is 12000x12000" in why, why
