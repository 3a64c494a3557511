"""The stereo-derived laser scan (seed 000): calibration, ROI block matching, a laser source."""
