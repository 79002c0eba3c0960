"""What each firmware does when the ground link drops while it flies its mission (AUTO), known before take-off.

Read from the firmware source (and the parameters' documentation), not guessed:

ArduPlane (``ArduPlane/failsafe.cpp`` ``check_long_failsafe``, ``events.cpp``
``failsafe_long_on_event``; ``defines.h`` ``gcs_failsafe``):

* ``FS_GCS_ENABL`` 0 disabled; 1 heartbeat, 2 heartbeat or RADIO_STATUS
  remrssi, 3 heartbeat in AUTO only: **every non-zero value triggers in
  AUTO**, once no heartbeat of the ground station (SYSID_MYGCS, 255 as mavplan
  sends) has come for ``FS_LONG_TIMEOUT`` seconds (default 5);
* then, in AUTO, ``FS_LONG_ACTN`` decides: 0 continue (no mode change, the
  mission goes on), 1 RTL, 2 glide, 3 parachute, 4 AUTO (the mission goes
  on), 5 AUTOLAND (where built); never inside a landing sequence;
* ``FS_SHORT_ACTN`` is the RC short failsafe's action: a ground-station link
  loss raises only the long failsafe, so it is reported, not judged (mavplan
  sends no RC override).

PX4 (``src/modules/commander/failsafe/failsafe.cpp`` / ``failsafe.h``):

* ``NAV_DLL_ACT`` 0 disabled, 1 Hold, 2 Return, 3 Land, 5 Terminate, 6
  Disarm, after ``COM_DL_LOSS_T`` seconds (default 10) without a ground
  station;
* ``COM_DLL_EXCEPT`` bit 0 (Mission) ignores a link loss in mission mode
  (bit 1 the other auto modes, bit 2 offboard).  The mission's hold is a
  mission item, so bit 0 covers it too.

The setting that lets the mission go on, for one flight (restored after):
ArduPlane ``FS_GCS_ENABL`` 0 (the RC failsafe, sharing ``FS_LONG_ACTN``, is
left alone); PX4 ``COM_DLL_EXCEPT`` with bit 0 set (the failsafe stays for the
other modes).
"""

from __future__ import annotations

from dataclasses import dataclass, field

ARDUPILOT_PARAMETERS = ("FS_GCS_ENABL", "FS_SHORT_ACTN", "FS_LONG_ACTN", "FS_LONG_TIMEOUT")
PX4_PARAMETERS = ("NAV_DLL_ACT", "COM_DL_LOSS_T", "COM_DLL_EXCEPT")

_AP_GCS = {0: "disabled", 1: "heartbeat", 2: "heartbeat and RSSI", 3: "heartbeat in AUTO"}
_AP_LONG = {0: "continue", 1: "RTL", 2: "glide", 3: "parachute", 4: "AUTO", 5: "AUTOLAND"}
_AP_LONG_CONTINUES = {0, 4}
_AP_SHORT = {0: "best guess (none in AUTO)", 1: "CIRCLE", 2: "FBWA", 3: "disabled", 4: "FBWB"}
_PX4_DLL = {0: "disabled", 1: "Hold", 2: "Return", 3: "Land", 5: "Terminate", 6: "Disarm"}
#: COM_DLL_EXCEPT bit 0: a link loss is ignored in mission mode.
PX4_EXCEPT_MISSION = 1


@dataclass
class LinkLossVerdict:
    """What one vehicle will do if the link drops in AUTO: ``continues`` or ``action`` after ``after_s`` (s).

    ``text``: the sentence the preflight says; ``fix``: parameter -> value that let the mission go on
    (empty when it goes on already, or when nothing can be read).
    """

    continues: bool
    action: str
    after_s: float | None
    text: str
    fix: dict[str, float] = field(default_factory=dict)
    known: bool = True  # False: the parameters could not be read


def _int(values: dict[str, float], name: str) -> int | None:
    v = values.get(name)
    return None if v is None else int(round(float(v)))


