"""The state publisher's caption follows the gait by the time it applies from."""

from tuna_description.state import GaitHistory


def test_the_caption_shows_the_gait_that_drove_the_fish_up_to_its_time():
    h = GaitHistory()
    assert not h and h.at(1.0) is None
    h.add(0.0, {'frequency': 3.0})
    assert h.at(0.0) == {'frequency': 3.0}   # the first gait, also at its own instant
    h.add(6.0, {'frequency': 2.0})
    assert h.at(6.0) == {'frequency': 3.0}   # up to 6 s the fish swam the first one
    assert h.at(6.2) == {'frequency': 2.0}
    h.add(4.0, {'frequency': 1.0})           # arrival order does not matter
    assert h.at(5.0) == {'frequency': 1.0} and h.at(7.0) == {'frequency': 2.0}
