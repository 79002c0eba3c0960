"""Figures of a plan: every figure drawn from a paper-scenario solution, labelled, not blank."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from matplotlib.image import imread
from pymavlink.dialects.v20 import common as mavlink

from mavplan import model
from mavplan.cli import cli
from mavplan.geodesy import enu_points_to_geodetic
from mavplan.mission.builder import build_vehicle_plans
from mavplan.mission.items import Firmware, MissionItem, VehiclePlan, deg_to_e7
from mavplan.report import build_figures, figure_png, mission_points_enu, write_figures
from mavplan.scenario import load_scenario
from mavplan.solution import write_solution

PAPER = Path(__file__).resolve().parents[1] / "missions" / "paper.yaml"

EXPECTED = {
    "trajectories_3d", "top_view", "side_view", "altitude", "uav_distance",
    "power", "schedule", "convergence", "kinematics",
}


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(PAPER)


@pytest.fixture(scope="module")
def solution(paper_joint):
    """Algorithm 1 on the paper's scenario (solved once per session in tests/conftest.py)."""
    return paper_joint[1]


@pytest.fixture(scope="module")
def built_missions(solution, scenario):
    return build_vehicle_plans(solution, scenario)


@pytest.fixture(scope="module")
def figures(solution, scenario):
    """The figures, built once for the tests that only read them."""
    return build_figures(solution, scenario)


def _hand_made_plan(solution, scenario, u: int) -> VehiclePlan:
    """Every 5th waypoint of UAV u as NAV_WAYPOINT items at relative altitude, home at seq 0."""
    home = enu_points_to_geodetic(scenario.uav_homes[u].reshape(1, 3), scenario.origin)[0]
    pts = solution.trajectories[u][::5]
    geo = enu_points_to_geodetic(pts, scenario.origin)
    frame = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    items = [MissionItem(0, mavlink.MAV_FRAME_GLOBAL_INT, mavlink.MAV_CMD_NAV_WAYPOINT, x=deg_to_e7(home[0]), y=deg_to_e7(home[1]), z=float(home[2]))]
    items += [
        MissionItem(i + 1, frame, mavlink.MAV_CMD_NAV_WAYPOINT, x=deg_to_e7(lat), y=deg_to_e7(lon), z=float(h - home[2]))
        for i, (lat, lon, h) in enumerate(geo)
    ]
    return VehiclePlan(solution.uav_names[u], Firmware.ARDUPILOT, mission=items, home_lat_lon_alt=tuple(home))


def _pixels(png: bytes, tmp_path: Path) -> np.ndarray:
    path = tmp_path / "f.png"
    path.write_bytes(png)
    return imread(path)


def _labels(fig) -> list[str]:
    out = []
    for ax in fig.axes:
        out += [ax.get_xlabel(), ax.get_ylabel()]
        if hasattr(ax, "get_zlabel"):
            out.append(ax.get_zlabel())
    return [s for s in out if s]


def test_every_figure_of_the_paper_is_built(figures):
    assert set(figures) == EXPECTED


@pytest.mark.parametrize(
    "name, labels",
    [
        ("trajectories_3d", ["x east (m)", "y north (m)", "z up (m)"]),
        ("top_view", ["x east (m)", "y north (m)"]),
        ("side_view", ["x east (m)", "z up (m)"]),
        ("altitude", ["time t (s)", "altitude z (m)"]),
        ("uav_distance", ["time t (s)", "UAV-to-UAV distance (m)"]),
        ("power", ["time t (s)", "gt1 power (W)", "gt4 power (W)"]),
        ("schedule", ["ground terminal"]),
        ("convergence", ["BCD iteration", "worst-case throughput (bit/Hz)"]),
        ("kinematics", ["speed (m/s)", "turn angle (deg)", "climb angle |.| (deg)"]),
    ],
)
def test_figure_axes_carry_labels_with_units_and_a_legend(figures, name, labels):
    fig = figures[name]
    found = _labels(fig)
    for label in labels:
        assert label in found, (name, found)
    assert fig.legends or any(ax.get_legend() is not None for ax in fig.axes)
    assert fig.axes[0].get_title() or fig.get_suptitle()