def ardupilot_link_loss(values: dict[str, float]) -> LinkLossVerdict:
    """ArduPlane's ground-station failsafe in AUTO from FS_GCS_ENABL / FS_LONG_ACTN / FS_LONG_TIMEOUT."""
    enable, long_action = _int(values, "FS_GCS_ENABL"), _int(values, "FS_LONG_ACTN")
    timeout = values.get("FS_LONG_TIMEOUT")
    short = _int(values, "FS_SHORT_ACTN")
    short_text = (f"; FS_SHORT_ACTN {short} ({_AP_SHORT.get(short, '?')}) is the RC failsafe's, not raised by a ground-link loss"
                  if short is not None else "")
    if enable is None:
        return LinkLossVerdict(False, "unknown", None, "FS_GCS_ENABL could not be read: what it does on a link loss is "
                               "not known", known=False)
    if enable == 0:
        return LinkLossVerdict(True, "continue", None, f"if the link drops it flies on: ground-station failsafe off "
                               f"(FS_GCS_ENABL 0){short_text}")
    after = float(timeout) if timeout is not None else 5.0
    trigger = f"FS_GCS_ENABL {enable} ({_AP_GCS.get(enable, '?')}) triggers in AUTO after FS_LONG_TIMEOUT {after:g} s"
    if long_action is None:
        return LinkLossVerdict(False, "unknown", after, f"{trigger}; FS_LONG_ACTN could not be read",
                               fix={"FS_GCS_ENABL": 0.0}, known=False)
    name = _AP_LONG.get(long_action, f"action {long_action}")
    if long_action in _AP_LONG_CONTINUES:
        return LinkLossVerdict(True, "continue", after, f"if the link drops it flies on: {trigger}, and FS_LONG_ACTN "
                               f"{long_action} ({name}) keeps the mission in AUTO{short_text}")
    return LinkLossVerdict(False, name, after, f"if the link drops it switches to {name} {after:g} s later: {trigger}, "
                           f"FS_LONG_ACTN {long_action} ({name}){short_text}", fix={"FS_GCS_ENABL": 0.0})


def px4_link_loss(values: dict[str, float]) -> LinkLossVerdict:
    """PX4's data-link-loss failsafe in mission mode from NAV_DLL_ACT / COM_DL_LOSS_T / COM_DLL_EXCEPT (decoded)."""
    action, timeout, exceptions = _int(values, "NAV_DLL_ACT"), values.get("COM_DL_LOSS_T"), _int(values, "COM_DLL_EXCEPT")
    if action is None:
        return LinkLossVerdict(False, "unknown", None, "NAV_DLL_ACT could not be read: what it does on a link loss is "
                               "not known", known=False)
    if action == 0:
        return LinkLossVerdict(True, "continue", None, "if the link drops it flies on: data-link-loss failsafe off (NAV_DLL_ACT 0)")
    after = float(timeout) if timeout is not None else 10.0
    name = _PX4_DLL.get(action, f"action {action}")
    if exceptions is not None and exceptions & PX4_EXCEPT_MISSION:
        return LinkLossVerdict(True, "continue", after, f"if the link drops it flies on: NAV_DLL_ACT {action} ({name}) "
                               f"is ignored in mission mode (COM_DLL_EXCEPT {exceptions}, bit 0)")
    fix = {"COM_DLL_EXCEPT": float((exceptions or 0) | PX4_EXCEPT_MISSION)} if exceptions is not None else {"NAV_DLL_ACT": 0.0}
    return LinkLossVerdict(False, name, after, f"if the link drops it switches to {name} {after:g} s later: NAV_DLL_ACT "
                           f"{action} ({name}) after COM_DL_LOSS_T {after:g} s, COM_DLL_EXCEPT "
                           f"{'not read' if exceptions is None else exceptions} (bit 0 clear: not ignored in mission mode)",
                           fix=fix)


def describe_fix(fix: dict[str, float], values: dict[str, float]) -> str:
    """``FS_GCS_ENABL 1 -> 0`` for each parameter of ``fix``."""
    return ", ".join(f"{k} {values.get(k, float('nan')):g} -> {v:g}" for k, v in fix.items())
