"""The hub frame, flap and lead-lag from 3D marker points."""
