"""The SICK LMS200's serial protocol, sans-IO: no port, thread or clock of its own.

``telegram`` (the frame, its codes, the host's requests), ``crc`` (the CRC-16), ``replies``
(what the scanner answers), ``reader`` (the resynchronising stream reader) and ``session``
(the host's side of the line: the command in flight and the scans). The driver in
``server.lms200`` and its emulator both speak through these.
"""
