"""The teleguide console: drive the robot from a browser while watching the augmented view."""
