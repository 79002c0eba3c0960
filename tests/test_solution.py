"""solution.json (version 1): what is written reads back the same, and bad files are named precisely."""

import json
from pathlib import Path

import numpy as np
import pytest

from mavplan.errors import InputError
from mavplan.model import NO_GT
from mavplan.scenario import load_scenario
from mavplan.solution import IterationRecord, Solution, read_solution, scenario_of, write_solution

PAPER = Path(__file__).resolve().parents[1] / "missions" / "paper.yaml"


@pytest.fixture()
def straight_solution():
    s = load_scenario(PAPER)
    n = s.n_slots
    t = np.linspace(0.0, 1.0, n + 1)[None, :, None]
    q = s.starts[:, None, :] + t * (s.ends - s.starts)[:, None, :]
    q[1, :, 2] -= 50.0 * np.sin(np.pi * t[0, :, 0])  # keep the crossing paths apart
    schedule = np.full((n, 2), NO_GT)
    schedule[:, 0] = 2
    schedule[: n // 2, 1] = 0
    power = np.full((4, n), 0.2)
    return s, Solution(
        scenario_name=s.name, scheme="no-opt", slot_s=s.slot_s, uav_names=list(s.uav_names), trajectories=q,
        gt_names=list(s.gt_names), schedule=schedule, power_w=power, throughput_bits_per_hz=12.5,
        history=[IterationRecord(0, 12.5, 0.01)], scenario_document=s.document,
    )


def test_round_trip_keeps_every_array(tmp_path, straight_solution):
    scenario, sol = straight_solution
    path = write_solution(sol, tmp_path / "solution.json")
    back = read_solution(path)
    assert np.allclose(back.trajectories, sol.trajectories, atol=1e-6)
    assert np.array_equal(back.schedule, sol.schedule)
    assert np.array_equal(back.power_w, sol.power_w)
    assert back.history[0].throughput_bits_per_hz == 12.5
    assert scenario_of(back).name == scenario.name


def test_file_follows_design_md_layout(tmp_path, straight_solution):
    _, sol = straight_solution
    data = json.loads(write_solution(sol, tmp_path / "s.json").read_text())
    assert data["version"] == 1
    assert len(data["schedule"]) == sol.n_slots
    assert data["schedule"][0] == {"uav1": "gt3", "uav2": "gt1"}
    assert data["schedule"][-1] == {"uav1": "gt3", "uav2": None}
    assert len(data["uavs"][0]["trajectory_enu_m"]) == sol.n_slots + 1
    assert set(data["power_w"]) == {"gt1", "gt2", "gt3", "gt4"}


def test_bad_solution_names_the_key(tmp_path, straight_solution):
    _, sol = straight_solution
    data = sol.to_json()
    data["schedule"][3]["uav1"] = "gt9"
    data["power_w"]["gt2"] = data["power_w"]["gt2"][:-1]
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(InputError) as err:
        read_solution(path)
    text = err.value.render()
    assert "schedule[3].uav1: got 'gt9'" in text
    assert "power_w.gt2" in text


def test_wrong_version_is_refused(tmp_path):
    path = tmp_path / "v2.json"
    path.write_text(json.dumps({"version": 2}))
    with pytest.raises(InputError, match="version: got 2, expected 1"):
        read_solution(path)
