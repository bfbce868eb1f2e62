"""A mission's ``route: lane`` reach keys (tasks.mission.parse_reaches): ``start`` and
``length_m`` (which a tiled policy's lane needs, tasks.deploy.reach.tiled_lane_route) and ``toward``
(which way from a start mid-lane) are
checked when the mission is read, each bad value one line naming its key."""

from __future__ import annotations

import pytest

from tasks.mission import parse_reaches

WHO = {"fsn-07": "north"}


def test_a_lane_takes_a_start_and_a_length():
    r = parse_reaches({"fsn-07": {"route": "lane", "half_width_m": 12, "start": [615020, 4222100], "length_m": 900}},
                      WHO)
    assert r == {"fsn-07": {"route": "lane", "half_width_m": 12.0, "start": [615020.0, 4222100.0], "length_m": 900.0}}


@pytest.mark.parametrize("extra, key", [({"start": [1.0]}, "reaches.fsn-07.start"),
                                        ({"start": "here"}, "reaches.fsn-07.start"),
                                        ({"start": [1.0, float("nan")]}, "reaches.fsn-07.start"),
                                        ({"length_m": 0}, "reaches.fsn-07.length_m"),
                                        ({"length_m": True}, "reaches.fsn-07.length_m")])
def test_a_bad_lane_key_is_refused_naming_it(extra, key):
    with pytest.raises(ValueError, match=rf"^{key} "):
        parse_reaches({"fsn-07": {"route": "lane", "half_width_m": 12, **extra}}, WHO)


def test_start_goes_with_a_lane_only():
    with pytest.raises(ValueError, match=r"^reaches.fsn-07.start/length_m go with route: lane"):
        parse_reaches({"fsn-07": {"route": [[0, 0], [10, 0]], "half_width_m": 12, "start": [0, 0]}}, WHO)


def test_toward_says_which_way_from_start():
    r = parse_reaches({"fsn-07": {"route": "lane", "half_width_m": 12, "start": [615020, 4222100], "length_m": 900,
                                  "toward": [615020, 4230000]}}, WHO)
    assert r["fsn-07"]["toward"] == [615020.0, 4230000.0]
    with pytest.raises(ValueError, match=r"^reaches.fsn-07.toward must be one \[x, y\] point"):
        parse_reaches({"fsn-07": {"route": "lane", "half_width_m": 12, "start": [0, 0], "toward": [1, "n"]}}, WHO)
    with pytest.raises(ValueError, match=r"^reaches.fsn-07.toward says which way .* give start"):
        parse_reaches({"fsn-07": {"route": "lane", "half_width_m": 12, "toward": [0, 0]}}, WHO)
