"""Bridges to the tools of the field, above the simulator and below the
application: :mod:`phuav.bridges.px4` (also ``phuav.px4``: PX4's airframe,
frames and setpoint units) and :mod:`phuav.bridges.ros` (ROS 2 bags)."""