def test_figures_are_written_as_png_files_that_are_not_blank(solution, scenario, tmp_path):
    paths = write_figures(solution, scenario, tmp_path / "figures")
    assert {p.stem for p in paths} == EXPECTED
    for path in paths:
        assert path.suffix == ".png" and path.parent == tmp_path / "figures"
        pixels = imread(path)[..., :3]
        assert pixels.shape[0] > 300 and pixels.shape[1] > 500, path.name
        assert pixels.std() > 0.05, path.name
        colours = {tuple(c) for c in (pixels.reshape(-1, 3) * 255).round().astype(int)[::7]}
        assert len(colours) > 20, path.name
    assert not list((tmp_path / "figures").glob(".*.tmp"))  # atomic writes leave no temporaries


def test_distance_figure_shows_waypoint_and_between_waypoint_minimum_against_d_min(figures, solution, scenario):
    ax = figures["uav_distance"].axes[0]
    _, at_waypoints = model.pair_distances(solution.trajectories)
    dots = next(line for line in ax.get_lines() if line.get_label() == "uav1-uav2 at waypoints")
    assert np.allclose(dots.get_ydata(), at_waypoints[0])
    d_min = next(line for line in ax.get_lines() if line.get_label().startswith("d_min"))
    assert d_min.get_ydata()[0] == scenario.limits.d_min
    labels = ax.get_legend_handles_labels()[1]
    assert "uav1-uav2 minimum between waypoints" in labels


def test_schedule_heatmap_colours_each_cell_by_the_serving_uav(figures, solution):
    fig = figures["schedule"]
    mesh = fig.axes[0].collections[0]
    cells = np.asarray(mesh.get_array()).reshape(len(solution.gt_names), solution.n_slots)
    expected = np.zeros_like(cells)
    for n in range(solution.n_slots):
        for u in range(len(solution.uav_names)):
            k = solution.schedule[n, u]
            if k != model.NO_GT:
                expected[k, n] = u + 1
    assert np.array_equal(cells, expected)
    legend = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert legend == ["served by uav1", "served by uav2", "not scheduled"]


def test_power_figure_draws_peak_and_mean_limits_for_every_gt(figures, scenario):
    fig = figures["power"]
    assert len(fig.axes) == scenario.n_gts
    for ax in fig.axes:
        values = {line.get_label(): line.get_ydata()[0] for line in ax.get_lines()}
        assert values["p_peak = 0.5 W"] == 0.5 and values["p_mean = 0.2 W"] == 0.2


def test_mission_items_convert_back_to_the_optimized_waypoints(solution, scenario):
    plan = _hand_made_plan(solution, scenario, 1)
    points = mission_points_enu(plan, scenario, 1)
    expected = np.vstack([scenario.uav_homes[1], solution.trajectories[1][::5]])
    assert np.abs(points - expected).max() < 0.02  # degE7 rounding: ~1 cm


def test_missions_figure_draws_the_built_missions_over_the_optimized_path(solution, scenario, built_missions, tmp_path):
    figures = build_figures(solution, scenario, missions=built_missions)
    assert set(figures) == EXPECTED | {"missions"}
    top, side = figures["missions"].axes
    for built in built_missions:
        positional = [it for it in built.plan.mission if it.is_global and (it.x or it.y)]
        line = next(line for line in top.get_lines() if line.get_label().startswith(f"{built.name} mission"))
        assert len(line.get_xdata()) == len(positional) > 2
        # the kept waypoints of the timed part come back onto the optimized path's rows
        seq_of = {it.seq: i for i, it in enumerate(positional)}
        points = mission_points_enu(built.plan, scenario, built.uav_index)
        path = solution.trajectories[built.uav_index]
        assert built.seq_of_row
        for row, seq in built.seq_of_row.items():
            assert np.linalg.norm(points[seq_of[seq]] - path[row]) < 0.05
        if built.plan.firmware is Firmware.ARDUPILOT:  # home at seq 0, absolute height
            assert np.linalg.norm(points[0] - scenario.uav_homes[built.uav_index]) < 0.05
    assert _pixels(figure_png(figures["missions"]), tmp_path).std() > 0.05


