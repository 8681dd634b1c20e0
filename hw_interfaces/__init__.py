"""The vehicle over MAVLink (pymavlink): boards, heartbeats, failsafes, signing.

This package will implement :class:`iauv_toolbox.interfaces.VehicleInterface` against the
vehicle's thruster and sensor boards. It holds no code yet: the MAVLink back end is not
part of the current issues, and nothing here pretends otherwise.
"""
