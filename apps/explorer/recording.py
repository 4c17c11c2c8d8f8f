"""Recordings of the last N seconds: the live loop keeps robot *states* (qpos per lane) at a fixed simulated frame
rate, and a recording renders them headlessly on demand.

Keeping states instead of images costs ~100 bytes a frame rather than 900 kB, so the buffer can always be on, and
the video has an exact frame count (seconds * fps of *simulated* time) whatever the live render rate was.
"""

from __future__ import annotations

import collections
import os
import threading
from pathlib import Path

import imageio_ffmpeg
import numpy as np
from PIL import Image

from legged_cmorl.io import atomic_write_with

VIDEO_SUFFIXES = (".mp4", ".gif")


class StateBuffer:
    """Thread-safe ring of (sim_time, qpos [lanes, nq]) sampled every 1/fps of simulated time."""

    def __init__(self, seconds: float = 10.0, fps: int = 30) -> None:
        if fps <= 0 or seconds <= 0:
            raise ValueError(f"recording: expected fps > 0 and seconds > 0, got fps={fps}, seconds={seconds}")
        self.fps, self.seconds = int(fps), float(seconds)
        self._frames: collections.deque = collections.deque(maxlen=int(round(seconds * fps)))
        self._lock = threading.Lock()
        self._next_time = 0.0

    def offer(self, sim_time: float, qpos: np.ndarray) -> None:
        """Keep the state if a frame is due at `sim_time` (call it every control step)."""
        with self._lock:
            if sim_time + 1e-9 >= self._next_time:
                self._frames.append(np.array(qpos, dtype=np.float64, copy=True))
                self._next_time = max(self._next_time + 1.0 / self.fps, sim_time)

    def clear(self) -> None:
        with self._lock:
            self._frames.clear()
            self._next_time = 0.0

    def last(self, seconds: float) -> list[np.ndarray]:
        with self._lock:
            count = min(len(self._frames), int(round(seconds * self.fps)))
            return list(self._frames)[len(self._frames) - count:]

    def __len__(self) -> int:
        return len(self._frames)


def write_video(path: str | os.PathLike, frames: list[np.ndarray], fps: int) -> Path:
    """Write RGB frames as MP4 (H.264 via imageio-ffmpeg, full size) or GIF (half size), atomically; the suffix picks
    the format."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in VIDEO_SUFFIXES:
        raise ValueError(f"recording path: expected a name ending in {' or '.join(VIDEO_SUFFIXES)}, got {path.name!r}")
    if not frames:
        raise ValueError("recording: no frames yet (the simulation has not run)")

    height, width = frames[0].shape[:2]

    def writer(tmp: Path) -> None:
        # The temporary file has no video suffix, so the container is named explicitly for both formats.
        if suffix == ".mp4":
            out = imageio_ffmpeg.write_frames(str(tmp), (width, height), fps=fps, codec="libx264",
                                              pix_fmt_out="yuv420p", macro_block_size=2,
                                              output_params=["-f", "mp4", "-preset", "veryfast"])
            out.send(None)
            for frame in frames:
                out.send(np.ascontiguousarray(frame[:, :, :3], dtype=np.uint8))
            out.close()
        else:
            # Half size and a fast octree palette: full-size median-cut quantisation costs ~0.3 s a frame on a CPU.
            images = [Image.fromarray(np.asarray(f[::2, ::2, :3], dtype=np.uint8)).quantize(
                colors=255, method=Image.Quantize.FASTOCTREE) for f in frames]
            # GIF delays are whole centiseconds: spread the rounding so the total length stays len/fps.
            ends = np.round(np.arange(1, len(images) + 1) * 100.0 / fps) * 10
            durations = np.diff(np.concatenate([[0.0], ends])).astype(int).tolist()
            images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:], duration=durations, loop=0)

    atomic_write_with(path, writer)
    return path
