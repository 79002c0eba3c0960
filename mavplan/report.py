"""The paper's figures of one plan (Fig. 2-8), plus the flyability and mission views.

``build_figures`` draws every figure as a matplotlib :class:`~matplotlib.figure.Figure`
(no pyplot: no global state, no display, headless by construction);
``write_figures`` renders each to one PNG and writes it atomically.

Figures (file ``<name>.png``):

* ``trajectories_3d``: the UAVs' 3-D paths, ground terminals, jammer estimates
  with their uncertainty hemispheres (wireframe), start and end points (Fig. 2, 4, 5);
* ``top_view`` (x-y) and ``side_view`` (x-z), and ``altitude`` (t-z) against
  ``h_min``/``h_max``;
* ``uav_distance``: every UAV pair's distance at the waypoints and its
  continuous-time minimum between them, against ``d_min`` (Fig. 3);
* ``power``: each GT's transmit power per slot with ``p_peak`` and ``p_mean`` (Fig. 6);
* ``schedule``: slot x GT, coloured by the serving UAV (Fig. 7);
* ``convergence``: the worst-case throughput per BCD iteration (Fig. 8);
* ``kinematics``: speed, turn and climb angle per leg against their limits;
* ``missions`` (only when missions are given): the simplified mission
  waypoints over the optimized path.

Units: positions in local ENU metres, time in seconds from the start of the
timed part, power in W, throughput in bit/Hz.
"""

from __future__ import annotations

import io
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # headless: never try to open a display

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import ListedColormap
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Patch

from mavplan import model
from mavplan.fileio import write_bytes
from mavplan.geodesy import enu_points_to_geodetic, geodetic_to_enu
from mavplan.mission import mavlink_ids as mavlink
from mavplan.scenario import Scenario
from mavplan.solution import Solution

DPI = 120
NO_SCHEDULE_COLOUR = "#e8e8e8"
GT_COLOUR = "tab:green"
MAX_PAIRS_DRAWN = 3  # uav_distance draws each pair in its own colour up to this many pairs (3 UAVs)
JAMMER_COLOUR = "tab:red"


def uav_colours(n_uavs: int) -> list:
    """One distinct colour per UAV (matplotlib's tab10, cycled)."""
    cycle = matplotlib.color_sequences["tab10"]
    # skip tab10's green and red, which mark ground terminals and jammers
    usable = [c for i, c in enumerate(cycle) if i not in (2, 3)]
    return [usable[u % len(usable)] for u in range(n_uavs)]


# --------------------------------------------------------------------------- entry points


def build_figures(solution: Solution, scenario: Scenario, *, missions: Sequence[Any] | None = None) -> dict[str, Figure]:
    """Every figure of the plan, by file stem; ``missions`` adds the mission view."""
    figures = {
        "trajectories_3d": trajectories_3d(solution, scenario),
        "top_view": top_view(solution, scenario),
        "side_view": side_view(solution, scenario),
        "altitude": altitude_over_time(solution, scenario),
        "uav_distance": uav_distance(solution, scenario),
        "power": gt_power(solution, scenario),
        "schedule": schedule_heatmap(solution, scenario),
        "convergence": convergence(solution),
        "kinematics": kinematics(solution, scenario),
    }
    if missions:
        figures["missions"] = mission_waypoints(solution, scenario, missions)
    return figures


def figure_png(figure: Figure) -> bytes:
    """Render a figure to PNG bytes (Agg canvas)."""
    FigureCanvasAgg(figure)
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=DPI)
    return buffer.getvalue()


def write_figures(
    solution: Solution, scenario: Scenario, out_dir: str | Path, *, missions: Sequence[Any] | None = None
) -> list[Path]:
    """Draw every figure and write each as ``out_dir/<name>.png`` atomically; returns the paths."""
    out = Path(out_dir)
    paths = []
    for name, figure in build_figures(solution, scenario, missions=missions).items():
        paths.append(write_bytes(out / f"{name}.png", figure_png(figure)))
    return paths


# --------------------------------------------------------------------------- helpers


