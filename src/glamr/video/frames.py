"""Video frames through PyAV: stream info, decoding to RGB arrays, and mp4 writing.

Frames are ``(H, W, 3)`` uint8 RGB, indexed ``0 .. F-1`` in decoding order; the frame rate is the stream's
average rate (``23.976`` for an NTSC clip). Anything PyAV / FFmpeg cannot open or decode is a
:class:`~glamr.utils.errors.UserError` naming the file.
"""
from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

from ..utils.errors import UserError

__all__ = ["VideoInfo", "probe_video", "iter_frames", "read_frames", "VideoWriter"]


@dataclass
class VideoInfo:
    path: str
    fps: float
    width: int
    height: int
    num_frames: int  # frames actually decoded (the container's count may be missing or wrong)

    @property
    def image_size(self) -> tuple[int, int]:
        return self.width, self.height


def _open(path: str | os.PathLike):
    import av

    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: no such video file")
    try:
        container = av.open(str(path))
    except Exception as e:  # noqa: BLE001 - FFmpeg's errors differ by container; all are the user's file
        raise UserError(f"{path}: not a readable video ({type(e).__name__}: {e})") from None
    if not container.streams.video:
        container.close()
        raise UserError(f"{path}: has no video stream")
    return container


def _fps(stream) -> float:
    rate = stream.average_rate or stream.guessed_rate or stream.base_rate
    fps = float(rate) if rate else 0.0
    return fps if fps > 0 else 30.0


def _decode(path: str | os.PathLike, rgb: bool, info_out: list | None) -> Iterator[np.ndarray | None]:
    """Decode the first video stream; yields RGB frames (``rgb``) or ``None`` per frame (counting only).

    A file that decodes no frame raises :class:`UserError`; a truncated one keeps the frames that decoded.
    ``info_out`` (a list) receives the :class:`VideoInfo` with the final frame count.
    """
    container = _open(path)
    n = 0
    try:
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        fps, w, h = _fps(stream), int(stream.width), int(stream.height)
        try:
            for frame in container.decode(stream):
                yield frame.to_ndarray(format="rgb24") if rgb else None
                n += 1
        except Exception as e:  # noqa: BLE001
            if n == 0:
                raise UserError(f"{path}: not a readable video ({type(e).__name__}: {e})") from None
    finally:
        container.close()
    if n == 0:
        raise UserError(f"{path}: the video stream has no decodable frames")
    if info_out is not None:
        info_out.append(VideoInfo(str(path), fps, w, h, n))


def iter_frames(path: str | os.PathLike, info_out: list | None = None) -> Iterator[np.ndarray]:
    """Yield every frame of the first video stream as ``(H, W, 3)`` uint8 RGB.

    ``info_out``: when a list is given, a :class:`VideoInfo` (with the final frame count) is appended
    once decoding finishes.
    """
    yield from _decode(path, True, info_out)


def probe_video(path: str | os.PathLike) -> VideoInfo:
    """Stream info; ``num_frames`` counts decoded frames (a full decode, no conversion to RGB)."""
    info: list = []
    for _ in _decode(path, False, info):
        pass
    return info[0]


def read_frames(path: str | os.PathLike) -> tuple[np.ndarray, VideoInfo]:
    """All frames ``(F, H, W, 3)`` uint8 and the :class:`VideoInfo` (for short clips and tests)."""
    info: list[VideoInfo] = []
    frames = np.stack(list(iter_frames(path, info)))
    return frames, info[0]


class VideoWriter:
    """Write RGB frames to an mp4 (H.264 where this FFmpeg build has it, else MPEG-4 part 2), atomically.

    Usage: ``with VideoWriter(path, fps) as w: w.write(frame)``; the file appears only when the block ends
    without an error. Odd frame sizes are padded by one pixel (yuv420p needs even sizes).
    """

    def __init__(self, path: str | os.PathLike, fps: float, crf: int = 23) -> None:
        self.path = Path(path)
        self.fps = float(fps)
        self.crf = crf
        self._tmp = Path()
        self._container = None
        self._stream = None
        self._size: tuple[int, int] | None = None

    def __enter__(self) -> "VideoWriter":
        import av

        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=".mp4", dir=self.path.parent)
        from ..utils.io import file_mode

        os.fchmod(fd, file_mode())  # the umask's mode, not mkstemp's 0600
        os.close(fd)
        self._tmp = Path(tmp)
        self._container = av.open(str(self._tmp), mode="w", format="mp4")
        return self

    def _open_stream(self, w: int, h: int) -> None:
        from fractions import Fraction

        rate = Fraction(self.fps).limit_denominator(1001)
        for codec, opts in (("libx264", {"crf": str(self.crf), "preset": "veryfast"}), ("h264", {}),
                            ("mpeg4", {"qscale": "3"})):
            try:
                stream = self._container.add_stream(codec, rate=rate)
            except Exception:  # noqa: BLE001 - codec not in this FFmpeg build
                continue
            stream.width, stream.height, stream.pix_fmt = w, h, "yuv420p"
            stream.options = opts
            self._stream = stream
            return
        raise UserError("this FFmpeg build has no H.264 or MPEG-4 encoder")

    def write(self, frame: np.ndarray) -> None:
        """Append one ``(H, W, 3)`` uint8 RGB frame (every frame must have the first one's size)."""
        import av

        frame = np.ascontiguousarray(frame, dtype=np.uint8)
        h, w = frame.shape[:2]
        if self._size is None:
            self._size = (w + w % 2, h + h % 2)
            self._open_stream(*self._size)
        W, H = self._size
        if (w, h) != (W, H):
            pad = np.zeros((H, W, 3), np.uint8)
            pad[: min(h, H), : min(w, W)] = frame[:H, :W]
            frame = pad
        for packet in self._stream.encode(av.VideoFrame.from_ndarray(frame, format="rgb24")):
            self._container.mux(packet)

    def __exit__(self, exc_type, exc, tb) -> bool:
        try:
            if self._stream is not None and exc_type is None:
                for packet in self._stream.encode():
                    self._container.mux(packet)
            self._container.close()
            if exc_type is None:
                if self._stream is None:
                    raise UserError(f"{self.path}: no frames to write")
                os.replace(self._tmp, self.path)
        finally:
            if self._tmp.exists():
                self._tmp.unlink()
        return False
