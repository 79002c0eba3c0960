"""The ArduPlane adapter of :class:`~mavplan.fly.firmware.Autopilot`.

Sources: ArduPlane's ``mode.h`` (custom mode numbers), ``GCS_MAVLink_Plane.cpp``
and ``commands_logic.cpp`` (DO_CHANGE_SPEED: airspeed type 0, only in AUTO or
GUIDED, inside AIRSPEED_MIN..MAX or refused), ``AP_Arming`` (refusal texts
"PreArm: ..." / "Arm: ..." while the EKF or the gyros settle after boot).
"""

from __future__ import annotations

from mavplan.fly.firmware import Autopilot, Command, Limits, ParameterVerdict
from mavplan.fly.link_loss import ARDUPILOT_PARAMETERS, LinkLossVerdict, ardupilot_link_loss
from mavplan.link.connection import mavlink
from mavplan.mission.items import Firmware

#: ArduPlane custom_mode numbers (ArduPlane/mode.h).
MODES = {
    0: "MANUAL", 1: "CIRCLE", 2: "STABILIZE", 3: "TRAINING", 4: "ACRO", 5: "FBWA", 6: "FBWB",
    7: "CRUISE", 8: "AUTOTUNE", 10: "AUTO", 11: "RTL", 12: "LOITER", 13: "TAKEOFF",
    14: "AVOID_ADSB", 15: "GUIDED", 16: "INITIALISING", 17: "QSTABILIZE", 18: "QHOVER",
    19: "QLOITER", 20: "QLAND", 21: "QRTL", 22: "QAUTOTUNE", 23: "QACRO", 24: "THERMAL",
}
_NUMBER = {name: number for number, name in MODES.items()}


#: The NAVL1_PERIOD (s) at or below which the preflight gives no advice (what bench/fly_bench.py measured).
L1_PERIOD_ADVICE_S = 9.0