def _time_of_waypoints(solution: Solution) -> np.ndarray:
    """t = n dt (s) of waypoints n = 0..N."""
    return np.arange(solution.n_slots + 1) * solution.slot_s


def _slot_edges(solution: Solution) -> np.ndarray:
    """Slot n = 1..N spans ((n-1) dt, n dt]; the N+1 edges in s."""
    return _time_of_waypoints(solution)


def _hemisphere(center: np.ndarray, radius: float, n_u: int = 24, n_v: int = 7):
    """Wireframe grid (X, Y, Z) of the upper half-sphere of ``radius`` around ``center``."""
    u = np.linspace(0.0, 2.0 * np.pi, n_u)
    v = np.linspace(0.0, 0.5 * np.pi, n_v)
    x = center[0] + radius * np.outer(np.cos(u), np.sin(v))
    y = center[1] + radius * np.outer(np.sin(u), np.sin(v))
    z = center[2] + radius * np.outer(np.ones_like(u), np.cos(v))
    return x, y, z


def _mark_ends(ax, solution: Solution, colours, axes=(0, 1)) -> None:
    """Start (circle) and end (square) of each UAV, on a 2-D axis pair."""
    i, j = axes
    for u, colour in enumerate(colours):
        q = solution.trajectories[u]
        ax.scatter(q[0, i], q[0, j], marker="o", s=60, facecolor="white", edgecolor=colour, linewidth=2, zorder=5)
        ax.scatter(q[-1, i], q[-1, j], marker="s", s=60, facecolor=colour, edgecolor="black", zorder=5)


def _end_legend_handles() -> list[Line2D]:
    """Legend entries for the start and end markers drawn by :func:`_mark_ends`."""
    return [
        Line2D([], [], marker="o", linestyle="", markerfacecolor="white", markeredgecolor="black", label="start"),
        Line2D([], [], marker="s", linestyle="", markerfacecolor="grey", markeredgecolor="black", label="end"),
    ]


def _subtitle(solution: Solution) -> str:
    return f"{solution.scenario_name}, scheme {solution.scheme}, {solution.throughput_bits_per_hz:.2f} bit/Hz"


# --------------------------------------------------------------------------- trajectories


def trajectories_3d(solution: Solution, scenario: Scenario) -> Figure:
    """3-D paths, GTs, jammer estimates with uncertainty hemispheres, starts and ends."""
    fig = Figure(figsize=(8.5, 7.0))
    ax = fig.add_subplot(projection="3d")
    colours = uav_colours(len(solution.uav_names))
    for u, (name, colour) in enumerate(zip(solution.uav_names, colours)):
        q = solution.trajectories[u]
        ax.plot(q[:, 0], q[:, 1], q[:, 2], "-", marker=".", markersize=4, color=colour, label=name)
        ax.scatter(*q[0], marker="o", s=50, facecolor="white", edgecolor=colour, linewidth=2, depthshade=False)
        ax.scatter(*q[-1], marker="s", s=50, color=colour, edgecolor="black", depthshade=False)
    g = scenario.gt_positions
    ax.scatter(g[:, 0], g[:, 1], g[:, 2], marker="^", s=70, color=GT_COLOUR, edgecolor="black", depthshade=False, label="ground terminal")
    for k, name in enumerate(scenario.gt_names):
        ax.text(g[k, 0], g[k, 1], g[k, 2] + 8.0, name, fontsize=8)
    c = scenario.jammer_positions
    if scenario.n_jammers:
        ax.scatter(c[:, 0], c[:, 1], c[:, 2], marker="X", s=70, color=JAMMER_COLOUR, depthshade=False, label="jammer estimate")
    for j, name in enumerate(scenario.jammer_names):
        radius = float(scenario.jammer_radii[j])
        if radius > 0:
            ax.plot_wireframe(*_hemisphere(c[j], radius), color=JAMMER_COLOUR, linewidth=0.5, alpha=0.5)
        ax.text(c[j, 0], c[j, 1], c[j, 2] + max(radius, 5.0) + 5.0, f"{name} (Q={radius:g} m)", fontsize=8, color=JAMMER_COLOUR)
    points = np.vstack([solution.trajectories.reshape(-1, 3), g, c.reshape(-1, 3)])
    span = np.ptp(points, axis=0)
    ax.set_box_aspect(np.maximum(span, 0.15 * span.max()))
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    ax.set_zlabel("z up (m)")
    ax.set_title("UAV trajectories (3-D)\n" + _subtitle(solution))
    handles, _ = ax.get_legend_handles_labels()
    ax.legend(handles=handles + _end_legend_handles(), loc="upper left", fontsize=8)
    fig.tight_layout()
    return fig


