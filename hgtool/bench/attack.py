"""Hostile clients of the live view, for ``hgtool bench loop --attack``: slow connections
that trickle a request byte by byte, flooders that fetch stills as fast as they can, and
MJPEG readers that hardly read. Run in its own process (``python -m hgtool.bench.attack
PORT SECONDS``), so that its own CPU use is the machine's, not the loop's interpreter's."""

from __future__ import annotations

import contextlib
import socket
import sys
import threading
import time

SLOW, FLOODERS, SLOW_READERS = 300, 50, 50


def _slow(port: int, stop: threading.Event) -> None:
    with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", port), 10) as s:
        s.sendall(b"GET / HTTP/1.1\r\n")
        while not stop.wait(1.0):
            s.sendall(b"X")  # one byte a second: never a whole request


def _flood(port: int, stop: threading.Event) -> None:
    while not stop.is_set():
        try:
            with socket.create_connection(("127.0.0.1", port), 2) as s:
                s.sendall(b"GET /frame.jpg HTTP/1.1\r\nHost: x\r\n\r\n")
                s.recv(65536)
        except OSError:
            time.sleep(0.01)


def _slow_reader(port: int, stop: threading.Event) -> None:
    with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", port), 10) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        s.sendall(b"GET /stream.mjpg HTTP/1.1\r\nHost: x\r\n\r\n")
        while not stop.wait(1.0):
            s.recv(100)


def attack(port: int, seconds: float) -> None:
    stop = threading.Event()
    kinds = [_slow] * SLOW + [_flood] * FLOODERS + [_slow_reader] * SLOW_READERS
    threads = [threading.Thread(target=k, args=(port, stop), daemon=True) for k in kinds]
    for t in threads:
        t.start()
    time.sleep(seconds)
    stop.set()


if __name__ == "__main__":
    attack(int(sys.argv[1]), float(sys.argv[2]))
