"""A stop request (SIGINT) ends a Spinner's loop within WAIT_LIMIT_NS, not at its next slow poll.

A Python signal handler runs only once the wait set's wait returns; the wait used to last up to the
slow path's 50 ms, which every run's end paid while its sources were being stopped. A service request
is answered within the slow poll, although the executor itself runs only every FULL_POLL_NS otherwise.
"""

from __future__ import annotations

import os
import signal
import statistics
import threading
import time
from collections.abc import Iterator

import pytest

rclpy = pytest.importorskip("rclpy")

from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from std_srvs.srv import SetBool  # noqa: E402

from surge_sil._interrupts import held_interrupts, interrupts_deferred, later_interrupts_held  # noqa: E402
from surge_sil.interface import NS_PER_S  # noqa: E402
from surge_sil.nodes.spinning import (  # noqa: E402
    FULL_POLL_NS,
    SLOW_POLL_NS,
    WAIT_LIMIT_NS,
    Spinner,
    stop_requests,
)


@pytest.fixture()
def node() -> Iterator[Node]:
    """A node with one subscription (so the spinner waits on a wait set) and no publisher anywhere."""
    context = Context()
    rclpy.init(args=[], context=context, domain_id=int(os.environ.get("ROS_DOMAIN_ID", "0")))
    node = Node("spin_stop_probe", context=context)
    node.create_subscription(Clock, "/spin_stop_probe", lambda _: None, 10, raw=True)
    yield node
    node.destroy_node()
    context.try_shutdown()


def test_a_stop_request_ends_the_spin_within_the_wait_limit(node: Node) -> None:
    latencies = []
    sent: list[float] = []

    def interrupt() -> None:
        sent.append(time.monotonic())
        os.kill(os.getpid(), signal.SIGINT)

    with stop_requests() as stops:
        spinner = Spinner([node], stops)
        for attempt in range(12):  # signals at different phases of the spinner's waits
            stops.count = 0
            timer = threading.Timer(0.03 + 0.004 * attempt, interrupt)
            timer.start()
            assert spinner.spin_until(lambda: False) is False
            latencies.append(time.monotonic() - sent[-1])
            timer.join()
        spinner.shutdown()
    assert WAIT_LIMIT_NS < SLOW_POLL_NS
    # the wait limit, with room for a loaded machine; a wait up to the slow poll gives a median near 25 ms
    assert statistics.median(latencies) < 1.5 * WAIT_LIMIT_NS / NS_PER_S, latencies


def test_a_service_request_is_answered_within_the_slow_poll_not_the_full_pass(node: Node) -> None:
    """The look at the services runs the executor when a request waits (arming, parameters, lifecycle)."""
    answered: list[bool] = []
    node.create_service(SetBool, "/spin_stop_enable", lambda request, response: _answer(request, response))
    client_context = Context()
    rclpy.init(args=[], context=client_context, domain_id=int(os.environ.get("ROS_DOMAIN_ID", "0")))
    client_node = Node("spin_stop_client", context=client_context)
    client = client_node.create_client(SetBool, "/spin_stop_enable")
    executor = SingleThreadedExecutor(context=client_context)
    executor.add_node(client_node)
    latencies = []
    try:
        with stop_requests() as stops:
            spinner = Spinner([node], stops)
            assert client.wait_for_service(timeout_sec=10)
            for attempt in range(5):
                phase = time.monotonic() + 0.013 * attempt  # requests at different phases of the polls
                spinner.spin_until(lambda: time.monotonic() > phase)  # noqa: B023
                started = time.monotonic()
                future = client.call_async(SetBool.Request(data=True))
                waiter = threading.Thread(target=executor.spin_until_future_complete, args=(future, 10.0))
                waiter.start()
                spinner.spin_until(lambda: future.done() or time.monotonic() - started > 5.0)  # noqa: B023
                waiter.join()
                latencies.append(time.monotonic() - started)
                answered.append(future.done() and future.result().success)
            spinner.shutdown()
    finally:
        executor.shutdown(timeout_sec=0.0)
        client_node.destroy_node()
        client_context.try_shutdown()
    assert all(answered), answered
    assert max(latencies) < (SLOW_POLL_NS + FULL_POLL_NS) / 2 / NS_PER_S, latencies  # never the full pass
    assert statistics.median(latencies) < 3 * SLOW_POLL_NS / NS_PER_S, latencies


def _answer(request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
    response.success = request.data
    return response


def test_a_ctrl_c_during_a_deferred_block_is_raised_once_the_block_has_run() -> None:
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)  # a plain Python process's Ctrl-C
    finished = False
    try:
        with pytest.raises(KeyboardInterrupt):
            with interrupts_deferred():
                os.kill(os.getpid(), signal.SIGINT)  # a real signal, handled in the block's bytecode
                time.sleep(0.05)
                finished = True
        assert finished
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
        with stop_requests() as stops:  # a node's own handler only counts: it is left as it is
            with interrupts_deferred():
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(0.05)
            assert stops.count == 1
    finally:
        signal.signal(signal.SIGINT, previous)


def test_a_held_ctrl_c_is_raised_only_where_the_holder_asks_and_only_once() -> None:
    """A composed run raises its Ctrl-C between spin passes, never in a callback handing a message over."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with held_interrupts() as held:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)  # handled here: counted, not raised
            assert held.count == 1
            with pytest.raises(KeyboardInterrupt):
                held.raise_if_held()
            held.raise_if_held()  # once
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, previous)


def test_after_a_first_ctrl_c_the_next_ones_are_held_at_once_and_a_stop_holds_them_before_it(capsys) -> None:
    """A multi-process run: no window between the first Ctrl-C and the stop that finalises the bag."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt), later_interrupts_held("stopping first"):
            with interrupts_deferred():  # a stop at a run's normal end: its Ctrl-C waits for it, then raises
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(0.05)
            raise AssertionError("the held Ctrl-C was not raised after the stop")
        assert capsys.readouterr().err == ""
        with pytest.raises(KeyboardInterrupt), later_interrupts_held("stopping first"):
            try:
                os.kill(os.getpid(), signal.SIGINT)  # the first: raised at once
                time.sleep(0.05)
            finally:  # unwinding, before and inside the stop: the second and third only count
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(0.05)
                with interrupts_deferred():
                    os.kill(os.getpid(), signal.SIGINT)
                    time.sleep(0.05)
        assert capsys.readouterr().err == "stopping first\n"
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, previous)
