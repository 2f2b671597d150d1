"""Swappable estimators behind one protocol: the MSCKF and the fixed-lag smoother (not built)."""