def test_report_command_writes_the_figures_next_to_the_solution(solution, tmp_path):
    write_solution(solution, tmp_path / "solution.json")
    result = CliRunner().invoke(cli, ["report", str(tmp_path / "solution.json")])
    assert result.exit_code == 0, result.output
    assert {p.stem for p in (tmp_path / "figures").glob("*.png")} == EXPECTED | {"missions"}


def test_report_command_without_missions_writes_to_the_given_directory(solution, tmp_path):
    write_solution(solution, tmp_path / "solution.json")
    result = CliRunner().invoke(cli, ["report", str(tmp_path), "--no-missions", "-o", str(tmp_path / "figs")])
    assert result.exit_code == 0, result.output
    assert {p.stem for p in (tmp_path / "figs").glob("*.png")} == EXPECTED


def test_report_command_on_a_missing_solution_exits_2(tmp_path):
    result = CliRunner().invoke(cli, ["report", str(tmp_path / "nope.json")])
    assert result.exit_code == 2
    assert "SOLUTION" in result.output and "Traceback" not in result.output


@pytest.fixture(scope="module")
def swarm_straight():
    """missions/swarm.yaml (6 UAVs, 24 GTs) flown on straight lines; every 5 slots each UAV hears the next GT in turn."""
    from mavplan.solution import Solution

    swarm = load_scenario(PAPER.parent / "swarm.yaml")
    f = np.linspace(0.0, 1.0, swarm.n_slots + 1)[None, :, None]
    q = swarm.starts[:, None, :] + f * (swarm.ends - swarm.starts)[:, None, :]
    schedule = np.full((swarm.n_slots, swarm.n_uavs), model.NO_GT)
    for n in range(swarm.n_slots):
        schedule[n] = [(n // 5 * swarm.n_uavs + u) % swarm.n_gts for u in range(swarm.n_uavs)]
    solution = Solution(
        scenario_name=swarm.name, scheme="no-opt", slot_s=swarm.slot_s, uav_names=list(swarm.uav_names), trajectories=q,
        gt_names=list(swarm.gt_names), schedule=schedule,
        power_w=np.full((swarm.n_gts, swarm.n_slots), swarm.radio.p_mean_w), throughput_bits_per_hz=0.0,
    )
    return swarm, solution


def _inside(inner, outer) -> bool:
    return inner.x0 >= outer.x0 - 1 and inner.x1 <= outer.x1 + 1 and inner.y0 >= outer.y0 - 1 and inner.y1 <= outer.y1 + 1


def test_power_figure_of_many_gts_keeps_its_legend_and_title_inside_and_clear_of_the_panels(swarm_straight):
    from mavplan.report import gt_power

    swarm, solution = swarm_straight
    fig = gt_power(solution, swarm)
    figure_png(fig)  # lays the figure out
    renderer = fig.canvas.get_renderer()
    legend = fig.legends[0].get_window_extent(renderer)
    title = fig._suptitle.get_window_extent(renderer)
    assert len(fig.axes) == 24
    assert _inside(legend, fig.bbox) and _inside(title, fig.bbox)
    assert legend.y1 <= min(ax.get_tightbbox(renderer).y0 for ax in fig.axes)  # below every panel
    assert title.y0 >= max(ax.get_tightbbox(renderer).y1 for ax in fig.axes)  # above every panel and its title


def test_distance_figure_of_many_uavs_shows_the_closest_pair_not_a_legend_entry_per_pair(swarm_straight):
    from mavplan.report import uav_distance

    swarm, solution = swarm_straight
    q = solution.trajectories
    ax = uav_distance(solution, swarm).axes[0]
    labels = ax.get_legend_handles_labels()[1]
    assert labels == ["each of the 15 pairs", "closest pair at waypoints", "closest pair, minimum between waypoints", "d_min = 30 m"]
    _, at_waypoints = model.pair_distances(q)
    dots = next(line for line in ax.get_lines() if line.get_label() == "closest pair at waypoints")
    np.testing.assert_allclose(dots.get_ydata(), at_waypoints.min(axis=0))
    assert "closest approach" in ax.get_title()
