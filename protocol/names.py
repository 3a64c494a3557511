"""The names of the HTTP headers the Morduc protocol and this project use, in one place.

In the manner of aiohttp's ``hdrs``: the server writes them and the client reads them from
here, so a name is spelt once. Header names compare case-insensitively on the wire.
"""

SERVER_HEADER = "Server"
"""Thesis 4.2: the odometry, ``Morduc/<TickCount>\\...`` (docs/protocol.md section 3)."""
DATA_HEADER = "Data"
"""Thesis 4.2: the LMS200's scan, ``Laser/<1>/.../<181>/``."""
RESOURCE_HEADER = "X-Morduc-Resource"
"""Ours: the resource a reply answers, its canonical name."""
MOTION_HEADER = "X-Morduc-Motion"
"""Ours: the safety gate's verdict on a move (``ok``, ``blocked``, ``refused <why>``)."""
TOKEN_HEADER = "X-Morduc-Token"
"""Ours: the token a move carries when the server asks for one."""
LASER_AGE_HEADER = "X-Laser-Age-Ms"
"""Ours: how old the reply's laser scan is, in whole milliseconds."""
LASER_STALE_HEADER = "X-Laser-Stale"
"""Ours: ``1`` when the laser scan is too old."""
STEREO_LASER_HEADER = "X-Stereo-Laser"
"""Ours: the stereo-derived scan in the ``Laser/.../`` form, next to the LMS200's ``Data``."""
PAGE_TOKEN_HEADER = "X-Teleguide-Token"
"""Ours: the token the teleguide console's page sends with each of its requests."""
ACCEL_EXPIRES = "X-Accel-Expires"
"""nginx's: how long its cache may keep a reply (``@1``: stale from the start)."""
ROBOT_HEADER = "X-Morduc-Robot"
"""Ours: the run of the robot server answering, drawn at its start (a restarted or another
robot sends another value; TickCount counts from that run's start)."""
