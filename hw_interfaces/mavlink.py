"""The one import of pymavlink: MAVLink 2, dialect ardupilotmega, and the constants used here.

``MAVLINK20`` must be set before ``pymavlink.mavutil`` is first imported (the dialect is fixed
at import, REFERENCE §5); every module of this package imports pymavlink through this one.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as dialect  # noqa: E402

if os.environ.get("MAVLINK20") != "1":  # pragma: no cover - a user's environment forced v1
    raise ImportError("hw_interfaces needs MAVLink 2: unset MAVLINK20 or set it to 1")

mavutil.set_dialect("ardupilotmega")

MAV_TYPE_SUBMARINE = dialect.MAV_TYPE_SUBMARINE  # 12
MAV_TYPE_ONBOARD_CONTROLLER = dialect.MAV_TYPE_ONBOARD_CONTROLLER  # 18
MAV_AUTOPILOT_INVALID = dialect.MAV_AUTOPILOT_INVALID  # 8
MAV_AUTOPILOT_GENERIC = dialect.MAV_AUTOPILOT_GENERIC  # 0
MAV_STATE_STANDBY = dialect.MAV_STATE_STANDBY
MAV_STATE_ACTIVE = dialect.MAV_STATE_ACTIVE
MAV_STATE_CRITICAL = dialect.MAV_STATE_CRITICAL
MAV_MODE_FLAG_SAFETY_ARMED = dialect.MAV_MODE_FLAG_SAFETY_ARMED  # 128
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = dialect.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED  # 1
MAV_CMD_COMPONENT_ARM_DISARM = dialect.MAV_CMD_COMPONENT_ARM_DISARM  # 400
MAV_RESULT_ACCEPTED = dialect.MAV_RESULT_ACCEPTED
MAV_RESULT_DENIED = dialect.MAV_RESULT_DENIED
MAV_RESULT_TEMPORARILY_REJECTED = dialect.MAV_RESULT_TEMPORARILY_REJECTED
MAV_SEVERITY_CRITICAL = dialect.MAV_SEVERITY_CRITICAL
MAV_SEVERITY_WARNING = dialect.MAV_SEVERITY_WARNING
MAV_SEVERITY_INFO = dialect.MAV_SEVERITY_INFO
MAV_COMP_ID_ONBOARD_COMPUTER = dialect.MAV_COMP_ID_ONBOARD_COMPUTER  # 191

__all__ = ["dialect", "mavutil"]
