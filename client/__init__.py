"""The headless teleguide client: fetch Morduc frames, fuse the laser onto them, write JPEGs."""
