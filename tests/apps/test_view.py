"""``vision-rc view`` is a Foxglove WebSocket server that a Foxglove client can read the
live cell from: every channel advertised with the recorder's topic, schema and encoding,
the payloads as they came over zenoh, and a stalled viewer that neither blocks the cell
nor starves another viewer.

The client here speaks the protocol itself (``foxglove.sdk.v1``, formerly
``foxglove.websocket.v1``: serverInfo and
advertise as JSON, subscribe as JSON, message data as binary frames of opcode 0x01, a
little-endian u32 subscription id, a u64 log time and the payload) and builds its
message classes from the advertised ``FileDescriptorSet``, never from our own code, so
the advertisement itself is what is tested.
"""

from __future__ import annotations

import base64
import io
import json
import math
import signal
import socket
import struct
import subprocess
import sys
import threading
from collections.abc import Iterable
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader
from websockets.sync.client import ClientConnection, connect

from vision_rc.apps.view import start_view
from vision_rc.wire import messages as msg
from vision_rc.wire.transport import TransportConfig, ZenohTransport

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[2]
LOG = ROOT / "tests" / "data" / "cell_n12.mcap"
#: the SDK's name for the protocol (foxglove-sdk 0.30 answers only to the first), and its
#: older name: the messages are the same, version 1 of the Foxglove WebSocket protocol
SUBPROTOCOLS = ("foxglove.sdk.v1", "foxglove.websocket.v1")
MESSAGE_DATA = 0x01
HEADER = struct.Struct("<BIQ")  # opcode, subscription id, log time (ns)
RECV_TIMEOUT_S = 60.0


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def cell_config() -> TransportConfig:
    return TransportConfig(entry=f"tcp/127.0.0.1:{free_port()}")


def log_payloads(topic: str) -> list[bytes]:
    with open(LOG, "rb") as f:
        return [m.data for _, ch, m in make_reader(f).iter_messages(log_time_order=True)
                if ch.topic == topic]


def recorder_channels() -> dict[str, tuple[str, str, str, bytes]]:
    """topic -> (message encoding, schema name, schema encoding, schema data) as recorded."""
    from vision_rc.services.recorder import McapRecorder

    out = io.BytesIO()
    McapRecorder(out, compression="none").finish()
    out.seek(0)
    summary = make_reader(out).get_summary()
    assert summary is not None
    return {ch.topic: (ch.message_encoding, summary.schemas[ch.schema_id].name,
                       summary.schemas[ch.schema_id].encoding, summary.schemas[ch.schema_id].data)
            for ch in summary.channels.values()}


def message_class(channel: dict[str, Any]) -> Any:
    """The protobuf class of an advertised channel, from its advertised schema alone."""
    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel["schema"]))
    pool = descriptor_pool.DescriptorPool()
    for file in fds.file:
        pool.Add(file)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(channel["schemaName"]))


