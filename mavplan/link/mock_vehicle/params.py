"""The mock vehicle's parameters: the defaults real ArduPlane SITL and PX4 SIH (tuned airframe 10046) report.

Read on the real simulators (ArduPlane V4.7.0-dev with plane.parm, PX4
v1.17-dev airframe 10046) with PARAM_REQUEST_READ.  Only what a mission
flight depends on is modelled; the flight model reads these live, so a
PARAM_SET changes how the mock flies (e.g. ``WP_RADIUS``, ``AIRSPEED_MIN``,
``SIM_WIND_SPD``).  PX4 sends integer parameters bit-for-bit in the float
field (MAV_PARAM_TYPE_INT32, as its SITL does: MIS_TKO_LAND_REQ 2 arrives as
2.8e-45); ArduPilot sends every value as a plain float.
"""

from __future__ import annotations

import struct

from mavplan.link.connection import mavlink  # first: forces MAVLink 2
from mavplan.mission.items import Firmware

_REAL = mavlink.MAV_PARAM_TYPE_REAL32
_INT = mavlink.MAV_PARAM_TYPE_INT32

#: name -> (default, MAV_PARAM_TYPE)
ARDUPILOT_DEFAULTS: dict[str, tuple[float, int]] = {
    "AIRSPEED_MIN": (10.0, _REAL), "AIRSPEED_MAX": (30.0, _REAL), "AIRSPEED_CRUISE": (22.0, _REAL),
    "WP_RADIUS": (50.0, _REAL), "WP_LOITER_RAD": (80.0, _REAL), "WP_MAX_RADIUS": (0.0, _REAL),
    "ROLL_LIMIT_DEG": (65.0, _REAL), "PTCH_LIM_MAX_DEG": (25.0, _REAL), "PTCH_LIM_MIN_DEG": (-20.0, _REAL),
    "TECS_CLMB_MAX": (5.0, _REAL), "TECS_SINK_MAX": (5.0, _REAL), "NAVL1_PERIOD": (15.0, _REAL),
    "NAVL1_DAMPING": (0.75, _REAL), "NAVL1_XTRACK_I": (0.02, _REAL), "TKOFF_ALT": (50.0, _REAL), "RTL_ALTITUDE": (100.0, _REAL),
    "RTL_RADIUS": (0.0, _REAL), "ARMING_CHECK": (1.0, _REAL), "LOG_BITMASK": (65535.0, _REAL),
    "MIN_GNDSPD": (0.0, _REAL), "LAND_DISARMDELAY": (20.0, _REAL),
    "SIM_WIND_SPD": (0.0, _REAL), "SIM_WIND_DIR": (180.0, _REAL), "SIM_WIND_TURB": (0.0, _REAL),
    "SIM_WIND_T_ALT": (60.0, _REAL), "SIM_SPEEDUP": (1.0, _REAL), "SYSID_THISMAV": (1.0, _REAL),
    "FS_GCS_ENABL": (0.0, _REAL), "FS_SHORT_ACTN": (0.0, _REAL), "FS_LONG_ACTN": (0.0, _REAL),
    "FS_LONG_TIMEOUT": (5.0, _REAL), "SCR_ENABLE": (0.0, _REAL), "SCR_HEAP_SIZE": (204800.0, _REAL),
}
#: Parameters a firmware built without Lua scripting does not have.
SCRIPTING_PARAMETERS = ("SCR_ENABLE", "SCR_HEAP_SIZE")
PX4_DEFAULTS: dict[str, tuple[float, int]] = {
    "FW_AIRSPD_MIN": (10.0, _REAL), "FW_AIRSPD_TRIM": (15.0, _REAL), "FW_AIRSPD_MAX": (20.0, _REAL),
    "FW_AIRSPD_STALL": (7.0, _REAL), "NAV_ACC_RAD": (40.0, _REAL), "NAV_LOITER_RAD": (80.0, _REAL),
    "NAV_FW_ALT_RAD": (10.0, _REAL), "FW_R_LIM": (50.0, _REAL), "FW_P_LIM_MAX": (30.0, _REAL),
    "FW_P_LIM_MIN": (-30.0, _REAL), "FW_T_CLMB_MAX": (8.0, _REAL), "FW_T_SINK_MAX": (5.0, _REAL),
    "FW_T_SINK_MIN": (2.0, _REAL), "FW_T_SINK_R_SP": (2.0, _REAL), "FW_T_CLMB_R_SP": (3.0, _REAL),
    "NPFG_PERIOD": (10.0, _REAL), "MIS_TAKEOFF_ALT": (25.0, _REAL),
    "MIS_TKO_LAND_REQ": (2, _INT), "MIS_DIST_1WP": (10000.0, _REAL), "RTL_RETURN_ALT": (100.0, _REAL),
    "RTL_DESCEND_ALT": (100.0, _REAL), "COM_ARM_WO_GPS": (1, _INT), "COM_DISARM_LAND": (2.0, _REAL),
    "FW_LND_ANG": (5.0, _REAL), "MAV_SYS_ID": (1, _INT),
    "SIH_LOC_H0": (0.0, _REAL),  # the SIH's home altitude (m AMSL); the mock reports the one it flies from
    "NAV_DLL_ACT": (0, _INT), "COM_DL_LOSS_T": (10, _INT), "COM_DLL_EXCEPT": (0, _INT),
}


class Params:
    """One vehicle's parameter table (ordered, so PARAM_VALUE indices are stable)."""

    def __init__(self, firmware: Firmware, overrides: dict[str, float] | None = None, exclude: tuple[str, ...] = ()):
        self.firmware = firmware
        table = {k: v for k, v in (ARDUPILOT_DEFAULTS if firmware is Firmware.ARDUPILOT else PX4_DEFAULTS).items()
                 if k not in exclude}
        self._types = {name: kind for name, (_, kind) in table.items()}
        self._values = {name: float(value) for name, (value, _) in table.items()}
        self._names = list(table)
        for name, value in (overrides or {}).items():
            if name not in self._values:
                raise ValueError(f"parameter {name!r} is not modelled for {firmware.value}: one of {', '.join(self._names)}")
            self._values[name] = float(value)

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def __contains__(self, name: object) -> bool:
        return name in self._values

    @property
    def names(self) -> list[str]:
        return list(self._names)

    def add(self, name: str, default: float) -> bool:
        """A parameter a script creates (ArduPilot's ``param:add_param``): float, kept if it exists already."""
        if name not in self._values:
            self._values[name] = float(default)
            self._types[name] = _REAL
            self._names.append(name)
        return True

    def set(self, name: str, value: float) -> bool:
        """Set a known parameter (integers rounded); False if the name is unknown."""
        if name not in self._values:
            return False
        self._values[name] = float(round(value)) if self._types[name] == _INT else float(value)
        return True

    def decode(self, name: str, wire: float) -> float:
        """The value a PARAM_SET carries (PX4 integers come bit-for-bit in the float)."""
        if self.firmware is Firmware.PX4 and self._types.get(name) == _INT:
            return float(struct.unpack("<i", struct.pack("<f", wire))[0])
        return wire

    def message(self, name: str):
        """PARAM_VALUE for ``name``."""
        value, kind = self._values[name], self._types[name]
        if self.firmware is Firmware.PX4 and kind == _INT:
            wire = struct.unpack("<f", struct.pack("<i", int(value)))[0]
        else:
            wire = value
        return mavlink.MAVLink_param_value_message(
            name.encode("ascii"), wire, kind, len(self._names), self._names.index(name))
