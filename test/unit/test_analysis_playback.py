"""The replay plan: recorded timing scaled by the rate, start offset, topic choice, loop, bad options."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from surge_sil.analysis.synthetic import write_signal_bag
from surge_sil.bags.reader import open_bag
from surge_sil.interface import encode_clock
from surge_sil.nodes.playback import PlaybackOptions, ReplayError, playback


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory):
    path = tmp_path_factory.mktemp("plan") / "plan"
    stamps = np.arange(100, dtype=np.int64) * 10_000_000  # 1 s at 100 Hz
    write_signal_bag(
        path, stamps, {"/surge/true_speed": np.arange(100.0), "/surge/thrust_cmd": -np.arange(100.0)}
    )
    return open_bag(path)


def test_offsets_follow_log_time_over_rate_from_the_start_offset(bag) -> None:
    items = list(playback(bag, PlaybackOptions(rate=2.0, start_offset=0.5, topics=("/surge/true_speed",))))
    assert [i.topic for i in items] == ["/surge/true_speed"] * 50
    assert [i.bag_time_ns for i in items] == list(range(500_000_000, 1_000_000_000, 10_000_000))
    np.testing.assert_allclose([i.wall_offset_s for i in items], np.arange(50) * 0.005, atol=1e-12)


def test_all_topics_in_time_order_and_clock_replaced_when_generated(bag) -> None:
    topics = {i.topic for i in playback(bag, PlaybackOptions())}
    assert topics == {"/surge/true_speed", "/surge/thrust_cmd", "/clock"}
    assert "/clock" not in {i.topic for i in playback(bag, PlaybackOptions(clock=True))}
    stamps = [i.bag_time_ns for i in playback(bag, PlaybackOptions())]
    assert stamps == sorted(stamps)


def test_loop_repeats_with_increasing_offsets(bag) -> None:
    items = list(
        itertools.islice(playback(bag, PlaybackOptions(loop=True, topics=("/surge/thrust_cmd",))), 250)
    )
    assert [i.bag_time_ns for i in items[:100]] == [i.bag_time_ns for i in items[100:200]]
    offsets = [i.wall_offset_s for i in items]
    assert offsets == sorted(offsets) and offsets[200] == pytest.approx(2 * 0.99)


@pytest.mark.parametrize(
    ("options", "message"),
    [
        (PlaybackOptions(rate=0), "--rate must be positive"),
        (PlaybackOptions(start_offset=-1), "--start-offset must be a finite"),
        (PlaybackOptions(start_offset=float("nan")), "--start-offset must be a finite"),
        (PlaybackOptions(start_offset=float("inf")), "--start-offset must be a finite"),
        (PlaybackOptions(start_offset=1.5), "--start-offset 1.5 s is past the last message .* 0.99 s after"),
        (PlaybackOptions(start_offset=1.5, loop=True), "--start-offset 1.5 s is past the last message"),
        (PlaybackOptions(topics=("/nope",)), "no topic /nope; the bag has: /surge/true_speed"),
    ],
)
def test_bad_options_are_refused_with_a_clear_message(bag, options: PlaybackOptions, message: str) -> None:
    """An offset past the end is refused: with --loop, passes that played nothing spun on, unstoppable."""
    with pytest.raises(ReplayError, match=message):
        list(itertools.islice(playback(bag, options), 1))


def test_clock_payload_is_a_valid_clock_message() -> None:
    from rosbags.typesys import Stores, get_typestore

    clock = get_typestore(Stores.ROS2_JAZZY).deserialize_cdr(
        encode_clock(3_000_000_123), "rosgraph_msgs/msg/Clock"
    )
    assert (clock.clock.sec, clock.clock.nanosec) == (3, 123)


def test_clock_past_what_a_ros_time_holds_is_refused_in_one_line(tmp_path) -> None:
    stamps = (2**31 - 1) * 1_000_000_000 + np.arange(3, dtype=np.int64) * 500_000_000  # crosses 2038
    write_signal_bag(tmp_path / "late", stamps, {"/surge/true_speed": np.zeros(3)})
    late = open_bag(tmp_path / "late")
    assert len(list(playback(late, PlaybackOptions()))) == 6  # without --clock the times are only paced
    with pytest.raises(
        ReplayError, match=r"--clock: bag time 2147483648000000000 ns on /surge/true_speed"
    ) as caught:
        list(playback(late, PlaybackOptions(clock=True)))
    assert "\n" not in str(caught.value)
