"""Lie groups: SE(3) and SO(3), batched (knows nothing of UAVs)."""
