"""wh_rl.fleet.site: a site's stations and start cells from the config or the map file, flat cells and their
distances, and every fault of a cell one ShiftError naming the key."""

from __future__ import annotations

import pytest

from wh_rl.config.fleet import ShiftConfig, ShiftError
from wh_rl.fleet.site import build_site, check_cell, layout_stations
from wh_rl.warehouse.maps import load_layout


@pytest.fixture(scope="module")
def small():
    """The 10x10 map: walls round the edge, pathway rows 1, 5 and 8, racks between."""
    return load_layout("small")


def test_a_site_without_congestion_starts_its_vehicles_at_the_stations_in_turn(small):
    site = build_site(small, ShiftConfig(stations=[[8, 4], [1, 5]], vehicles=3, congestion=False))
    assert site.stations == (84, 15) and site.start_cells == (84, 15, 84)
    assert site.rc(84) == (8, 4) and site.width == 10
    assert site.rectilinear(84, 15) == 8  # 7 rows and 1 column, through the racks
    assert site.distance[84, 15] == 8 and site.distance[11, 18] == 7  # along pathway rows and aisles


def test_with_congestion_every_vehicle_parks_on_its_own_cell_off_the_tasks(small):
    site = build_site(small, ShiftConfig(stations=[[8, 4], [1, 5]], vehicles=4))
    candidate = small.task_candidate.flatten()
    assert len(set(site.start_cells)) == 4 and not any(bool(candidate[c]) for c in site.start_cells)
    assert not set(site.start_cells) & set(site.stations)


def test_the_stations_of_a_yaml_map_file(tmp_path):
    path = tmp_path / "site.yaml"
    path.write_text("name: mine\ncell_ft: 5\nmap: |\n  #####\n  #...#\n  #####\nstations: [[1, 3]]\n")
    assert layout_stations(str(path)) == [[1, 3]]
    assert layout_stations(str(tmp_path / "site.txt")) is None and layout_stations(None) is None


@pytest.mark.parametrize("row, col, candidate, message", [
    (0, 11, False, "shift.stations[0] (0, 11) is outside the 10x10 map of layout 'small'"),
    (0, 0, False, "shift.stations[0] (0, 0) is a wall, not a pathway cell of layout 'small'"),
    (2, 2, False, "shift.stations[0] (2, 2) is a storage rack, not a pathway cell of layout 'small'"),
    (1, 4, True, "shift.stations[0] (1, 4) is not a task candidate of layout 'small'"),
])
def test_a_bad_cell_names_its_key(small, row, col, candidate, message):
    with pytest.raises(ShiftError) as raised:
        check_cell(small, row, col, "shift.stations[0]", candidate=candidate)
    assert str(raised.value) == message


def test_bad_start_cells_name_the_key(small):
    with pytest.raises(ShiftError, match=r"^shift.start_cells: 1 cells for shift.vehicles=2 \(give at least one "):
        build_site(small, ShiftConfig(stations=[[8, 4]], vehicles=2, start_cells=[[1, 1]]))
    with pytest.raises(ShiftError, match=r"^shift.start_cells\[1\] \(1, 1\) is also vehicle 0's start cell"):
        build_site(small, ShiftConfig(stations=[[8, 4]], vehicles=2, start_cells=[[1, 1], [1, 1]]))
    with pytest.raises(ShiftError, match=r"^shift.stations: layout 'small' has no stations"):
        build_site(small, ShiftConfig(vehicles=2))
