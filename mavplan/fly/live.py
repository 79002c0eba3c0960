"""The live view of a flight: one row per UAV, refreshed at least once a second (rich)."""

from __future__ import annotations

import math

from rich.table import Table


def _f(x, fmt: str) -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, fmt)


def fleet_table(flight) -> Table:
    """Per UAV: state, mode, item, clock error (m, s), cross-track, airspeed cmd/actual, wind against the plan's
    margin (m/s; ``!`` once stronger), nearest UAV, link, progress."""
    table = Table(title=f"mavplan fly {flight.fleet.source.parent.name}: {flight.phase}", expand=False)
    for col in ("UAV", "state", "mode", "item", "clock err m", "clock err s", "x-track m", "airspeed cmd/act",
                "wind/margin m/s", "nearest m", "link", "progress"):
        table.add_column(col, justify="right" if col not in ("UAV", "state", "mode") else "left")
    for v in flight.vehicles:
        st = flight.keepers[v.name].state if v.name in flight.keepers else None
        t = v.telemetry
        nearest = flight.nearest.get(v.name)
        silent = v.silent_for_s()
        link = "ok" if silent < 1.5 else ("never" if math.isinf(silent) else f"silent {silent:.1f}s")
        outages = getattr(flight, "outages", {}).get(v.name, [])
        if v.name in getattr(flight, "_outage_open", {}):
            link = f"OUT {silent:.0f}s"
        if outages:
            link += f" ({len(outages)} outage{'s' if len(outages) > 1 else ''})"
        tp = flight.clock.plan_time(v) if v.name in flight.clock.t0_boot else None
        T = v.plan.horizon_s
        progress = "-" if tp is None else f"{min(max(tp, -999.0), T):.0f}/{T:.0f} s"
        cmd = _f(v.commanded_airspeed, ".1f")
        watch = flight.winds.get(v.name)
        wind = "-"
        if watch is not None:
            now = watch.current()
            wind = f"{_f(now.speed_m_s if now else None, '.1f')}/{watch.margin_m_s:.1f}"
            if watch.exceeded:
                wind += " !"
        table.add_row(
            v.name, v.state, t.mode, _f(t.seq, "d"),
            _f(st.clock_error_m if st else None, ".0f"), _f(st.clock_error_s if st else None, "+.1f"),
            _f(st.cross_track_m if st else None, ".0f"), f"{cmd}/{_f(t.airspeed, '.1f')}", wind,
            _f(nearest, ".0f"), link, progress,
        )
    return table
