"""StampJoin: the one "buffer by stamp, step while the next sample is in" join of the loop."""

from __future__ import annotations

import pytest

pytest.importorskip("rclpy")

from surge_sil.nodes.base import StampJoin  # noqa: E402


def test_join_steps_in_stamp_order_whatever_the_arrival_order() -> None:
    join = StampJoin(["u", "d"])
    assert join.put("d", 1, 10.0) and join.put("d", 0, 0.5) and join.put("u", 1, 2.0)
    assert not join.ready() and join.missing() == ["u"]
    join.put("u", 0, 1.0)
    assert [join.take() for _ in range(2)] == [(0, (1.0, 0.5)), (1, (2.0, 10.0))]
    assert not join.ready() and join.next == 2


def test_join_refuses_used_samples_and_skips_lost_ones() -> None:
    join = StampJoin(["r", "y"])
    join.put("r", 0, 1.0)
    join.put("y", 0, 0.0)
    join.take()
    assert not join.put("y", 0, 3.0)  # already used
    join.put("r", 1, 1.0)
    join.put("r", 3, 1.0)
    join.put("y", 3, 0.2)
    join.skip_to(3)
    assert not join.has("r", 1) and join.take() == (3, (1.0, 0.2))
