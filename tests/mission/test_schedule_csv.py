"""``schedule.csv`` and ``power.csv``: one row per slot and UAV, rates from the model, exact read-back."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from mavplan.errors import InputError
from mavplan.mission.schedule_csv import (
    SCHEDULE_COLUMNS,
    read_power_csv,
    read_schedule_csv,
    schedule_rows,
    write_power_csv,
    write_schedule_csv,
)
from mavplan.model import gt_gain, hemisphere_distance


def test_one_row_per_slot_and_uav_with_the_documented_columns(paper_solution, paper_scenario, tmp_path):
    path = write_schedule_csv(paper_solution, paper_scenario, tmp_path / "schedule.csv")
    with path.open() as handle:
        table = list(csv.reader(handle))
    assert tuple(table[0]) == SCHEDULE_COLUMNS
    assert len(table) - 1 == paper_solution.n_slots * len(paper_solution.uav_names)
    assert [r[0] for r in table[1:3]] == ["1", "1"] and [r[3] for r in table[1:3]] == ["uav1", "uav2"]


def test_slot_times_and_served_waypoint(paper_solution, paper_scenario):
    rows = schedule_rows(paper_solution, paper_scenario)
    row = next(r for r in rows if r.slot == 7 and r.uav == "uav2")
    assert (row.t_start_s, row.t_end_s) == (3.0, 3.5)
    assert (row.x_m, row.y_m, row.z_m) == tuple(paper_solution.trajectories[1, 7])


def test_rate_is_the_worst_case_over_the_uncertainty_regions(paper_solution, paper_scenario):
    s = paper_scenario
    row = next(r for r in schedule_rows(paper_solution, s) if r.slot == 5 and r.uav == "uav1")
    q = paper_solution.trajectories[0, 5]
    k = s.gt_names.index(row.gt)
    rho = hemisphere_distance(q, s.jammer_positions, s.jammer_radii)
    interference = float(np.sum(s.jammer_powers * s.radio.beta0 / rho**2))
    snr = row.power_w * float(gt_gain(q, s.gt_positions[k], s.radio.beta0)) / (s.radio.noise_w + interference)
    assert row.rate_bits_per_s_per_hz == pytest.approx(np.log2(1 + snr), rel=1e-12)
    assert row.throughput_bits_per_hz == pytest.approx(row.rate_bits_per_s_per_hz * 0.5, rel=1e-12)


def test_rows_sum_to_the_solution_throughput(paper_solution, paper_scenario):
    total = sum(r.throughput_bits_per_hz for r in schedule_rows(paper_solution, paper_scenario))
    assert total == pytest.approx(paper_solution.throughput_bits_per_hz, rel=1e-9)


def test_a_uav_hearing_nobody_has_empty_gt_power_and_zero_rate(paper_solution, paper_scenario, tmp_path):
    last = [r for r in schedule_rows(paper_solution, paper_scenario) if r.slot == paper_solution.n_slots]
    assert all(r.gt is None and r.power_w is None and r.rate_bits_per_s_per_hz == 0.0 for r in last)
    text = write_schedule_csv(paper_solution, paper_scenario, tmp_path / "s.csv").read_text().splitlines()[-1]
    assert text.split(",")[4:6] == ["", ""]


def test_mission_seq_comes_from_the_slot_map_and_is_empty_without_one(paper_solution, paper_scenario):
    n = paper_solution.n_slots
    seqs = {"uav1": [3 + i // 10 for i in range(n)]}
    rows = schedule_rows(paper_solution, paper_scenario, seqs)
    assert [r.mission_seq for r in rows if r.uav == "uav1"][:11] == [3] * 10 + [4]
    assert all(r.mission_seq is None for r in rows if r.uav == "uav2")


def test_schedule_reads_back_row_for_row(paper_solution, paper_scenario, tmp_path):
    seqs = {u: list(range(paper_solution.n_slots)) for u in paper_solution.uav_names}
    rows = schedule_rows(paper_solution, paper_scenario, seqs)
    path = write_schedule_csv(paper_solution, paper_scenario, tmp_path / "schedule.csv", seqs)
    assert read_schedule_csv(path) == rows


def test_power_table_is_slot_by_gt_and_reads_back_exactly(paper_solution, tmp_path):
    path = write_power_csv(paper_solution, tmp_path / "power.csv")
    lines = path.read_text().splitlines()
    assert lines[0] == "slot,t_start_s,t_end_s,gt1,gt2,gt3,gt4"
    assert len(lines) == 1 + paper_solution.n_slots
    names, power = read_power_csv(path)
    assert names == paper_solution.gt_names
    np.testing.assert_array_equal(power, paper_solution.power_w)


def test_reader_names_the_line_and_column_of_a_bad_cell(paper_solution, paper_scenario, tmp_path):
    path = write_schedule_csv(paper_solution, paper_scenario, tmp_path / "schedule.csv")
    lines = path.read_text().splitlines()
    cells = lines[3].split(",")
    cells[6] = "fast"
    lines[3] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError) as err:
        read_schedule_csv(path)
    assert [p.path for p in err.value.problems] == ["line 4 rate_bits_per_s_per_hz"]


def test_the_checkers_rates_give_the_same_table_without_recomputing(paper_solution, paper_scenario, monkeypatch):
    """``mavplan plan`` hands the checker's worst-case rates to the table: same text, no second computation."""
    import mavplan.check
    from mavplan.check import check_solution
    from mavplan.mission.schedule_csv import schedule_csv_text

    report = check_solution(paper_solution, paper_scenario)
    assert report.slot_rates is not None and report.slot_rates.shape == paper_solution.schedule.shape
    computed = schedule_csv_text(schedule_rows(paper_solution, paper_scenario))

    def refuse(*args, **kwargs):
        raise AssertionError("worst-case rates computed a second time")

    monkeypatch.setattr(mavplan.check, "worst_case_rates", refuse)
    assert schedule_csv_text(schedule_rows(paper_solution, paper_scenario, rates=report.slot_rates)) == computed
    with pytest.raises(ValueError, match="shape"):
        schedule_rows(paper_solution, paper_scenario, rates=report.slot_rates[:-1])
