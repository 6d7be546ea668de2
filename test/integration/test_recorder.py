"""recorder_node as a real process fed by a real publisher process over loopback DDS (domain ids 40-59).

Run as a script, this file is that publisher: ``python test_recorder.py burst N`` publishes N samples on
every bench topic (stamps k*dt, values 0.25 k) and then idles; ``stream RATE`` publishes RATE samples/s
until SIGINT. Both print ``published K`` (samples per topic) and exit on SIGINT/SIGTERM.
"""

from __future__ import annotations

import io
import itertools
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[2]
DT_NS = 5_000_000
BENCH_TOPICS = (
    "/surge/reference",
    "/surge/true_speed",
    "/surge/measured_speed",
    "/surge/thrust_cmd",
    "/surge/disturbance",
    "/clock",
)


# --------------------------------------------------------------------------- publisher process


def _publisher_main(mode: str, amount: float) -> None:
    """Publish the bench topics reliably (keep-all) once the recorder's subscriptions have matched."""
    import rclpy
    from geometry_msgs.msg import TwistStamped, WrenchStamped
    from rclpy.impl.implementation_singleton import rclpy_implementation
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.serialization import serialize_message
    from rclpy.signals import SignalHandlerOptions
    from rosgraph_msgs.msg import Clock

    stop = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("test_recorder_publisher")
    qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=1, reliability=ReliabilityPolicy.RELIABLE)
    types = {"/clock": Clock, "/surge/thrust_cmd": WrenchStamped, "/surge/disturbance": WrenchStamped}
    publishers = [
        (topic, node.create_publisher(types.get(topic, TwistStamped), topic, qos)) for topic in BENCH_TOPICS
    ]
    while any(publisher.get_subscription_count() < 1 for _, publisher in publishers) and not stop:
        time.sleep(0.01)

    def payload(topic: str, k: int) -> bytes:
        message = types.get(topic, TwistStamped)()
        stamp = message.clock if topic == "/clock" else message.header.stamp
        stamp.sec, stamp.nanosec = divmod(k * DT_NS, 1_000_000_000)
        if isinstance(message, TwistStamped):
            message.twist.linear.x = 0.25 * k
        elif isinstance(message, WrenchStamped):
            message.wrench.force.x = 0.25 * k
        return serialize_message(message)

    def send(publisher: object, data: bytes) -> None:
        while True:  # a keep-all writer refuses a sample while its history is full of unacknowledged ones
            try:
                return publisher.publish(data)
            except rclpy_implementation.RCLError:
                time.sleep(0.001)

    published = 0
    if mode == "burst":
        rows = [
            [(publisher, payload(topic, k)) for topic, publisher in publishers] for k in range(int(amount))
        ]
        for row in rows:
            for publisher, data in row:
                send(publisher, data)
            published += 1
        print(f"published {published}", flush=True)
        while not stop:  # stay alive: reliable DDS resends from this process until the recorder has it all
            time.sleep(0.02)
    else:
        start = time.monotonic()
        while not stop:
            for topic, publisher in publishers:
                send(publisher, payload(topic, published))
            published += 1
            time.sleep(max(0.0, start + published / amount - time.monotonic()))
        print(f"published {published}", flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == "__main__":
    _publisher_main(sys.argv[1], float(sys.argv[2]))
    sys.exit(0)


# --------------------------------------------------------------------------- tests

from mcap.exceptions import EndOfFile  # noqa: E402  (the publisher above must not need them)
from mcap.reader import make_reader  # noqa: E402
from mcap.records import Channel, Message, Schema  # noqa: E402
from mcap.stream_reader import StreamReader  # noqa: E402
from mcap_ros2.decoder import DecoderFactory  # noqa: E402
from rosbags.rosbag2 import Reader  # noqa: E402

pytestmark = pytest.mark.integration


def _environment(domain_id: int) -> dict[str, str]:
    assert 40 <= domain_id <= 59  # the recorder helper's DDS domains
    return {
        **os.environ,
        "ROS_DOMAIN_ID": str(domain_id),
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "PYTHONPATH": os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")])),
    }


class Processes:
    """Starts the recorder and the publisher; kills whatever is still running at the end."""

    def __init__(self, domain_id: int) -> None:
        self.env = _environment(domain_id)
        self.started: list[subprocess.Popen] = []

    def _start(self, command: list[str]) -> subprocess.Popen:
        process = subprocess.Popen(
            command, env=self.env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=REPO
        )
        self.started.append(process)
        return process

    def recorder(self, bag: Path, *parameters: str) -> subprocess.Popen:
        arguments = ["--ros-args", "-p", f"bag_path:={bag}"]
        for parameter in parameters:
            arguments += ["-p", parameter]
        return self._start([sys.executable, "-m", "surge_sil.nodes.recorder_node", *arguments])

    def publisher(self, mode: str, amount: float) -> subprocess.Popen:
        return self._start([sys.executable, __file__, mode, str(amount)])

    def stop_all(self) -> None:
        for process in self.started:
            if process.poll() is None:
                process.kill()
            process.wait(timeout=10)
            if process.stdout:
                process.stdout.close()


_recorder_domains = itertools.cycle(range(40, 60))  # the recorder helper's DDS domains, one per test


@pytest.fixture
def processes() -> Iterator[Processes]:
    group = Processes(next(_recorder_domains))
    yield group
    group.stop_all()


def _published(publisher: subprocess.Popen, timeout: float = 20.0) -> int:
    """Wait for the publisher's ``published K`` line; returns K."""
    assert publisher.stdout is not None
    deadline = time.monotonic() + timeout
    lines = []
    while time.monotonic() < deadline:
        line = publisher.stdout.readline()
        if line.startswith("published "):
            return int(line.split()[1])
        lines.append(line)
        if not line and publisher.poll() is not None:
            break
    raise AssertionError("the publisher did not report what it published:\n" + "".join(lines))


def _expected_value(topic: str, k: int) -> float:
    return k * DT_NS if topic == "/clock" else 0.25 * k


def _decoded_samples(mcap_bytes: bytes) -> dict[str, list[tuple[int, float]]]:
    """(log time, bench value) per topic from a streaming read, decoded by mcap_ros2, stopping at a cut."""
    decoder_factory = DecoderFactory()
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    decoders = {}
    samples: dict[str, list[tuple[int, float]]] = {}
    try:
        for record in StreamReader(io.BytesIO(mcap_bytes)).records:
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
                decoders[record.id] = decoder_factory.decoder_for(
                    record.message_encoding, schemas[record.schema_id]
                )
            elif isinstance(record, Message):
                topic = channels[record.channel_id].topic
                message = decoders[record.channel_id](record.data)
                if topic == "/clock":
                    value = message.clock.sec * 1_000_000_000 + message.clock.nanosec
                elif hasattr(message, "twist"):
                    value = message.twist.linear.x
                else:
                    value = message.wrench.force.x
                samples.setdefault(topic, []).append((record.log_time, value))
    except EndOfFile:
        pass  # a killed recorder's .mcap ends after its last complete chunk
    return samples


def _assert_gapless_prefix(samples: dict[str, list[tuple[int, float]]], count: dict[str, int]) -> None:
    """Each topic holds exactly samples 0..count-1, logged at their stamps, with the published values."""
    for topic in BENCH_TOPICS:
        n = count[topic]
        assert sorted(samples.get(topic, [])) == [(k * DT_NS, _expected_value(topic, k)) for k in range(n)], (
            topic
        )


def _assert_complete_bag(bag: Path, samples: int) -> None:
    """metadata.yaml, MCAP summary and footer present; every message there for rosbags and mcap_ros2."""
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    counts = {
        entry["topic_metadata"]["name"]: entry["message_count"] for entry in info["topics_with_message_count"]
    }
    assert counts == dict.fromkeys(BENCH_TOPICS, samples)
    mcap_path = bag / f"{bag.name}.mcap"
    with mcap_path.open("rb") as stream:
        summary = make_reader(stream).get_summary()  # reads the footer: raises if the file was cut
    assert summary is not None and summary.statistics.message_count == samples * len(BENCH_TOPICS)
    _assert_gapless_prefix(_decoded_samples(mcap_path.read_bytes()), dict.fromkeys(BENCH_TOPICS, samples))
    with Reader(bag) as reader:
        assert reader.message_count == samples * len(BENCH_TOPICS)


def _messages_on_disk(mcap_path: Path) -> int:
    count = 0
    try:
        for record in StreamReader(io.BytesIO(mcap_path.read_bytes())).records:
            count += isinstance(record, Message)
    except EndOfFile:
        pass
    return count


def _wait_for_messages(mcap_path: Path, at_least: int, timeout: float = 20.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if mcap_path.exists() and _messages_on_disk(mcap_path) >= at_least:
            return
        time.sleep(0.05)
    raise AssertionError(f"fewer than {at_least} messages reached {mcap_path}")


@pytest.mark.timeout(60)
def test_recorder_stops_itself_after_the_final_sample_with_exact_counts(
    tmp_path: Path, processes: Processes
) -> None:
    samples = 10_001  # the 50 s scenario at 200 Hz: 60,006 messages in one lockstep-like burst
    bag = tmp_path / "run"
    recorder = processes.recorder(
        bag,
        f"expected_samples:={samples}",
        "dt:=0.005",
        "scenario:=noise_wave",
        "controller:=mrc",
        'controller_params:=\'{"zeta": 0.9, "wn": 5.5, "tau_f": 0.1}\'',
        "seed:=7",
        "mode:=lockstep",
    )
    publisher = processes.publisher("burst", samples)
    start = time.monotonic()
    assert _published(publisher) == samples
    assert recorder.wait(timeout=40) == 0
    elapsed = time.monotonic() - start
    log = recorder.stdout.read()
    assert f"bag {bag} complete: {samples * len(BENCH_TOPICS)} messages" in log
    for topic in BENCH_TOPICS:
        assert f"recorded {samples} messages on {topic}" in log
    _assert_complete_bag(bag, samples)
    custom = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]["custom_data"]
    assert custom == {
        "surge_sil.scenario": "noise_wave",
        "surge_sil.controller": "mrc",
        "surge_sil.controller_params": '{"zeta": 0.9, "wn": 5.5, "tau_f": 0.1}',
        "surge_sil.seed": "7",
        "surge_sil.dt": "0.005",
        "surge_sil.mode": "lockstep",
        "surge_sil.version": "0.1.0",
    }
    print(f"recorded {samples * len(BENCH_TOPICS)} messages in {elapsed:.2f} s (publish + record + close)")


@pytest.mark.timeout(40)
@pytest.mark.parametrize("stop_signal", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_stop_signal_finalises_a_complete_bag(tmp_path: Path, processes: Processes, stop_signal: int) -> None:
    samples = 3_000
    bag = tmp_path / "run"
    recorder = processes.recorder(bag)
    publisher = processes.publisher("burst", samples)
    assert _published(publisher) == samples
    recorder.send_signal(stop_signal)  # at once: whatever is still in flight must be drained, not dropped
    assert recorder.wait(timeout=20) == 0
    _assert_complete_bag(bag, samples)


@pytest.mark.timeout(40)
def test_sigkill_mid_stream_leaves_an_mcap_readable_up_to_its_last_chunk(
    tmp_path: Path, processes: Processes
) -> None:
    chunk_messages, rate = 500, 400.0  # 2,400 messages/s over six topics
    bag = tmp_path / "run"
    recorder = processes.recorder(bag, f"chunk_messages:={chunk_messages}", "chunk_period:=0.5")
    publisher = processes.publisher("stream", rate)
    _wait_for_messages(bag / "run.mcap", at_least=3 * chunk_messages)
    recorder.send_signal(signal.SIGKILL)  # mid-stream: the newest messages are in the open chunk or in flight
    publisher.send_signal(signal.SIGINT)  # it stops within one 2.5 ms period
    published = _published(publisher)
    assert recorder.wait(timeout=10) == -signal.SIGKILL
    assert not (bag / "metadata.yaml").exists()
    samples = _decoded_samples((bag / "run.mcap").read_bytes())
    recovered = {topic: len(samples.get(topic, [])) for topic in BENCH_TOPICS}
    _assert_gapless_prefix(samples, recovered)
    sent = published * len(BENCH_TOPICS)
    lost = sent - sum(recovered.values())
    print(f"SIGKILL mid-stream: {sum(recovered.values())} of {sent} messages recovered, {lost} lost")
    assert 0 <= lost < chunk_messages + rate * len(BENCH_TOPICS) * 0.1  # the open chunk + <= 0.1 s in flight


@pytest.mark.timeout(40)
def test_sigkill_after_a_quiet_chunk_period_loses_nothing(tmp_path: Path, processes: Processes) -> None:
    samples = 1_234  # 7,404 messages: not a multiple of chunk_messages, so the last chunk is closed by age
    bag = tmp_path / "run"
    recorder = processes.recorder(bag, "chunk_messages:=1000", "chunk_period:=0.2")
    publisher = processes.publisher("burst", samples)
    assert _published(publisher) == samples
    _wait_for_messages(bag / "run.mcap", at_least=samples * len(BENCH_TOPICS))
    assert recorder.poll() is None  # still recording: what is on disk got there by chunk age, not by close
    recorder.send_signal(signal.SIGKILL)
    assert recorder.wait(timeout=10) == -signal.SIGKILL
    assert not (bag / "metadata.yaml").exists()
    samples_on_disk = _decoded_samples((bag / "run.mcap").read_bytes())
    _assert_gapless_prefix(samples_on_disk, dict.fromkeys(BENCH_TOPICS, samples))


@pytest.mark.timeout(30)
def test_existing_bag_path_is_refused_in_one_line(tmp_path: Path, processes: Processes) -> None:
    (tmp_path / "taken").mkdir()
    recorder = processes.recorder(tmp_path / "taken")
    assert recorder.wait(timeout=20) == 6
    assert recorder.stdout.read().strip() == (
        f"recorder_node: error: bag '{tmp_path / 'taken'}' exists already; refusing to overwrite it "
        "(choose another --bag path)"
    )
    assert list((tmp_path / "taken").iterdir()) == []


@pytest.mark.timeout(30)
@pytest.mark.parametrize(
    ("parameters", "message"),
    [
        (
            ["controller_params:=not json"],
            "recorder_node: error: 'controller_params' must be JSON text: Expecting value",
        ),
        (
            ["topics:=[/surge/reference,/odom]"],
            "recorder_node: error: no known message type for /odom; set 'topic_types'",
        ),
        (
            ["expected_samples:=10001"],
            "recorder_node: error: 'expected_samples' needs the sample period 'dt'",
        ),
    ],
    ids=["bad-json", "unknown-topic", "samples-without-dt"],
)
def test_invalid_parameters_are_refused_in_one_line_before_any_bag_exists(
    tmp_path: Path, processes: Processes, parameters: list[str], message: str
) -> None:
    recorder = processes.recorder(tmp_path / "bag", *parameters)
    assert recorder.wait(timeout=20) == 2
    output = recorder.stdout.read().strip()
    assert output.startswith(message) and "\n" not in output
    assert not (tmp_path / "bag").exists()


@pytest.mark.timeout(90)
def test_with_wait_for_publishers_the_clock_reader_comes_once_every_other_topic_has_a_writer(
    tmp_path: Path, processes: Processes
) -> None:
    """A lockstep plant waits for its /clock readers, so this holds t = 0 until the recorder hears all.

    The writers here are the test's own; /surge/thrust_cmd's comes 3 s late, like a user's controller that
    starts after the graph (or that DDS discovery matches late).
    """
    import rclpy
    from geometry_msgs.msg import TwistStamped, WrenchStamped
    from rosgraph_msgs.msg import Clock

    from surge_sil.nodes.wire import BENCH_QOS

    recorder = processes.recorder(tmp_path / "bag", "wait_for_publishers:=true")
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(processes.env["ROS_DOMAIN_ID"]))
    try:
        node = rclpy.create_node("test_recorder_writers", context=context)
        types = {"/clock": Clock, "/surge/thrust_cmd": WrenchStamped, "/surge/disturbance": WrenchStamped}
        writers = {
            topic: node.create_publisher(types.get(topic, TwistStamped), topic, BENCH_QOS)
            for topic in BENCH_TOPICS
            if topic != "/surge/thrust_cmd"
        }
        others = [writer for topic, writer in writers.items() if topic != "/clock"]
        deadline = time.monotonic() + 20
        while any(w.get_subscription_count() < 1 for w in others) and time.monotonic() < deadline:
            time.sleep(0.01)
        assert all(w.get_subscription_count() == 1 for w in others), "the recorder never matched"
        time.sleep(3.0)  # the recorder's topics but one have writers: still no /clock reader
        assert writers["/clock"].get_subscription_count() == 0
        late = node.create_publisher(WrenchStamped, "/surge/thrust_cmd", BENCH_QOS)
        deadline = time.monotonic() + 20
        while writers["/clock"].get_subscription_count() < 1 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert writers["/clock"].get_subscription_count() == 1
        assert late.get_subscription_count() == 1
    finally:
        rclpy.shutdown(context=context)
    recorder.send_signal(signal.SIGINT)
    assert recorder.wait(timeout=20) == 0
    log = recorder.stdout.read()
    assert "waiting for a publisher on /surge/thrust_cmd before subscribing /clock" in log
    assert "every recorded topic has a publisher; subscribed /clock" in log