class Viewer:
    """A Foxglove WebSocket client, closed with ``stack``.

    ``small_buffers``: a frame queue of one and a small socket buffer, so a viewer that
    stops reading stalls the server's sending at once.
    """

    def __init__(self, url: str, stack: ExitStack, *, small_buffers: bool = False) -> None:
        sock = None
        if small_buffers:
            host, port = url.removeprefix("ws://").rsplit(":", 1)
            sock = socket.socket()
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 16)
            sock.connect((host, int(port)))
        self.ws: ClientConnection = stack.enter_context(connect(
            url, sock=sock, subprotocols=list(SUBPROTOCOLS), max_size=None,  # type: ignore[arg-type]
            max_queue=1 if small_buffers else 64, open_timeout=RECV_TIMEOUT_S,
            ping_interval=None))
        assert self.ws.subprotocol in SUBPROTOCOLS
        self.server_info: dict[str, Any] | None = None
        self.channels: dict[str, dict[str, Any]] = {}
        self._subscriptions: dict[int, str] = {}

    def _text(self, text: str) -> None:
        op = json.loads(text)
        if op["op"] == "serverInfo":
            self.server_info = op
        elif op["op"] == "advertise":
            for channel in op["channels"]:
                self.channels[channel["topic"]] = channel

    def wait_advertised(self, topics: Iterable[str]) -> None:
        wanted = set(topics)
        while not wanted <= set(self.channels):
            frame = self.ws.recv(timeout=RECV_TIMEOUT_S)
            assert isinstance(frame, str), "message data before any subscription"
            self._text(frame)

    def subscribe(self, topics: Iterable[str]) -> None:
        subs = []
        for topic in topics:
            sub_id = len(self._subscriptions) + 1
            self._subscriptions[sub_id] = topic
            subs.append({"id": sub_id, "channelId": self.channels[topic]["id"]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def next_message(self) -> tuple[str, int, bytes]:
        """(topic, log time, payload) of the next message data frame."""
        while True:
            frame = self.ws.recv(timeout=RECV_TIMEOUT_S)
            if isinstance(frame, str):
                self._text(frame)
                continue
            opcode, sub_id, log_time = HEADER.unpack_from(frame)
            assert opcode == MESSAGE_DATA
            return self._subscriptions[sub_id], log_time, bytes(frame[HEADER.size:])


@pytest.fixture
def viewers():
    """An exit stack that closes every viewer's connection at the end of the test."""
    with ExitStack() as stack:
        yield stack


def test_every_channel_is_advertised_as_the_recorder_writes_it(viewers):
    recorded = recorder_channels()
    assert set(recorded) == {t.mcap_topic for t in msg.TOPICS.values()}
    with start_view(cell_config(), 0) as view:
        viewer = Viewer(view.url, viewers)
        viewer.wait_advertised(recorded)
        assert viewer.server_info is not None
        for topic, (encoding, schema_name, schema_encoding, schema) in recorded.items():
            channel = viewer.channels[topic]
            assert channel["encoding"] == encoding == "protobuf"
            assert channel["schemaName"] == schema_name
            assert channel["schemaEncoding"] == schema_encoding == "protobuf"
            assert base64.b64decode(channel["schema"]) == schema
            assert message_class(channel).DESCRIPTOR.full_name == schema_name


def test_a_client_decodes_the_live_images_and_poses_with_the_advertised_schemas(viewers):
    topics = ["/camera/rgb", "/tracker/pose", "/truth/marker_pose"]
    expected = {topic: log_payloads(topic) for topic in topics}
    config = cell_config()
    with start_view(config, 0) as view:
        viewer = Viewer(view.url, viewers)
        viewer.wait_advertised(topics)
        viewer.subscribe(topics)
        assert not view.wait_subscribed(topics, RECV_TIMEOUT_S)
        play = subprocess.run(
            [sys.executable, "-m", "vision_rc.apps.cli", "play", str(LOG), "--rate", "0",
             "--entry", config.entry, "--wait-for", "view", "--timeout", str(RECV_TIMEOUT_S),
             "--topics", *(t.lstrip("/") for t in topics)],
            cwd=ROOT, capture_output=True, text=True, timeout=300)
        assert play.returncode == 0, play.stderr

        got: dict[str, list[bytes]] = {topic: [] for topic in topics}
        log_times: list[int] = []
        last_rgb = expected["/camera/rgb"][-1]
        while (len(got["/tracker/pose"]) < len(expected["/tracker/pose"])
               or len(got["/truth/marker_pose"]) < len(expected["/truth/marker_pose"])
               or not got["/camera/rgb"] or got["/camera/rgb"][-1] != last_rgb):
            topic, log_time, payload = viewer.next_message()
            got[topic].append(payload)
            log_times.append(log_time)

    # poses arrive every one, in order, byte for byte as published
    assert got["/tracker/pose"] == expected["/tracker/pose"]
    assert got["/truth/marker_pose"] == expected["/truth/marker_pose"]
    # images may be dropped for a slow viewer (a ring of one), never altered
    assert all(frame in expected["/camera/rgb"] for frame in got["/camera/rgb"])
    assert log_times == sorted(log_times) and log_times[0] > 0

    image_cls = message_class(viewer.channels["/camera/rgb"])
    image = image_cls.FromString(got["/camera/rgb"][-1])
    assert image.encoding == "rgb8"
    assert image.width > 0 and image.height > 0
    assert image.step == 3 * image.width
    assert len(image.data) == image.step * image.height
    assert image.timestamp.seconds > 0 or image.timestamp.nanos > 0

    for topic in ("/tracker/pose", "/truth/marker_pose"):
        pose_cls = message_class(viewer.channels[topic])
        for payload in got[topic]:
            pose = pose_cls.FromString(payload)
            assert pose.frame_id
            p, q = pose.pose.position, pose.pose.orientation
            assert 0 < math.dist((p.x, p.y, p.z), (0, 0, 0)) < msg.MAX_POSITION_M
            assert math.isclose(math.hypot(q.x, q.y, q.z, q.w), 1.0, rel_tol=1e-6)


@pytest.mark.slow
def test_a_stalled_viewer_neither_blocks_the_cell_nor_starves_another_viewer(viewers):
    """The cell publishes each frame once the healthy viewer has the one before, so
    nothing is dropped before the server and the healthy viewer gets every frame; the
    stalled viewer, read at last, gets the newest message and few frames: the server
    dropped the rest of its backlog instead of holding the flood for it."""
    frames = log_payloads("/camera/rgb")
    marker = log_payloads("/tracker/pose")[-1]
    published = 120  # about 110 MB of frames: far more than a bounded server would hold
    backlog = 8
    config = cell_config()
    with start_view(config, 0, backlog=backlog) as view:
        stalled = Viewer(view.url, viewers, small_buffers=True)
        healthy = Viewer(view.url, viewers)
        for viewer in (stalled, healthy):
            viewer.wait_advertised(["/camera/rgb", "/tracker/pose"])
            viewer.subscribe(["/camera/rgb", "/tracker/pose"])
        assert not view.wait_subscribed(["/camera/rgb", "/tracker/pose"], RECV_TIMEOUT_S,
                                        viewers=2)

        healthy_frames: list[bytes] = []
        healthy_done = threading.Event()
        received = threading.Condition()

        def read_healthy() -> None:
            while True:
                topic, _, payload = healthy.next_message()
                if topic == "/tracker/pose" and payload == marker:
                    healthy_done.set()
                    return
                with received:
                    healthy_frames.append(payload)
                    received.notify_all()

        reader = threading.Thread(target=read_healthy, daemon=True)
        reader.start()
        # from here on the stalled viewer reads nothing while the cell publishes
        with ZenohTransport(config) as cell:
            assert not cell.watch_alive().wait_for(["view"], RECV_TIMEOUT_S)
            rgb, pose = cell.publisher(msg.CAMERA_RGB), cell.publisher(msg.TRACKER_POSE)
            for i in range(published):
                rgb.put(frames[i % len(frames)])  # zenoh blocks here if the view blocked it
                with received:
                    assert received.wait_for(lambda n=i + 1: len(healthy_frames) == n,
                                             RECV_TIMEOUT_S), f"frame {i} never reached " \
                                                              "the healthy viewer"
            pose.put(marker)
            assert healthy_done.wait(RECV_TIMEOUT_S), "the healthy viewer never saw the marker"
        assert healthy_frames == [frames[i % len(frames)] for i in range(published)]

        stalled_frames = 0
        while True:
            topic, _, payload = stalled.next_message()
            if topic == "/tracker/pose" and payload == marker:
                break
            stalled_frames += 1
        assert stalled_frames < published // 2


def test_closing_the_view_does_not_wait_for_a_viewer_that_never_reads(viewers):
    frames = log_payloads("/camera/rgb")
    config = cell_config()
    view = start_view(config, 0, backlog=8)
    try:
        stalled = Viewer(view.url, viewers, small_buffers=True)
        stalled.wait_advertised(["/camera/rgb"])
        stalled.subscribe(["/camera/rgb"])
        assert not view.wait_subscribed(["/camera/rgb"], RECV_TIMEOUT_S)
        with ZenohTransport(config) as cell:
            assert not cell.watch_alive().wait_for(["view"], RECV_TIMEOUT_S)
            rgb = cell.publisher(msg.CAMERA_RGB)
            for i in range(3 * len(frames)):  # ~30 MB: more than the socket buffers hold
                rgb.put(frames[i % len(frames)])
    finally:
        closer = threading.Thread(target=view.close, daemon=True)
        closer.start()
        closer.join(RECV_TIMEOUT_S)  # a hang guard: without the bound it never returns
    assert not closer.is_alive(), "closing the view hung on the stalled viewer"


def test_the_view_command_serves_until_interrupted(viewers):
    config = cell_config()
    proc = subprocess.Popen(
        [sys.executable, "-m", "vision_rc.apps.cli", "view", "--port", "0",
         "--entry", config.entry], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True)
    try:
        assert proc.stdout is not None
        first = proc.stdout.readline()
        url = next(word for word in first.split() if word.startswith("ws://"))
        viewer = Viewer(url, viewers)
        viewer.wait_advertised(t.mcap_topic for t in msg.TOPICS.values())
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=RECV_TIMEOUT_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    assert "relayed 0 messages" in out
