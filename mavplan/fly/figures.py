"""Figures of a flight: planned vs flown (top view, altitude), clock error and cross-track, separation, airspeed."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def write_figures(flight, tracks: dict, flown, out_dir: Path) -> list[Path]:
    """Write ``flight_track.png`` and ``flight_clock.png`` into ``out_dir``; returns the paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mavplan.fly.clock import ClockKeeper

    fleet = flight.fleet
    paths = []
    fig, (top, alt) = plt.subplots(1, 2, figsize=(13, 5))
    for u in fleet.uavs:
        q = u.trajectory
        top.plot(q[:, 0], q[:, 1], "--", lw=1, label=f"{u.name} planned")
        alt.plot(u.times_s, q[:, 2], "--", lw=1, label=f"{u.name} planned")
        if u.name in tracks:
            t, p = tracks[u.name]
            top.plot(p[:, 0], p[:, 1], lw=1, label=f"{u.name} flown")
            sel = (t >= -30) & (t <= u.horizon_s + 10)
            alt.plot(t[sel], p[sel, 2], lw=1, label=f"{u.name} flown")
    top.set_aspect("equal")
    top.set_xlabel("east (m)")
    top.set_ylabel("north (m)")
    top.set_title("top view")
    top.legend(fontsize=7)
    alt.set_xlabel("plan time (s)")
    alt.set_ylabel("up (m)")
    alt.set_title("altitude")
    fig.tight_layout()
    path = Path(out_dir) / "flight_track.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    paths.append(path)

    fig, axes = plt.subplots(2, 2, figsize=(13, 8))
    (ax_clock, ax_xt), (ax_sep, ax_air) = axes
    series = {}
    for v in flight.vehicles:
        if v.name not in tracks:
            continue
        t, p = tracks[v.name]
        keeper = ClockKeeper(v.plan, airspeed_min=1, airspeed_max=100, v_min=1, v_max=100)
        sel = (t >= 0) & (t <= v.plan.horizon_s)
        ce, xt = [], []
        for tt, pp in zip(t[sel], p[sel]):
            st = keeper.measure(float(tt), pp)
            ce.append(st.clock_error_m)
            xt.append(st.cross_track_m)
        ax_clock.plot(t[sel], ce, lw=1, label=v.name)
        ax_xt.plot(t[sel], xt, lw=1, label=v.name)
        series[v.name] = (t, p)
        samples = list(v.samples)
        t_s = np.array([s.boot_s for s in samples]) - flight.clock.t0_boot[v.name]
        air = np.array([s.airspeed for s in samples])
        cmd = np.array([np.nan if s.commanded_airspeed is None else s.commanded_airspeed for s in samples])
        ax_air.plot(t_s, air, lw=1, label=f"{v.name} flown")
        ax_air.plot(t_s, cmd, lw=1, ls="--", label=f"{v.name} commanded")
    names = list(series)
    grid = np.arange(0.0, fleet.horizon_s, 0.5)
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            (ta, pa), (tb, pb) = series[names[i]], series[names[j]]
            a = np.column_stack([np.interp(grid, ta, pa[:, k]) for k in range(3)])
            b = np.column_stack([np.interp(grid, tb, pb[:, k]) for k in range(3)])
            ax_sep.plot(grid, np.linalg.norm(a - b, axis=1), lw=1, label=f"{names[i]}-{names[j]}")
    ax_sep.axhline(fleet.d_min, color="r", lw=1, label="d_min")
    for ax, title, ylabel in ((ax_clock, "clock error", "m"), (ax_xt, "cross-track", "m"),
                              (ax_sep, "separation", "m"), (ax_air, "airspeed", "m/s")):
        ax.set_title(title)
        ax.set_xlabel("plan time (s)")
        ax.set_ylabel(ylabel)
        ax.legend(fontsize=7)
    ax_air.set_xlim(-40, fleet.horizon_s + 10)
    fig.tight_layout()
    path = Path(out_dir) / "flight_clock.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    paths.append(path)
    return paths
