"""What the record loop costs on this machine, stage by stage, against the frame period.

The loop runs on the simulated rig twice: as fast as it can (virtual time; the writer
finishes each tick's batch before the next, so nothing overlaps), and paced at the
camera's rate on the wall clock (what hardware sees, sleeps and all). Stages: capture,
detect, guidance, force write, joystick read, arm write, and the log: queueing in the
loop, then encoding and writing on the writer thread. The tick's *work* is everything
between receiving the frame and queueing its messages.
"""

from __future__ import annotations

import contextlib
import json
import resource
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path
from typing import Any

from hgtool.bench.stats import summary_ms
from hgtool.log.schemas import TOPICS
from hgtool.rig import CameraCfg, Rig
from hgtool.session import RecordOptions, Session

NAMES = {"capture": "capture", "detect": "detect", "guidance": "guidance",
         "force_write": "force write", "joystick_read": "joystick read",
         "arm_write": "arm write", "log": "log (queue)", "view": "view (hand-over)"}


def _cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def _watch(session: Session, stop: threading.Event) -> None:
    """A viewer of the live view's stream: reads and discards its JPEGs."""
    while (view := session.view) is None and not stop.is_set():
        time.sleep(0.01)
    if view is None:
        return
    with urllib.request.urlopen(view.url + "stream.mjpg", timeout=5) as r:
        while not stop.is_set() and r.read1(65536):
            pass


def _watch_foxglove(session: Session, stop: threading.Event) -> None:
    """A client of the Foxglove stream, as the app is: subscribes to every topic, reads."""
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect

    while (live := session.foxglove) is None and not stop.is_set():
        time.sleep(0.01)
    if live is None:
        return
    # the session stops the server when its time is up: that ends this client
    with contextlib.suppress(ConnectionClosed, OSError), connect(
            live.url, subprotocols=["foxglove.sdk.v1"],  # type: ignore[list-item]
            max_size=None) as ws:
        channels: list[int] = []
        while len(channels) < len(TOPICS):
            msg = ws.recv(timeout=5)
            if isinstance(msg, str) and json.loads(msg)["op"] == "advertise":
                channels += [c["id"] for c in json.loads(msg)["channels"]]
        ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": i, "channelId": c} for i, c in enumerate(channels)]}))
        while not stop.is_set():
            with contextlib.suppress(TimeoutError):
                ws.recv(timeout=0.2)


def _attack(session: Session, seconds: float, stop: threading.Event) -> None:
    """Hostile clients of the live view (:mod:`hgtool.bench.attack`), in their own process."""
    while (view := session.view) is None and not stop.is_set():
        time.sleep(0.01)
    if view is None:
        return
    proc = subprocess.Popen([sys.executable, "-m", "hgtool.bench.attack", str(view.port),
                             str(seconds)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    stop.wait()
    proc.kill()
    proc.wait()


def run_once(rig: Rig, seconds: float, paced: bool, tmp: Path,
             viewers: int | None = None, foxglove: int | None = None,
             attack: bool = False) -> dict[str, Any]:
    """``viewers``: serve the live view and have that many clients watch it; ``foxglove``:
    stream to the Foxglove app, with that many clients subscribed to every topic;
    ``attack``: and the live view's hostile clients besides."""
    name = "paced" if paced else "fast"
    if viewers is not None:
        name = f"paced, view, {viewers} viewer(s)" + (", attacked" if attack else "")
    if foxglove is not None:
        name = f"paced, Foxglove, {foxglove} client(s)"
    path = tmp / f"loop-{name}-{time.monotonic_ns()}.mcap"  # the same mode may run twice
    opts = RecordOptions(out=path, trials=100_000, seed=0, realtime=paced,
                         stop_after_s=seconds, command="bench loop", view=viewers is not None,
                         view_port=0, foxglove_port=0 if foxglove is not None else None,
                         say=lambda s: None)
    session = Session(rig, opts)
    stop = threading.Event()
    watchers = [threading.Thread(target=_watch, args=(session, stop), daemon=True)
                for _ in range(viewers or 0)]
    watchers += [threading.Thread(target=_watch_foxglove, args=(session, stop), daemon=True)
                 for _ in range(foxglove or 0)]
    if attack:
        watchers.append(threading.Thread(target=_attack, args=(session, seconds, stop),
                                         daemon=True))
    for w in watchers:
        w.start()
    cpu0, wall0 = _cpu_s(), time.monotonic()
    try:
        result = session.run()
    finally:
        stop.set()
    cpu, wall = _cpu_s() - cpu0, time.monotonic() - wall0
    # the loop's own measurements (a paced run's file holds them too; a fast one's not)
    stages, work = result.stages_us, session.loop.work_us
    budget_us = 1e6 / rig.camera.fps
    out = {NAMES[s]: summary_ms(v, 0.001) for s, v in stages.items()}
    writer = result.writer_us
    out["log encode (writer)"] = summary_ms(writer["encode"], 0.001)
    out["log write (writer)"] = summary_ms(writer["write"], 0.001)
    if foxglove is not None:
        out["Foxglove stream (writer)"] = summary_ms(writer["mirror"], 0.001)
    return {
        "mode": name,
        "ticks": result.frames, "wall_s": wall,
        "stages_ms": out,
        "work_ms": summary_ms(work, 0.001),
        "ticks_over_budget": int(sum(1 for w in work if w > budget_us)),
        "rate_hz": result.frames / wall if wall else float("nan"),
        # rig time over wall time: how much faster than real time the simulation runs
        "sim_speed": result.duration_s / result.wall_s if result.wall_s else float("nan"),
        "cpu_pct": 100.0 * cpu / wall if wall else float("nan"),
        "dropped_frames": result.dropped_frames,
        **({"turned_away": session.view.server.turned_away} if attack and session.view else {}),
    }


def bench_loop(rig: Rig, resolution: tuple[int, int], seconds: float,
               viewers: tuple[int, ...] = (), foxglove: tuple[int, ...] = (),
               attack: bool = False) -> dict[str, Any]:
    """``attack``: also one viewer with and without the hostile clients, alternated twice."""
    w, h = resolution
    rig = rig.model_copy(update={"camera": CameraCfg(**(rig.camera.model_dump() |
                                                         {"width": w, "height": h}))})
    with tempfile.TemporaryDirectory() as tmp:
        fast = run_once(rig, seconds, False, Path(tmp))
        paced = run_once(rig, seconds, True, Path(tmp))
        viewed = [run_once(rig, seconds, True, Path(tmp), n) for n in viewers]
        if attack:  # alternated, so that a drift of the machine shows
            viewed += [run_once(rig, seconds, True, Path(tmp), 1, attack=a)
                       for a in (False, True, False, True)]
        streamed = [run_once(rig, seconds, True, Path(tmp), foxglove=n) for n in foxglove]
    # the fastest rate at which the whole pipeline (loop and writer) kept up
    return {"resolution": f"{w}x{h}", "budget_ms": 1000.0 / rig.camera.fps, "fast": fast,
            "paced": paced, "viewed": viewed, "streamed": streamed,
            "sustainable_hz": fast["rate_hz"]}
