"""The hand-over from the loop to the writer thread: a bound that drops or waits, a wait
until everything handed over is written, and several threads putting at once; and the
writer with hardware, which drops what does not fit and never makes the loop wait."""

import queue
import threading

import pytest
from test_writer_process import META, ticks  # the writer's tests' ticks: a frame, a dict, a builder

from hgtool.log.handoff import Handoff
from hgtool.log.inspection import inspect
from hgtool.log.writer import McapLog


def test_what_does_not_fit_is_refused_without_block_and_fits_once_one_is_done():
    h: Handoff[int] = Handoff(2)
    assert h.put(1, block=False) and h.put(2, block=False)
    assert not h.put(3, block=False)
    assert h.get(timeout=1) == 1  # got: there is room again, as in queue.Queue
    assert h.put(3, block=False)
    assert not h.put(4, block=False)
    h.done()
    assert [h.get(timeout=1), h.get(timeout=1)] == [2, 3]
    with pytest.raises(queue.Empty):
        h.get(timeout=0.01)


def test_a_blocking_put_waits_for_room_and_join_for_every_item():
    h: Handoff[int] = Handoff(1)
    h.put(0)
    put = threading.Thread(target=h.put, args=(1,))
    put.start()
    put.join(0.2)
    assert put.is_alive()  # no room until the first is done
    h.get(timeout=1)
    h.done()
    put.join(5)
    assert not put.is_alive()
    joined = threading.Thread(target=h.join)
    joined.start()
    joined.join(0.2)
    assert joined.is_alive()  # the second is put, not done
    assert h.get(timeout=1) == 1
    h.done()
    joined.join(5)
    assert not joined.is_alive()


def test_several_threads_put_at_once_and_each_ones_items_come_in_order():
    h: Handoff[tuple[int, int]] = Handoff(16)
    got: list[tuple[int, int]] = []

    def take() -> None:
        while len(got) < 4 * 500:
            got.append(h.get(timeout=5))
            h.done()

    taker = threading.Thread(target=take)
    taker.start()
    putters = [threading.Thread(target=lambda k=k: [h.put((k, i)) for i in range(500)])
               for k in range(4)]
    for t in putters:
        t.start()
    for t in putters:
        t.join(10)
    h.join()
    taker.join(5)
    assert len(got) == 2000
    for k in range(4):
        assert [i for j, i in got if j == k] == list(range(500))


def test_with_hardware_the_writer_drops_what_does_not_fit_and_never_waits(tmp_path):
    """The writer thread is held up (a stalled mirror: a live stream that hangs); puts
    still return at once, what does not fit in the queue is counted as dropped, and the
    rest is written once the writer goes on."""
    entered, go = threading.Event(), threading.Event()
    safety = threading.Timer(10, go.set)  # a put that blocked would otherwise hang here
    safety.start()

    def stalled(topic: str, t_ns: int, data: bytes) -> None:
        entered.set()
        go.wait()

    batches = list(ticks(8))
    log = McapLog(tmp_path / "r.mcap", META, blocking=False, max_queue=3)
    log.mirror = stalled
    log.put(batches[0])
    assert entered.wait(5)  # the writer holds the first batch
    for batch in batches[1:]:
        log.put(batch)
    assert not go.is_set()  # every put returned while the writer was stalled
    assert log.dropped == 4 * len(batches[0])  # 3 wait, 4 did not fit
    go.set()
    safety.cancel()
    log.close()
    report = inspect(tmp_path / "r.mcap")
    assert report.complete
    assert report.topics["/camera/image"].count == 4