def top_view(solution: Solution, scenario: Scenario) -> Figure:
    """x-y view: paths, GTs, jammer uncertainty discs (the hemispheres' footprints)."""
    fig = Figure(figsize=(9.0, 6.5))
    ax = fig.add_subplot()
    colours = uav_colours(len(solution.uav_names))
    for u, (name, colour) in enumerate(zip(solution.uav_names, colours)):
        q = solution.trajectories[u]
        ax.plot(q[:, 0], q[:, 1], "-", marker=".", markersize=4, color=colour, label=name)
    _mark_ends(ax, solution, colours)
    g = scenario.gt_positions
    ax.scatter(g[:, 0], g[:, 1], marker="^", s=80, color=GT_COLOUR, edgecolor="black", label="ground terminal", zorder=4)
    for k, name in enumerate(scenario.gt_names):
        ax.annotate(name, (g[k, 0], g[k, 1]), xytext=(5, 5), textcoords="offset points", fontsize=8)
    c = scenario.jammer_positions
    if scenario.n_jammers:
        ax.scatter(c[:, 0], c[:, 1], marker="X", s=80, color=JAMMER_COLOUR, label="jammer estimate", zorder=4)
    for j, name in enumerate(scenario.jammer_names):
        radius = float(scenario.jammer_radii[j])
        if radius > 0:
            ax.add_patch(Circle((float(c[j, 0]), float(c[j, 1])), radius, facecolor=JAMMER_COLOUR, alpha=0.15, edgecolor=JAMMER_COLOUR))
        ax.annotate(f"{name} (Q={radius:g} m)", (c[j, 0], c[j, 1]), xytext=(5, -12), textcoords="offset points", fontsize=8, color=JAMMER_COLOUR)
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    ax.set_title("Top view (x-y)\n" + _subtitle(solution))
    handles, _ = ax.get_legend_handles_labels()
    ax.legend(handles=handles + _end_legend_handles(), fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    return fig


def side_view(solution: Solution, scenario: Scenario) -> Figure:
    """x-z view: paths against the altitude band, GTs and jammer hemispheres' profiles."""
    fig = Figure(figsize=(9.5, 4.5))
    ax = fig.add_subplot()
    colours = uav_colours(len(solution.uav_names))
    for u, (name, colour) in enumerate(zip(solution.uav_names, colours)):
        q = solution.trajectories[u]
        ax.plot(q[:, 0], q[:, 2], "-", marker=".", markersize=4, color=colour, label=name)
    _mark_ends(ax, solution, colours, axes=(0, 2))
    g = scenario.gt_positions
    ax.scatter(g[:, 0], g[:, 2], marker="^", s=80, color=GT_COLOUR, edgecolor="black", label="ground terminal", zorder=4)
    for j in range(scenario.n_jammers):
        c, radius = scenario.jammer_positions[j], float(scenario.jammer_radii[j])
        theta = np.linspace(0.0, np.pi, 60)
        ax.fill_between(c[0] + radius * np.cos(theta), c[2], c[2] + radius * np.sin(theta), color=JAMMER_COLOUR, alpha=0.2)
        ax.scatter(c[0], c[2], marker="X", s=80, color=JAMMER_COLOUR, label="jammer estimate" if j == 0 else None, zorder=4)
    ax.axhline(scenario.limits.h_min, color="black", linestyle="--", linewidth=1, label=f"h_min = {scenario.limits.h_min:g} m")
    ax.axhline(scenario.limits.h_max, color="black", linestyle=":", linewidth=1, label=f"h_max = {scenario.limits.h_max:g} m")
    ax.grid(True, alpha=0.3)
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("z up (m)")
    ax.set_title("Side view (x-z)\n" + _subtitle(solution))
    handles, _ = ax.get_legend_handles_labels()
    ax.legend(handles=handles + _end_legend_handles(), fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    return fig


def altitude_over_time(solution: Solution, scenario: Scenario) -> Figure:
    """z over time per UAV; filled markers where the UAV is being served in that slot."""
    fig = Figure(figsize=(9.5, 4.5))
    ax = fig.add_subplot()
    t = _time_of_waypoints(solution)
    colours = uav_colours(len(solution.uav_names))
    for u, (name, colour) in enumerate(zip(solution.uav_names, colours)):
        z = solution.trajectories[u, :, 2]
        ax.plot(t, z, "-", color=colour, label=name)
        served = solution.schedule[:, u] != model.NO_GT
        ax.scatter(t[1:][served], z[1:][served], s=14, color=colour, zorder=4)
    ax.axhline(scenario.limits.h_min, color="black", linestyle="--", linewidth=1, label=f"h_min = {scenario.limits.h_min:g} m")
    ax.axhline(scenario.limits.h_max, color="black", linestyle=":", linewidth=1, label=f"h_max = {scenario.limits.h_max:g} m")
    ax.grid(True, alpha=0.3)
    ax.set_xlabel("time t (s)")
    ax.set_ylabel("altitude z (m)")
    ax.set_title("Altitude over time (dots: slots in which the UAV hears a GT)\n" + _subtitle(solution))
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    return fig


# --------------------------------------------------------------------------- safety, power, schedule


def uav_distance(solution: Solution, scenario: Scenario) -> Figure:
    """Each pair's distance at waypoints (dots) and its minimum within each slot (steps), vs d_min."""
    fig = Figure(figsize=(8.0, 4.5))
    ax = fig.add_subplot()
    pairs, at_waypoints = model.pair_distances(solution.trajectories)
    _, between = model.pair_min_distance_between_waypoints(solution.trajectories)
    t = _time_of_waypoints(solution)
    colours = matplotlib.color_sequences["tab10"]
    lowest = np.inf
    if len(pairs) <= MAX_PAIRS_DRAWN:
        for p, (u, v) in enumerate(pairs):
            label = f"{solution.uav_names[u]}-{solution.uav_names[v]}"
            colour = colours[p % len(colours)]
            ax.plot(t, at_waypoints[p], "o", markersize=4, color=colour, label=f"{label} at waypoints")
            ax.stairs(between[p], _slot_edges(solution), baseline=None, color=colour, linewidth=1.2, label=f"{label} minimum between waypoints")
            lowest = min(lowest, float(between[p].min()), float(at_waypoints[p].min()))
    else:  # a legend entry per pair would bury the axes: every pair in grey, the closest one per instant in colour
        for p in range(len(pairs)):
            ax.plot(t, at_waypoints[p], color="0.8", linewidth=0.8, label=f"each of the {len(pairs)} pairs" if p == 0 else "_nolegend_")
        ax.plot(t, at_waypoints.min(axis=0), "o", markersize=4, color=colours[0], label="closest pair at waypoints")
        ax.stairs(between.min(axis=0), _slot_edges(solution), baseline=None, color=colours[1], linewidth=1.2,
                  label="closest pair, minimum between waypoints")
        lowest = min(float(between.min()), float(at_waypoints.min()))
    ax.axhline(scenario.limits.d_min, color="red", linestyle="--", label=f"d_min = {scenario.limits.d_min:g} m")
    if not pairs:
        ax.text(0.5, 0.5, "one UAV: no pair distance", transform=ax.transAxes, ha="center")
    ax.set_ylim(bottom=0)
    ax.grid(True, alpha=0.3)
    ax.set_xlabel("time t (s)")
    ax.set_ylabel("UAV-to-UAV distance (m)")
    shown = ""
    if pairs:
        p_low = int(np.argmin(np.minimum(between.min(axis=1), at_waypoints.min(axis=1))))
        u, v = pairs[p_low]
        shown = f"closest approach {lowest:.1f} m, {solution.uav_names[u]}-{solution.uav_names[v]}"
    ax.set_title(f"UAV-to-UAV distance ({shown})\n" + _subtitle(solution))
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    return fig


def gt_power(solution: Solution, scenario: Scenario) -> Figure:
    """Each GT's power per slot (step plot), with the peak and mean-power limits."""
    n_gts = len(solution.gt_names)
    fig = Figure(figsize=(8.0, 1.8 + 1.6 * n_gts), layout="constrained")  # keeps title and legend clear of the panels
    axes = fig.subplots(n_gts, 1, sharex=True, squeeze=False)[:, 0]
    edges = _slot_edges(solution)
    p_peak, p_mean = scenario.radio.p_peak_w, scenario.radio.p_mean_w
    colours = uav_colours(len(solution.uav_names))
    for k, (ax, name) in enumerate(zip(axes, solution.gt_names)):
        power = solution.power_w[k]
        ax.stairs(power, edges, color="black", linewidth=1.2, label="power")
        # shade each slot by the UAV listening to this GT
        for u, colour in enumerate(colours):
            heard = solution.schedule[:, u] == k
            ax.stairs(np.where(heard, power, 0.0), edges, fill=True, color=colour, alpha=0.35,
                      label=f"heard by {solution.uav_names[u]}")
        ax.axhline(p_peak, color="red", linestyle="--", linewidth=1, label=f"p_peak = {p_peak:g} W")
        ax.axhline(p_mean, color="tab:blue", linestyle=":", linewidth=1, label=f"p_mean = {p_mean:g} W")
        ax.set_ylim(0, 1.15 * p_peak)
        ax.set_ylabel(f"{name} power (W)")
        ax.set_title(f"{name}: mean {power.mean():.3f} W", fontsize=9, loc="right")
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time t (s)")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, fontsize=8, loc="outside lower center", ncol=min(len(labels), 5))  # 5: wider rows run off the figure
    fig.suptitle("Ground terminal transmit power\n" + _subtitle(solution), fontsize=11)
    return fig


def schedule_heatmap(solution: Solution, scenario: Scenario) -> Figure:
    """Slot x GT grid, each cell coloured by the UAV serving that GT in that slot (grey: none)."""
    n_uavs, n_gts, n_slots = len(solution.uav_names), len(solution.gt_names), solution.n_slots
    grid = np.full((n_gts, n_slots), -1, dtype=int)
    for n in range(n_slots):
        for u in range(n_uavs):
            k = solution.schedule[n, u]
            if k != model.NO_GT:
                grid[k, n] = u
    colours = uav_colours(n_uavs)
    cmap = ListedColormap([NO_SCHEDULE_COLOUR] + list(colours))
    fig = Figure(figsize=(max(7.0, 0.16 * n_slots + 2.5), 1.6 + 0.55 * n_gts))
    ax = fig.add_subplot()
    ax.pcolormesh(
        np.arange(n_slots + 1) + 0.5, np.arange(n_gts + 1) - 0.5, grid + 1,
        cmap=cmap, vmin=-0.5, vmax=n_uavs + 0.5, edgecolors="white", linewidth=0.5,
    )
    ax.set_yticks(range(n_gts), solution.gt_names)
    ax.invert_yaxis()
    ax.set_xlabel(f"slot n (slot length {solution.slot_s:g} s)")
    ax.set_ylabel("ground terminal")
    handles = [Patch(color=colours[u], label=f"served by {name}") for u, name in enumerate(solution.uav_names)]
    handles.append(Patch(facecolor=NO_SCHEDULE_COLOUR, edgecolor="grey", label="not scheduled"))
    ax.legend(handles=handles, fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.set_title("Schedule: which UAV hears each GT per slot\n" + _subtitle(solution))
    fig.tight_layout()
    return fig


# --------------------------------------------------------------------------- convergence, kinematics


def convergence(solution: Solution) -> Figure:
    """The true worst-case throughput after each BCD iteration (solution.history)."""
    fig = Figure(figsize=(7.0, 4.5))
    ax = fig.add_subplot()
    if solution.history:
        it = [h.iteration for h in solution.history]
        thr = [h.throughput_bits_per_hz for h in solution.history]
        ax.plot(it, thr, "-o", color="tab:blue", label=f"scheme {solution.scheme}")
        ax.set_xticks(it if len(it) <= 30 else it[:: max(1, len(it) // 15)])
    else:
        ax.plot([0], [solution.throughput_bits_per_hz], "o", color="tab:blue", label=f"scheme {solution.scheme} (no history)")
    ax.axhline(solution.throughput_bits_per_hz, color="grey", linestyle=":", label=f"final {solution.throughput_bits_per_hz:.2f} bit/Hz")
    ax.grid(True, alpha=0.3)
    ax.set_xlabel("BCD iteration")
    ax.set_ylabel("worst-case throughput (bit/Hz)")
    iterations = max((h.iteration for h in solution.history), default=0)
    seconds = f", {solution.history[-1].seconds:.1f} s" if solution.history else ""
    ax.set_title(f"Convergence: {iterations} BCD iterations after the initial point (0){seconds}\n{solution.scenario_name}")
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    return fig


def kinematics(solution: Solution, scenario: Scenario) -> Figure:
    """Speed, turning angle and climb angle per leg of each UAV against the scenario's limits."""
    lim = scenario.limits
    q = solution.trajectories
    speed = model.speeds(q, solution.slot_s)
    turn = model.turn_angles_deg(q)
    climb = model.climb_angles_deg(q)
    legs = np.arange(1, speed.shape[1] + 1)
    fig = Figure(figsize=(9.5, 8.0))
    ax_speed, ax_turn, ax_climb = fig.subplots(3, 1, sharex=True)
    colours = uav_colours(len(solution.uav_names))
    for u, (name, colour) in enumerate(zip(solution.uav_names, colours)):
        ax_speed.plot(legs, speed[u], "-o", markersize=3, color=colour, label=name)
        ax_turn.plot(legs[1:], turn[u], "-o", markersize=3, color=colour, label=name)
        ax_climb.plot(legs, climb[u], "-o", markersize=3, color=colour, label=name)
    ax_speed.axhline(lim.v_max, color="red", linestyle="--", label=f"v_max = {lim.v_max:g} m/s")
    if lim.v_min > 0:
        ax_speed.axhline(lim.v_min, color="red", linestyle=":", label=f"v_min = {lim.v_min:g} m/s")
    ax_speed.set_ylabel("speed (m/s)")
    ax_speed.set_ylim(bottom=0)
    if lim.has_turn_limit:
        ax_turn.axhline(lim.turn_max_deg, color="red", linestyle="--", label=f"alpha_max = {lim.turn_max_deg:g} deg")
    else:
        ax_turn.set_title("no turning limit (alpha_max = 180 deg)", fontsize=9, loc="right")
    ax_turn.set_ylabel("turn angle (deg)")
    if lim.has_climb_limit:
        ax_climb.axhline(lim.climb_max_deg, color="red", linestyle="--", label=f"phi_max = {lim.climb_max_deg:g} deg")
    else:
        ax_climb.set_title("no climbing limit (phi_max = 90 deg)", fontsize=9, loc="right")
    ax_climb.set_ylabel("climb angle |.| (deg)")
    ax_climb.set_xlabel("leg n (from waypoint n-1 to n)")
    for ax in (ax_speed, ax_turn, ax_climb):
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.suptitle("Speed, turn and climb per leg against the limits\n" + _subtitle(solution), fontsize=11)
    fig.tight_layout()
    return fig


# --------------------------------------------------------------------------- missions


def _vehicle_plan(mission: Any):
    """The VehiclePlan of a BuiltMission (or the VehiclePlan itself)."""
    if hasattr(mission, "mission") and isinstance(mission.mission, list):
        return mission
    for attr in ("plan", "vehicle_plan"):
        plan = getattr(mission, attr, None)
        if plan is not None and hasattr(plan, "mission"):
            return plan
    raise TypeError(f"not a mission: {type(mission).__name__} has no VehiclePlan")


#: Frames whose z is a height above mean sea level (here: ellipsoidal height, as the geoid is not modelled).
_AMSL_FRAMES = frozenset({mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT})


def mission_points_enu(plan, scenario: Scenario, uav_index: int) -> np.ndarray:
    """The positional mission items of a VehiclePlan, in mission order, as (M, 3) ENU metres.

    ``MAV_FRAME_GLOBAL(_INT)`` items (ArduPilot's home at seq 0) carry an
    absolute height; the relative-altitude (and terrain) frames a height above
    home, whose ellipsoidal height comes from the plan, else from the scenario.
    """
    items = [it for it in plan.mission if it.is_global and (it.x != 0 or it.y != 0)]
    if not items:
        return np.zeros((0, 3))
    if plan.home_lat_lon_alt is not None:
        home_height = float(plan.home_lat_lon_alt[2])
    else:
        home_height = float(enu_points_to_geodetic(scenario.uav_homes[uav_index].reshape(1, 3), scenario.origin)[0, 2])
    lat = np.array([it.lat_deg for it in items])
    lon = np.array([it.lon_deg for it in items])
    height = np.array([it.z if it.frame in _AMSL_FRAMES else home_height + it.z for it in items])
    e, n, u = geodetic_to_enu(lat, lon, height, scenario.origin)
    return np.column_stack([e, n, u])


def mission_waypoints(solution: Solution, scenario: Scenario, missions: Iterable[Any]) -> Figure:
    """Top view and altitude of each UAV's mission items over its optimized path."""
    fig = Figure(figsize=(12.0, 5.5))
    ax_top, ax_alt = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.2, 1.0]})
    colours = uav_colours(len(solution.uav_names))
    index = {name: u for u, name in enumerate(solution.uav_names)}
    for u, (name, colour) in enumerate(zip(solution.uav_names, colours)):
        q = solution.trajectories[u]
        ax_top.plot(q[:, 0], q[:, 1], "-", color=colour, alpha=0.4, linewidth=3, label=f"{name} optimized")
        ax_alt.plot(q[:, 0], q[:, 2], "-", color=colour, alpha=0.4, linewidth=3, label=f"{name} optimized")
    for mission in missions:
        plan = _vehicle_plan(mission)
        uav = index.get(plan.name)
        if uav is None:
            continue
        pts = mission_points_enu(plan, scenario, uav)
        colour = colours[uav]
        ax_top.plot(pts[:, 0], pts[:, 1], "--", marker="D", markersize=4, color=colour, linewidth=1,
                    label=f"{plan.name} mission ({len(plan.mission)} items, {plan.firmware.value if hasattr(plan.firmware, 'value') else plan.firmware})")
        ax_alt.plot(pts[:, 0], pts[:, 2], "--", marker="D", markersize=4, linewidth=1, color=colour, label=f"{plan.name} mission items")
    g = scenario.gt_positions
    ax_top.scatter(g[:, 0], g[:, 1], marker="^", s=70, color=GT_COLOUR, edgecolor="black", label="ground terminal", zorder=4)
    for j in range(scenario.n_jammers):
        radius = float(scenario.jammer_radii[j])
        c = scenario.jammer_positions[j]
        ax_top.scatter(c[0], c[1], marker="X", s=70, color=JAMMER_COLOUR, label="jammer estimate" if j == 0 else None, zorder=4)
        if radius > 0:
            ax_top.add_patch(Circle(c[:2], radius, facecolor=JAMMER_COLOUR, alpha=0.15, edgecolor=JAMMER_COLOUR))
    ax_top.set_aspect("equal", adjustable="datalim")
    ax_top.set_xlabel("x east (m)")
    ax_top.set_ylabel("y north (m)")
    ax_top.set_title("Mission waypoints over the optimized path (top view)", fontsize=10)
    ax_top.legend(fontsize=7, loc="best")
    ax_alt.set_xlabel("x east (m)")
    ax_alt.set_ylabel("z up (m)")
    ax_alt.set_title("Mission items over the optimized path (side view x-z)", fontsize=10)
    ax_alt.legend(fontsize=7, loc="best")
    for ax in (ax_top, ax_alt):
        ax.grid(True, alpha=0.3)
    fig.suptitle("Simplified missions\n" + _subtitle(solution), fontsize=11)
    fig.tight_layout()
    return fig
