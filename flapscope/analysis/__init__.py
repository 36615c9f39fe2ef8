"""Flap mode fits, harmonic time laws, cyclic deltas and accuracy figures."""
