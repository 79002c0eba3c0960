"""The live view of a flight: one row per UAV, refreshed at least once a second (rich).

Made to be read in an 80-column terminal: short headers explained by a legend
under the table (:data:`LEGEND`), no vertical rules, a cell that is still too
wide wraps instead of being cut.
"""

from __future__ import annotations

import math

from rich import box
from rich.table import Table

#: (header, right-aligned) of each column, in order.
COLUMNS = (
    ("uav", False), ("state", False), ("mode", False), ("seq", True), ("ce m", True), ("ce s", True),
    ("xt m", True), ("as", True), ("wind", True), ("near", True), ("link", True), ("t s", True),
)
#: What the short headers mean (printed under the table).
LEGEND = ("seq: mission item; ce: clock error (m, s; + behind the plan); xt: cross-track (m); "
          "as: airspeed commanded/actual (m/s); wind: wind/margin (m/s, ! over the plan's margin); "
          "near: nearest UAV (m); link: ok or seconds silent; t: plan time (s), of T in the title")
#: Widest state column (characters); a longer state ("not launched (disarmed)") wraps at its spaces.
STATE_WIDTH = 12


def _f(x, fmt: str) -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, fmt)


def fleet_table(flight) -> Table:
    """Per UAV: state, mode, item, clock error (m, s), cross-track, airspeed cmd/actual, wind against the plan's
    margin (m/s; ``!`` once stronger), nearest UAV, link, progress (see :data:`LEGEND`)."""
    title = f"mavplan fly {flight.fleet.source.parent.name}: {flight.phase}, T {flight.fleet.horizon_s:.0f} s"
    table = Table(title=title, caption=LEGEND, caption_justify="left", box=box.SIMPLE_HEAD, show_edge=False,
                  padding=(0, 0), expand=False)
    for col, right in COLUMNS:
        table.add_column(col, justify="right" if right else "left", overflow="fold",
                         max_width=STATE_WIDTH if col == "state" else None)
    for v in flight.vehicles:
        st = flight.keepers[v.name].state if v.name in flight.keepers else None
        t = v.telemetry
        nearest = flight.nearest.get(v.name)
        silent = v.silent_for_s()
        link = "ok" if silent < 1.5 else ("never" if math.isinf(silent) else f"{silent:.0f}s")
        outages = getattr(flight, "outages", {}).get(v.name, [])
        if v.name in getattr(flight, "_outage_open", {}):
            link = f"OUT {silent:.0f}s"
        if outages:
            link += f" {len(outages)}x"
        tp = flight.clock.plan_time(v) if v.name in flight.clock.t0_boot else None
        progress = "-" if tp is None else f"{min(max(tp, -999.0), v.plan.horizon_s):.0f}"
        cmd = _f(v.commanded_airspeed, ".0f")
        watch = flight.winds.get(v.name)
        wind = "-"
        if watch is not None:
            now = watch.current()
            wind = f"{_f(now.speed_m_s if now else None, '.1f')}/{watch.margin_m_s:.1f}"
            if watch.exceeded:
                wind += "!"
        table.add_row(
            v.name, v.state, t.mode, _f(t.seq, "d"),
            _f(st.clock_error_m if st else None, ".0f"), _f(st.clock_error_s if st else None, "+.1f"),
            _f(st.cross_track_m if st else None, ".0f"), f"{cmd}/{_f(t.airspeed, '.0f')}", wind,
            _f(nearest, ".0f"), link, progress,
        )
    return table
