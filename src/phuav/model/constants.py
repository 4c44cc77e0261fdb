"""Physical constants and stated bounds used across phuav, each defined once
(docs/model.md §1, §6)."""

from __future__ import annotations

__all__ = ["GRAVITY", "MAX_LATENCY"]

#: m/s², gravitational acceleration g.  The paper's gravity vector g ẑ_I points
#: *up* (inertial z up, docs/model.md §1): hovering needs the body force m (R^I_B)ᵀ g ẑ.
GRAVITY = 9.81

#: s, the longest sensing latency phuav accepts: the paper's loop has tens of
#: ms, and the delay buffer holds latency × control rate states per vehicle.
MAX_LATENCY = 1.0
