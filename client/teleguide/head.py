"""The robot's stereo head as the console knows it: its camera model and the registration.

Learnt from the robot's ``/camera.json`` at the first frame of each robot run (or read once
from ``--camera-model FILE``), forgotten when the robot restarts or the URL changes.
"""

from __future__ import annotations

from collections.abc import Callable

from client.camera import KnownCamera, choose_registration
from client.config import UsageError
from client.fetch import camera_for
from client.rosbag import DriveBag
from client.teleguide.link import RobotLink
from client.teleguide.options import TeleguideConfig
from protocol.camera import StereoHeadModel

NOT_KNOWN = "not known yet"


class HeadCamera:
    """The head's camera model for ``camera`` registration, once the robot gave it."""

    def __init__(self, notice: Callable[[str], None], bag: DriveBag | None = None) -> None:
        self.notice = notice
        self.bag = bag
        self.model: StereoHeadModel | None = None
        self.registration = NOT_KNOWN
        """How the laser is registered on the image, in words."""
        self.asked = False
        """Whether this robot run's model was asked for."""

    def forget(self) -> None:
        """Another robot run: its model is asked for again at its first frame."""
        self.model = None
        self.asked = False
        self.registration = NOT_KNOWN

    async def learn(self, link: RobotLink, config: TeleguideConfig) -> str | None:
        """Ask ``link``'s robot for its model and say which registration it gives; what was
        wrong with the robot's ``/camera.json``, if anything (it is then not used)."""
        self.asked = True
        try:
            known = await camera_for(
                config.fusion,
                config.camera_model,
                link.base_url,
                config.retry_policy,
                config.max_json_bytes,
            )
        except UsageError as err:  # --camera-model FILE changed since start-up
            known = KnownCamera(None, str(err))
        self.model = known.model
        if self.bag is not None:
            self.bag.camera = known.model
        try:
            _, said = choose_registration(config.fusion, known, "teleguide")
        except UsageError as err:
            said = f"registration thesis: {err}"
        self.registration = said.removeprefix("morduc-client teleguide: ")
        self.notice(self.registration)
        return None if known.problem is None else str(known.problem)
