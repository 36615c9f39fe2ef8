"""The synthetic rig: renders campaigns of stereo images with their ground truth."""
