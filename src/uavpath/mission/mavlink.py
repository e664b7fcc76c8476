"""The MAVLink numbers uavpath writes and reads, once (MAV_CMD and MAV_FRAME, common.xml).

Reading takes many more commands (the loiters, the DO and CONDITION items: see
:mod:`uavpath.mission.read`); these are the ones both sides name.
"""

__all__ = [
    "CMD_NAV_WAYPOINT",
    "CMD_NAV_RETURN_TO_LAUNCH",
    "CMD_NAV_LAND",
    "CMD_NAV_TAKEOFF",
    "CMD_DO_CHANGE_SPEED",
    "FRAME_GLOBAL",
    "FRAME_MISSION",
    "FRAME_GLOBAL_RELATIVE_ALT",
]

CMD_NAV_WAYPOINT = 16
CMD_NAV_RETURN_TO_LAUNCH = 20
CMD_NAV_LAND = 21
CMD_NAV_TAKEOFF = 22
CMD_DO_CHANGE_SPEED = 178
#: Positions in WGS 84, altitudes above mean sea level.
FRAME_GLOBAL = 0
#: No position: the item's parameters are not coordinates.
FRAME_MISSION = 2
#: Positions in WGS 84, altitudes above home.
FRAME_GLOBAL_RELATIVE_ALT = 3