class ArduPilot(Autopilot):
    """ArduPlane (MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_TYPE_FIXED_WING)."""

    firmware = Firmware.ARDUPILOT
    #: ArduPlane SITL under TECS changes its airspeed at about 0.8 m/s^2 up and down (fly_bench flights); with the
    #: averaged plan the look-ahead only covers DO_CHANGE_SPEED's reaction
    speed_change_m_s2 = 0.8
    command_lead_s = 3.0
    airspeed_from_wind = True

    def mode_name(self, custom_mode: int, base_mode: int) -> str:
        if not base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return "UNKNOWN"
        return MODES.get(int(custom_mode), f"MODE{custom_mode}")

    def set_mode(self, mode: str) -> Command:
        return Command(
            mavlink.MAV_CMD_DO_SET_MODE,
            (float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(_NUMBER[mode]), 0, 0, 0, 0, 0),
            f"mode {mode}",
        )

    def change_airspeed(self, airspeed_m_s: float) -> Command:
        # param1 0 = airspeed, param2 m/s, param3 -1 = throttle unchanged.
        return Command(mavlink.MAV_CMD_DO_CHANGE_SPEED, (0.0, float(airspeed_m_s), -1.0, 0, 0, 0, 0),
                       f"airspeed {airspeed_m_s:.1f}")

    def stream_rates_hz(self) -> dict[int, float]:
        m = mavlink
        return {
            m.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
            m.MAVLINK_MSG_ID_VFR_HUD: 5.0,
            m.MAVLINK_MSG_ID_ATTITUDE: 2.0,
            m.MAVLINK_MSG_ID_MISSION_CURRENT: 2.0,
            m.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT: 2.0,
            m.MAVLINK_MSG_ID_GPS_RAW_INT: 1.0,
            m.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
            m.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
            m.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
            m.MAVLINK_MSG_ID_WIND: 1.0,  # the EKF's wind, against the plan's wind margin (mavplan.fly.wind)
        }

    def parameter_names(self) -> list[str]:
        return ["AIRSPEED_MIN", "AIRSPEED_MAX", "AIRSPEED_CRUISE", "WP_RADIUS", "WP_LOITER_RAD",
                "ROLL_LIMIT_DEG", "TECS_CLMB_MAX", "TECS_SINK_MAX", "ARSPD_USE", "NAVL1_PERIOD", *ARDUPILOT_PARAMETERS]

    def judge_link_loss(self, values: dict[str, float]) -> LinkLossVerdict:
        """FS_GCS_ENABL (any non-zero value triggers in AUTO), FS_LONG_ACTN, FS_LONG_TIMEOUT (mavplan.fly.link_loss)."""
        return ardupilot_link_loss(values)

    def judge_parameters(self, values: dict[str, float], mission, vehicle_settings) -> ParameterVerdict:
        """Airspeed commands inside AIRSPEED_MIN..MAX, bank and climb the plan needs within ROLL_LIMIT / TECS.

        ``mission`` is a BuiltMission, ``vehicle_settings`` the scenario's ``vehicle``.
        """
        verdict = ParameterVerdict(values=dict(values))
        missing = [n for n in ("AIRSPEED_MIN", "AIRSPEED_MAX") if n not in values]
        if missing:
            verdict.problems.append(f"parameters {', '.join(missing)} could not be read")
            return verdict
        lo, hi = float(values["AIRSPEED_MIN"]), float(values["AIRSPEED_MAX"])
        speeds = [it.param2 for it in mission.plan.mission if it.command == mavlink.MAV_CMD_DO_CHANGE_SPEED and it.param2 > 0]
        bad = sorted({round(v, 2) for v in speeds if not lo - 1e-6 <= v <= hi + 1e-6})
        if bad:
            verdict.problems.append(
                f"the mission commands airspeeds {bad} m/s outside AIRSPEED_MIN..AIRSPEED_MAX = {lo:g}..{hi:g} m/s "
                "(ArduPlane refuses them and keeps the old speed)"
            )
        roll = values.get("ROLL_LIMIT_DEG")
        if roll is not None and roll + 1e-6 < vehicle_settings.max_bank_deg:
            verdict.problems.append(
                f"ROLL_LIMIT_DEG = {roll:g} deg is below the plan's max_bank_deg {vehicle_settings.max_bank_deg:g} deg: "
                "the planned turns would be flown wider"
            )
        climb = values.get("TECS_CLMB_MAX")
        if climb is not None and climb + 1e-6 < vehicle_settings.max_climb_rate:
            verdict.notes.append(f"TECS_CLMB_MAX = {climb:g} m/s is below the plan's max_climb_rate {vehicle_settings.max_climb_rate:g} m/s")
        period = values.get("NAVL1_PERIOD")
        if period is not None and period > L1_PERIOD_ADVICE_S + 1e-6:
            verdict.notes.append(
                f"NAVL1_PERIOD = {period:g} s: the plan's tight turns are overshot with a slow L1 loop (SITL, 80 m turns: "
                f"cross-track p95 ~20 m at 15 s, 11-12 m at {L1_PERIOD_ADVICE_S:g} s); `mavplan fly` (--tune-guidance auto, "
                f"the default) flies {L1_PERIOD_ADVICE_S:g} s for the flight only and restores it; --tune-guidance off "
                "keeps it, if your airframe's tuning does not allow a faster loop"
            )
        hold = mission.release
        loiter = values.get("WP_LOITER_RAD")
        if loiter is not None:
            verdict.notes.append(f"hold radius {hold.hold_radius_m:.0f} m from the mission item (WP_LOITER_RAD {loiter:g} m is not used)")
        acceptance = [it.param2 for it in mission.plan.mission if it.command == mavlink.MAV_CMD_NAV_WAYPOINT and it.param2 > 0]
        switch = float(min(acceptance)) if acceptance else float(values.get("WP_RADIUS", 50.0))
        verdict.limits = Limits(
            airspeed_min=max(lo, float(vehicle_settings.airspeed_min)),
            airspeed_max=min(hi, float(vehicle_settings.airspeed_max)),
            switch_distance_m=switch,
            loiter_radius_m=hold.hold_radius_m,
            roll_limit_deg=roll,
        )
        return verdict

    def booting(self, status_text: str) -> bool:
        text = status_text.lower()
        return any(w in text for w in ("ekf", "gyros", "accels", "ahrs", "initialising", "waiting", "gps", "not healthy", "compass"))
