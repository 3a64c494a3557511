"""MJPEG over HTTP (``multipart/x-mixed-replace``): the boundary and the bytes of each part.

Both the server's ``/stream.mjpg`` and the client's re-server write a stream as
:func:`stream_start` once, then :func:`stream_part` per frame. Each part ends with the next
boundary, so a browser knows the frame is whole and shows it at once instead of waiting for
the following frame.
"""

BOUNDARY = "morducframe"
CONTENT_TYPE = f"multipart/x-mixed-replace; boundary={BOUNDARY}"
"""The ``Content-Type`` of a stream."""
_DELIMITER = f"--{BOUNDARY}\r\n".encode("ascii")


def stream_start() -> bytes:
    """The bytes a stream opens with: the first boundary.

    >>> stream_start()
    b'--morducframe\\r\\n'
    """
    return _DELIMITER


def stream_part(jpeg: bytes) -> bytes:
    """One frame's part: its headers, the JPEG, then the boundary that closes it.

    >>> stream_part(b"jpeg").split(b"\\r\\n")
    [b'Content-Type: image/jpeg', b'Content-Length: 4', b'', b'jpeg', b'--morducframe', b'']
    """
    head = f"Content-Type: image/jpeg\r\nContent-Length: {len(jpeg)}\r\n\r\n".encode("ascii")
    return b"".join((head, jpeg, b"\r\n", _DELIMITER))  # one copy of the frame, not three
