"""Calibration, marker detection, stereo matching and triangulation."""
