"""The robot live in Foxglove: a Foxglove WebSocket server (``foxglove-sdk``) publishing the
bag's topics as the robot sends them, ``/diagnostics`` from its ``/status.json``, and
``/cmd_vel`` teleop turned into the robot's moves (docs/bags.md)."""
