"""Playback plan of a bag: which records to publish, on which topic, at what wall-clock offset.

Pure logic (no rclpy), used by ``replay_node`` (and so by ``surge-sil replay``): messages keep their
serialized payloads, are paced by their recorded log time divided by ``rate``, start at
``start_offset`` seconds into the bag, and optionally loop.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

from surge_sil.bags.reader import Bag
from surge_sil.core.errors import SurgeSilError
from surge_sil.interface import MAX_STAMP_NS, TOPIC_CLOCK
from surge_sil.interface.ranges import out_of_range

DEFAULT_DELAY_S = 2.0  # longest wait for subscribers to match before playing


class ReplayError(SurgeSilError):
    """A replay request cannot be carried out (bad rate, unknown topic, ...)."""


@dataclass(frozen=True)
class PlaybackOptions:
    """The ``ros2 bag play``-like options."""

    rate: float = 1.0
    loop: bool = False
    start_offset: float = 0.0
    topics: Sequence[str] = ()
    clock: bool = False

    def validate(self, bag: Bag) -> list[str]:
        """Check the options against the bag; return the topics to play, in the bag's order."""
        if not self.rate > 0:
            raise ReplayError(f"--rate must be positive, got {self.rate:g}")
        if reason := out_of_range("--start-offset", self.start_offset, (0.0, math.inf), unit=" s"):
            raise ReplayError(reason)
        unknown = [topic for topic in self.topics if topic not in bag.topics]
        if unknown:
            raise ReplayError(
                f"{bag.path}: no topic {', '.join(unknown)}; the bag has: {bag.describe_topics()}"
            )
        chosen = [t for t in bag.topics if not self.topics or t in self.topics]
        if self.clock:  # /clock is generated from bag time; the recorded one would duplicate it
            chosen = [t for t in chosen if t != TOPIC_CLOCK]
        return chosen


@dataclass(frozen=True)
class Item:
    """One record to publish: bag time [ns], wall offset from playback start [s], topic, payload."""

    bag_time_ns: int
    wall_offset_s: float
    topic: str
    payload: bytes


def playback(bag: Bag, options: PlaybackOptions) -> Iterator[Item]:
    """Yield the records to publish in order with their wall-clock offsets (once, or forever with loop)."""
    topics = options.validate(bag)
    if not topics:
        return
    loop_start = 0.0
    while True:
        first: int | None = None
        last = None
        last_offset = 0.0
        played = False
        for topic, log_time, payload in bag.raw_messages(topics):
            if first is None:
                first = log_time
            last = log_time
            skipped = (log_time - first) / 1e9 - options.start_offset
            if skipped < 0:
                continue
            played = True
            if options.clock and log_time > MAX_STAMP_NS:
                raise ReplayError(
                    f"{bag.path}: --clock: bag time {log_time} ns on {topic} is past the last time a ROS "
                    "Clock can hold (int32 seconds: 2038-01-19); replay this bag without --clock"
                )
            last_offset = loop_start + skipped / options.rate
            yield Item(log_time, last_offset, topic, payload)
        if first is not None and last is not None and not played:  # with --loop it would spin on, silent
            raise ReplayError(
                f"--start-offset {options.start_offset:g} s is past the last message of the topics played, "
                f"{(last - first) / 1e9:g} s after their first"
            )
        if not options.loop or first is None:
            return
        loop_start = last_offset
