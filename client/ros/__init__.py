"""The robot as ROS 2 messages: what a bag (``client.rosbag``) and the live Foxglove bridge
(``client.foxglove``) both publish, from the same replies, with the same topics and stamps.

``topics`` names every topic and its type, ``messages`` builds the ROS messages (rosbags'
typed dataclasses) and serialises them to CDR, ``clock`` stamps them from TickCount,
``odometry`` turns pose steps into a twist and an honest covariance, ``eyes`` cuts a
side-by-side JPEG into its eyes without re-encoding, and ``drive`` turns one drive (replies,
stereo scans, verdicts) into messages.
"""
