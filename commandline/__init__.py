"""What every morduc command line shares, below both the server and the client.

``parser`` (an argparse parser whose usage errors are one line) and ``runtime`` (process-wide
settings a command makes before its work: OpenCV quiet, one BLAS thread, frame buffers kept).
Nothing here imports ``protocol``, ``server`` or ``client``.
"""
