"""Process-wide settings a command makes before its work: OpenCV's log quiet, numpy's BLAS on
one thread, freed frame buffers kept for the next frame."""

from __future__ import annotations

import ctypes
import os
import sys


def quiet_opencv(verbose: bool = False) -> None:
    """Silence OpenCV's own log lines (``[ WARN:0@0.7] ... can't open camera by index``):
    our one-line errors say what went wrong. ``verbose`` leaves them on."""
    if verbose:
        return
    os.environ.setdefault("OPENCV_LOG_LEVEL", "SILENT")  # what cv2's import itself logs
    import cv2

    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)


def one_blas_thread() -> bool:
    """Run numpy's OpenBLAS on one thread; returns False if numpy was already loaded (it
    reads the setting once, when it loads), True otherwise. A setting in the environment
    is kept.

    The client's matrix products are a few hundred 3-vectors a frame: OpenBLAS's own
    threads bring nothing to them, and they spin after each product. On a 150-frame replay
    here they took 0.45 s of its 1.63 s of CPU, 0.08 s of it at numpy's import.
    """
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    return "numpy" not in sys.modules


_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
"""glibc's ``mallopt`` parameters (``malloc.h``)."""
FRAME_BUFFER_BYTES = 32 * 1024 * 1024
"""Allocations up to this size come from the heap and freed ones stay there: a 1280x960
stereo frame is 7.4 MB. It is glibc's own ceiling for the mmap threshold on 64-bit."""


def keep_frame_buffers() -> bool:
    """Keep freed image buffers in the process for the next frame, where the C library has
    ``mallopt`` (glibc); returns whether it did.

    glibc starts by mapping each buffer over 128 KiB afresh and handing it back when freed,
    and moves its thresholds by what the process happens to free; in the client they stay
    where every frame's decode, copies and encode fault their pages in again. With both
    thresholds set, freed buffers are reused; the process keeps up to
    ``2 * FRAME_BUFFER_BYTES`` of freed memory at the top of its heap. Kept for the client's
    figure that shows it: a replay's CPU and page faults (bench/bench_tunings.py); the
    server's capture loop faults no pages in without it, so the server does not call it.
    """
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (AttributeError, OSError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    mapped = mallopt(_M_MMAP_THRESHOLD, FRAME_BUFFER_BYTES)
    trimmed = mallopt(_M_TRIM_THRESHOLD, 2 * FRAME_BUFFER_BYTES)
    return bool(mapped and trimmed)
