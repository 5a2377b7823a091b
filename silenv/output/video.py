"""H.264 video files that browsers and players open, written whole or not at all.

The encoder is the ffmpeg binary that imageio-ffmpeg ships in its wheel (no system ffmpeg needed):
libx264, ``yuv420p`` pixels (what browsers decode), the index at the front of the file (``+faststart``)
so a page can start playing before the whole file has arrived. Frames are padded at the right and
bottom, by repeating their edge, to a multiple of 16 pixels: some decoders refuse other sizes.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from silenv.core.exceptions import OutputError
from silenv.output.files import atomic_path

__all__ = ["write_h264", "h264_writer"]

_BLOCK = 16


def _padded(frame: np.ndarray) -> np.ndarray:
    h, w = frame.shape[:2]
    pad = ((0, -h % _BLOCK), (0, -w % _BLOCK), (0, 0))
    return np.pad(frame, pad, mode="edge") if any(p[1] for p in pad) else frame


@contextmanager
def h264_writer(path: str | Path, shape: tuple[int, ...], fps: float) -> Iterator:
    """A function ``send(frame)`` that appends RGB ``uint8`` frames of ``shape`` (H, W, 3) to ``path``.

    The file appears at ``path`` when the block ends without an error; nothing does otherwise.
    """
    import imageio_ffmpeg

    if not (np.isfinite(fps) and fps > 0):
        raise OutputError(f"cannot write a video at {fps} frames per second; give a finite, positive frame rate")
    height, width = shape[0], shape[1]
    size = (width + (-width % _BLOCK), height + (-height % _BLOCK))
    path = Path(path)
    with atomic_path(path) as temp:
        writer = imageio_ffmpeg.write_frames(
            str(temp), size, fps=float(fps), codec="libx264", pix_fmt_in="rgb24", pix_fmt_out="yuv420p",
            quality=None, macro_block_size=_BLOCK, ffmpeg_log_level="error",
            output_params=["-crf", "18", "-preset", "fast", "-movflags", "+faststart", "-f", "mp4"],
        )
        try:
            writer.send(None)  # start ffmpeg
        except (OSError, RuntimeError) as exc:
            raise OutputError(f"cannot start the video encoder for {path}: {exc}") from None

        def send(frame: np.ndarray) -> None:
            if frame.shape != tuple(shape) or frame.dtype != np.uint8:
                raise ValueError(f"video frames must be uint8 of shape {tuple(shape)}, got {frame.dtype} "
                                 f"{frame.shape}")
            writer.send(np.ascontiguousarray(_padded(frame)))

        try:
            yield send
        except BaseException:
            writer.close()
            raise
        try:
            writer.close()
        except (OSError, RuntimeError) as exc:
            raise OutputError(f"the video encoder failed writing {path}: {exc}") from None


def write_h264(path: str | Path, frames: Iterable[np.ndarray], fps: float) -> Path:
    """Write RGB ``uint8`` frames (all of one shape) to an H.264 ``.mp4`` at ``fps``; returns ``path``."""
    iterator = iter(frames)
    try:
        first = next(iterator)
    except StopIteration:
        raise OutputError(f"no frames to write to {path}") from None
    with h264_writer(path, first.shape, fps) as send:
        send(first)
        for frame in iterator:
            send(frame)
    return Path(path)
