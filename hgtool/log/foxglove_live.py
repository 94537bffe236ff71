"""The recording's topics, streamed live to the Foxglove app (``record --foxglove``).

foxglove-sdk's WebSocket server advertises every topic of the recording with the same
JSON schemas, and the MCAP writer thread hands it
each message as it writes it: the bytes are the ones that go to the file, so the loop
does no extra work and the app shows exactly what is recorded. A client that falls
behind loses the oldest messages (the server's backlog), never the loop's time.
"""

from __future__ import annotations

import json
from typing import Any

from hgtool.errors import BadInput
from hgtool.log.schemas import SCHEMAS, TOPICS

BACKLOG = 400  # messages per client: about a second of every topic at 30 fps


class FoxgloveLive:
    """A WebSocket server in the Foxglove protocol; ``publish`` is called by the writer."""

    def __init__(self, host: str = "127.0.0.1", port: int = 8765, name: str = "hgtool") -> None:
        import foxglove

        self._context = foxglove.Context()  # our own: nothing else in the process logs to it
        # the channels first: a server that could not be given them is never started
        self._channels: dict[str, Any] = {
            topic: foxglove.Channel(
                topic, message_encoding="json", context=self._context,
                schema=foxglove.Schema(name=schema, encoding="jsonschema",
                                       data=json.dumps(SCHEMAS[schema]).encode()))
            for topic, schema in TOPICS.items()
        }
        try:
            self._server = foxglove.start_server(name=name, host=host, port=port,
                                                 context=self._context,
                                                 message_backlog_size=BACKLOG)
        except Exception as exc:  # the SDK raises its own error type for a busy port
            raise BadInput(f"--foxglove-port {port}: cannot serve Foxglove on {host}: {exc}") from None
        self.host = host

    @property
    def port(self) -> int:
        return int(self._server.port)

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def publish(self, topic: str, t_ns: int, data: bytes) -> None:
        """One encoded message (JSON bytes) on ``topic`` at log time ``t_ns``."""
        self._channels[topic].log(data, log_time=t_ns)

    def close(self) -> None:
        self._server.stop()
