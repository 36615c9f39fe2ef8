"""Flapscope: stereo-vision measurement of helicopter rotor blade flap."""

__version__ = "0.1.0"
