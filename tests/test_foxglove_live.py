"""record --foxglove: the recording's topics streamed live through foxglove-sdk's server,
read with a WebSocket client speaking the Foxglove protocol, as the app does."""

import base64
import contextlib
import json
import socket
import struct
import threading
import time

import cv2
import numpy as np
import pytest
from websockets.sync.client import connect

from hgtool.errors import BadInput
from hgtool.log.foxglove_live import FoxgloveLive
from hgtool.log.reader import read_recording
from hgtool.log.schemas import SCHEMAS, TOPICS
from hgtool.log.writer import McapLog
from hgtool.rig import Rig
from hgtool.session import RecordOptions, Session

PROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]  # the SDK's, then the older name


def advertised(ws) -> dict[str, dict]:
    """The channels the server advertises (after its serverInfo), by topic."""
    channels: dict[str, dict] = {}
    deadline = time.monotonic() + 5
    while len(channels) < len(TOPICS) and time.monotonic() < deadline:
        msg = ws.recv(timeout=5)
        if isinstance(msg, str) and json.loads(msg)["op"] == "advertise":
            channels.update({c["topic"]: c for c in json.loads(msg)["channels"]})
    return channels


def subscribe(ws, channels: dict[str, dict], topics: list[str]) -> dict[int, str]:
    subs = {i: topic for i, topic in enumerate(topics, start=1)}
    ws.send(json.dumps({"op": "subscribe", "subscriptions": [
        {"id": i, "channelId": channels[t]["id"]} for i, t in subs.items()]}))
    return subs


def message_data(msg: bytes) -> tuple[int, int, bytes]:
    """A binary messageData frame: opcode 1, subscription id, log time, payload."""
    assert msg[0] == 1
    sub, t_ns = struct.unpack_from("<IQ", msg, 1)
    return sub, t_ns, msg[13:]


def test_every_topic_is_advertised_with_its_schema_and_messages_arrive_as_written():
    live = FoxgloveLive(port=0)
    try:
        with connect(live.url, subprotocols=PROTOCOLS) as ws:
            channels = advertised(ws)
            assert set(channels) == set(TOPICS)
            for topic, schema in TOPICS.items():
                c = channels[topic]
                assert c["encoding"] == "json" and c["schemaName"] == schema
                assert json.loads(c["schema"]) == SCHEMAS[schema]
            subs = subscribe(ws, channels, ["/guidance/force"])
            data = b'{"fx":0.25,"fy":-0.5}'
            deadline = time.monotonic() + 5
            got = None
            while got is None and time.monotonic() < deadline:  # until the subscription is in
                live.publish("/guidance/force", 1_700_000_000_123_456_789, data)
                with contextlib.suppress(TimeoutError):
                    got = ws.recv(timeout=0.1)
            assert got is not None
            sub, t_ns, payload = message_data(got)
            assert subs[sub] == "/guidance/force" and t_ns == 1_700_000_000_123_456_789
            assert payload == data
    finally:
        live.close()


def test_a_realtime_session_streams_what_it_records(tmp_path):
    said: list[str] = []
    url_known = threading.Event()

    def say(text: str) -> None:
        said.append(text)
        if text.startswith("Foxglove: "):
            url_known.set()

    out = tmp_path / "r.mcap"
    opts = RecordOptions(out=out, trials=1, seed=3, realtime=True, command="test", view=False,
                         foxglove_port=0, say=say)
    session = Session(Rig(), opts)
    result: list = []
    runner = threading.Thread(target=lambda: result.append(session.run()))
    runner.start()
    try:
        assert url_known.wait(10), said
        url = next(s for s in said if s.startswith("Foxglove: ")).split()[1]
        received: dict[str, list[tuple[int, bytes]]] = {}
        with connect(url, subprotocols=PROTOCOLS) as ws:
            subs = subscribe(ws, advertised(ws), ["/camera/image", "/guidance/force"])
            end = time.monotonic() + 1.0
            while time.monotonic() < end:
                msg = ws.recv(timeout=2)
                if isinstance(msg, bytes):
                    sub, t_ns, payload = message_data(msg)
                    received.setdefault(subs[sub], []).append((t_ns, payload))
    finally:
        runner.join(30)
    assert result and result[0].fault is None
    # about the camera rate for the second watched, and the images decode
    assert len(received["/camera/image"]) >= 15
    assert len(received["/guidance/force"]) >= 15
    t_ns, payload = received["/camera/image"][-1]
    image = json.loads(payload)
    assert image["format"] == "jpeg"
    frame = cv2.imdecode(np.frombuffer(base64.b64decode(image["data"]), np.uint8), cv2.IMREAD_COLOR)
    assert frame.shape == (240, 320, 3)
    # byte for byte what the file holds, at the same log time
    recorded = {m.log_time: m for m in read_recording(out, topics=["/camera/image"]).messages}
    assert json.loads(payload) == recorded[t_ns].data
    # the session stopped the server with the recording
    with pytest.raises(OSError):
        connect(url, subprotocols=PROTOCOLS, open_timeout=2)


def test_a_failing_stream_leaves_the_recording_whole(tmp_path, caplog):
    log = McapLog(tmp_path / "r.mcap", {"version": "test"}, blocking=True)

    def broken(topic: str, t_ns: int, data: bytes) -> None:
        raise ConnectionError("the client went away badly")

    log.mirror = broken
    for k in range(5):
        log.put([("/guidance/force", 1000 + k, {"fx": 0.0, "fy": 0.0})])
    log.close()
    assert log.error is None and log.mirror is None
    assert len(read_recording(tmp_path / "r.mcap").topic("/guidance/force")) == 5
    assert "the live stream stopped" in caplog.text


def test_a_busy_port_is_one_line_and_no_file(tmp_path):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        out = tmp_path / "r.mcap"
        with pytest.raises(BadInput, match=f"--foxglove-port {port}: cannot serve Foxglove"):
            Session(Rig(), RecordOptions(out=out, trials=1, command="test", view=False,
                                         foxglove_port=port)).run()
        assert not out.exists()


