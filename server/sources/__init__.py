"""The robot's sensors and drive behind small interfaces, chosen by URL-like strings."""
