"""Real cameras through OpenCV: V4L2 devices and video files or image globs, looped."""

from __future__ import annotations

import glob
import logging
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt

from server.errors import DeviceError
from server.sources.base import CameraSource, StereoFrame

log = logging.getLogger(__name__)


def _as_bgr(image: npt.NDArray[np.uint8]) -> npt.NDArray[np.uint8]:
    if image.ndim == 2:
        return np.asarray(cv2.cvtColor(image, cv2.COLOR_GRAY2BGR), dtype=np.uint8)
    return image


class _Pacer:
    """Sleeps so that frames come at most ``fps`` per second."""

    def __init__(self, fps: float) -> None:
        self._period = 1.0 / fps
        self._next = time.monotonic()

    def wait(self) -> None:
        now = time.monotonic()
        if self._next > now:
            time.sleep(self._next - now)
        self._next = max(self._next + self._period, time.monotonic() - self._period)


class V4L2Camera(CameraSource):
    """``v4l2:N`` (one device giving left|right side by side) or ``v4l2:N,M`` (two eyes)."""

    def __init__(self, devices: list[int], fps: float = 30.0) -> None:
        if len(devices) not in (1, 2):
            raise DeviceError(f"v4l2 takes one or two device numbers, got {devices}")
        self.name = "v4l2:" + ",".join(map(str, devices))
        self._devices = devices
        self._fps = fps
        self._captures: list[cv2.VideoCapture] = []
        self._lock = threading.Lock()
        self._open()

    def _open(self) -> None:
        self._release()
        for device in self._devices:
            capture = cv2.VideoCapture(device, cv2.CAP_V4L2)
            if not capture.isOpened():
                self._release()
                raise DeviceError(f"camera /dev/video{device} cannot be opened")
            capture.set(cv2.CAP_PROP_FPS, self._fps)
            self._captures.append(capture)

    def _release(self) -> None:
        for capture in self._captures:
            capture.release()
        self._captures = []

    def read(self) -> StereoFrame:
        with self._lock:
            if not self._captures:
                self._open()
            if len(self._captures) == 2:
                # grab both, then retrieve: the two exposures are as close as V4L2 allows
                grabbed = [c.grab() for c in self._captures]
                frames = [
                    c.retrieve()[1] if g else None
                    for c, g in zip(self._captures, grabbed, strict=True)
                ]
            else:
                ok, frame = self._captures[0].read()
                frames = [frame if ok else None]
            stamp = time.monotonic()
            if any(f is None for f in frames):
                self._release()
                raise DeviceError(f"camera {self.name} gave no frame (device gone?)")
            eyes = [_as_bgr(np.asarray(f, dtype=np.uint8)) for f in frames]
            if len(eyes) == 2:
                height = min(e.shape[0] for e in eyes)
                image = np.hstack([e[:height] for e in eyes])
            else:
                image = eyes[0]
            return StereoFrame(image, stamp)

    def close(self) -> None:
        with self._lock:
            self._release()


class FileCamera(CameraSource):
    """``file:PATH``: a video file or an image glob (``'frames/*.jpg'``), looped at ``fps``.

    Each image (or video frame) is a side-by-side stereo frame. A file that vanishes makes
    ``read`` raise :class:`DeviceError`; it is picked up again when it returns.
    """

    def __init__(self, pattern: str, fps: float = 30.0) -> None:
        self.name = f"file:{pattern}"
        self._pattern = pattern
        self._pacer = _Pacer(fps)
        self._index = 0
        self._video: cv2.VideoCapture | None = None
        self._is_glob = any(c in pattern for c in "*?[")
        self._lock = threading.Lock()
        if not self._is_glob and not Path(pattern).is_file():
            raise DeviceError(f"camera file {pattern!r} not found")
        if self._is_glob and not glob.glob(pattern):
            raise DeviceError(f"camera glob {pattern!r} matches no file")

    def _next_image(self) -> npt.NDArray[np.uint8]:
        if self._is_glob:
            paths = sorted(glob.glob(self._pattern))
            if not paths:
                raise DeviceError(f"camera glob {self._pattern!r} matches no file")
            path = paths[self._index % len(paths)]
            self._index += 1
            image = cv2.imread(path, cv2.IMREAD_COLOR)
            if image is None:
                raise DeviceError(f"camera image {path!r} cannot be read")
            return np.asarray(image, dtype=np.uint8)
        if self._video is None:
            if not Path(self._pattern).is_file():
                raise DeviceError(f"camera file {self._pattern!r} not found")
            self._video = cv2.VideoCapture(self._pattern)
        ok, frame = self._video.read()
        if not ok:  # end of the video: loop
            self._video.release()
            self._video = None
            if not Path(self._pattern).is_file():
                raise DeviceError(f"camera file {self._pattern!r} not found")
            self._video = cv2.VideoCapture(self._pattern)
            ok, frame = self._video.read()
            if not ok:
                self._video.release()
                self._video = None
                raise DeviceError(f"camera file {self._pattern!r} has no readable frame")
        return _as_bgr(np.asarray(frame, dtype=np.uint8))

    def read(self) -> StereoFrame:
        with self._lock:
            self._pacer.wait()
            image = self._next_image()
            return StereoFrame(image, time.monotonic())

    def close(self) -> None:
        with self._lock:
            if self._video is not None:
                self._video.release()
                self._video = None
