"""The simulated 3MORDUC: scenes as data, a differential-drive base, an LMS200 and a stereo head.

The embedded default behind every sensor: the server runs and is tested with no hardware,
and the stereo scan and the fusion get scenes whose truth is known.

    with open_sim("lab", seed=0) as rig:
        rig.drive.step(Move.FORWARD)
        frame = rig.camera.read()          # (480, 1280, 3) BGR, left|right
        scan = rig.laser.read().laser      # 181 samples in mm
"""

from server.sim.laser import LaserScanner, LaserSpec
from server.sim.render import CameraSpec, StereoRenderer
from server.sim.robot import Encoders, PlacementError, RobotSpec, SimRobot
from server.sim.scene import (
    Box,
    Pose,
    Scene,
    SceneError,
    TextureSpec,
    Wall,
    builtin_scene_names,
    load_scene,
    parse_scene,
)
from server.sim.sources import SimCamera, SimDrive, SimLaser, SimRig, open_sim

__all__ = [
    "Box",
    "CameraSpec",
    "Encoders",
    "LaserScanner",
    "LaserSpec",
    "PlacementError",
    "Pose",
    "RobotSpec",
    "Scene",
    "SceneError",
    "SimCamera",
    "SimDrive",
    "SimLaser",
    "SimRig",
    "SimRobot",
    "StereoRenderer",
    "TextureSpec",
    "Wall",
    "builtin_scene_names",
    "load_scene",
    "open_sim",
    "parse_scene",
]
