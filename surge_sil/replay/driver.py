"""The regression's driver: a node that feeds a controller one recorded sample at a time (lockstep).

For each stamp (in order) it publishes the recorded /surge/reference and /surge/measured_speed payloads
unchanged, and the next sample only once the controller's /surge/thrust_cmd for this stamp is in; the
inputs and new commands go to the output bag. A RunNode: ``finished`` after the last command, failed
when the controller does not connect within ``startup_timeout_s`` or answer within ``timeout_s``.
"""

from __future__ import annotations

import time
from typing import Any

from surge_sil.bags.writer import BagWriter
from surge_sil.interface import (
    CONTROLLER_INPUTS,
    NS_PER_S,
    TOPIC_MEASURED_SPEED,
    TOPIC_REFERENCE,
    TOPIC_THRUST_CMD,
    TOPIC_TYPES,
    cdr_stamp_ns,
)
from surge_sil.nodes.base import BenchNode
from surge_sil.nodes.wire import BENCH_QOS, message_class

__all__ = ["RegressionDriver"]


class RegressionDriver(BenchNode):
    """Publishes recorded inputs sample by sample and collects the controller's commands by stamp."""

    def __init__(
        self,
        inputs: dict[str, dict[int, bytes]],
        out: BagWriter,
        timeout_s: float,
        startup_timeout_s: float,
        **node_kwargs: Any,
    ) -> None:
        super().__init__("surge_sil_regression", **node_kwargs)
        self.inputs = inputs
        self.out = out
        self.stamps = sorted(set(inputs[TOPIC_REFERENCE]) & set(inputs[TOPIC_MEASURED_SPEED]))
        self.timeout_ns = int(timeout_s * NS_PER_S)
        self.commands: dict[int, bytes] = {}
        self.connections = {
            topic: out.add_topic(topic, TOPIC_TYPES[topic])
            for topic in (*CONTROLLER_INPUTS, TOPIC_THRUST_CMD)
        }
        self.publishers_by_topic = {
            topic: self.create_publisher(message_class(TOPIC_TYPES[topic]), topic, BENCH_QOS)
            for topic in CONTROLLER_INPUTS
        }
        command_class = message_class(TOPIC_TYPES[TOPIC_THRUST_CMD])
        self.create_subscription(command_class, TOPIC_THRUST_CMD, self._on_command, BENCH_QOS, raw=True)
        self.index = -1  # sample published last; -1 while the controller connects
        self.deadline = time.monotonic_ns() + int(startup_timeout_s * NS_PER_S)
        self.open_when_matched(list(self.publishers_by_topic.values()), 1, self._send_next)

    def _send_next(self) -> None:
        self.index += 1
        if self.index >= len(self.stamps):
            self.finished = True
            return
        stamp = self.stamps[self.index]
        for topic in CONTROLLER_INPUTS:
            payload = self.inputs[topic][stamp]
            self.publishers_by_topic[topic].publish(payload)
            self.out.write(self.connections[topic], stamp, payload)
        self.deadline = time.monotonic_ns() + self.timeout_ns

    def _on_command(self, payload: bytes) -> None:
        stamp = cdr_stamp_ns(payload)
        self.commands[stamp] = payload
        if 0 <= self.index < len(self.stamps) and stamp == self.stamps[self.index]:
            self.out.write(self.connections[TOPIC_THRUST_CMD], stamp, payload)
            self._send_next()

    def deadline_ns(self) -> int | None:
        """Matching polls, and the start-up or per-sample timeout."""
        gate = super().deadline_ns()
        if self.finished:
            return gate
        return self.deadline if gate is None else min(gate, self.deadline)

    def on_deadline(self, now_ns: int) -> None:
        """Poll the matching; fail when the controller is late."""
        super().on_deadline(now_ns)
        if self.finished or now_ns < self.deadline:
            return
        if self.index < 0:
            self.fail("controller_node did not start: its inputs found no reader")
        else:
            stamp, timeout_s = self.stamps[self.index], self.timeout_ns / 1e9
            self.fail(f"controller_node gave no command for stamp {stamp} ns within {timeout_s:g} s")
