"""vrbi_ros.engine.numbering: the one place where 0-based array indices become the car and
wheelset numbers a user sees (from 1), and back; exact answers."""

import pytest

from vrbi_ros.engine import numbering as N


def test_numbers_start_at_1_and_indices_at_0():
    assert (N.FIRST, N.NO_PLACE) == (1, 0)
    assert [N.number(i) for i in range(4)] == [1, 2, 3, 4]
    assert [N.index(n) for n in (1, 2, 3, 4)] == [0, 1, 2, 3]
    assert N.number(None) is None
    assert all(N.index(N.number(i)) == i for i in range(100))


def test_place_and_flat_place():
    """Index (2, 1) is car 3, wheelset 2; position 9 of a flat per-wheelset array of 4 per car
    (car-major: 2 * 4 + 1) is the same wheelset."""
    assert N.place(2, 1) == {"car": 3, "wheelset": 2}
    assert N.place(None, None) == {"car": None, "wheelset": None}
    assert N.flat_place(9, 4) == (3, 2)
    assert N.flat_place(0, 4) == (1, 1) and N.flat_place(59, 4) == (15, 4)


@pytest.mark.parametrize("bad", [0, -1])
def test_a_number_below_1_is_no_place(bad):
    with pytest.raises(ValueError, match="numbered from 1"):
        N.index(bad)


def test_a_negative_index_is_refused():
    with pytest.raises(ValueError, match=">= 0"):
        N.number(-1)
