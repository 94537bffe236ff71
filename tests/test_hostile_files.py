"""Hostile files: links planted at hgtool's names, files in the way, a recording still being
written, and damaged recordings (flipped bytes, wrong lengths, absurd sizes) for every
command that reads one. Nothing is written through a link or over a file; every bad input
is exit 2 with one line; a good chunk is never lost."""

import os
import struct
from pathlib import Path

import pytest
from conftest import one_line_exit_2, run_cli
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hgtool.errors import BadInput
from hgtool.log import files
from hgtool.log.inspection import inspect, recover
from hgtool.log.reader import read_recording
from hgtool.log.scan import Scan, scan
from hgtool.log.writer import McapLog
from hgtool.rig import Rig
from hgtool.session import RecordOptions, Session

COMMANDS = ("inspect", "recover", "plot", "train")


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("hostile") / "r.mcap"
    Session(Rig(), RecordOptions(out=path, trials=3, seed=4, command="test", view=False)).run()
    return path


def chunks(data: bytes) -> list[tuple[int, int]]:
    """(offset, record length) of every chunk record in an MCAP file's bytes."""
    out, pos = [], 8
    while pos + 9 <= len(data):
        opcode, length = struct.unpack_from("<BQ", data, pos)
        if opcode == 0x06:
            out.append((pos, length))
        if opcode == 0x0F:  # DataEnd
            break
        pos += 9 + length
    return out


def count_in(path: Path) -> int:
    found = Scan()
    return sum(1 for r in scan(path, found) if type(r).__name__ == "RawMessage")


# -- links and files in the way ------------------------------------------------------------


def test_no_write_through_a_link_planted_at_the_old_reserve_name(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("keep me")
    out = tmp_path / "r.mcap"
    (tmp_path / ".r.mcap.hgtool-reserve").symlink_to(victim)
    log = McapLog(out, {"a": "b"}, blocking=True)
    log.close()
    assert victim.read_text() == "keep me"
    assert read_recording(out).complete
    assert files.reserves_of(out) == []  # the reserve went with the end


@pytest.mark.parametrize("dangling", [False, True])
def test_a_link_at_the_output_is_refused(tmp_path, capsys, dangling):
    victim = tmp_path / "victim.txt"
    if not dangling:
        victim.write_text("keep me")
    out = tmp_path / "r.mcap"
    out.symlink_to(victim)
    line = one_line_exit_2(["record", "--sim", "--trials", "1", "--out", str(out)], capsys)
    assert "already exists" in line
    assert out.is_symlink() and (dangling or victim.read_text() == "keep me")
    assert not victim.exists() if dangling else True


def test_a_default_name_already_taken_gets_the_next_number(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    first = files.timestamped("replay")
    assert first.name.startswith("replay-") and first.suffix == ".mcap" and not first.exists()
    first.write_bytes(b"a run begun in the same second")
    second = files.timestamped("replay")
    assert second != first and not second.exists()
    second.symlink_to(tmp_path / "nowhere")  # a dangling link is taken too
    third = files.timestamped("replay")
    assert third not in (first, second) and not os.path.lexists(third)


def test_recover_never_writes_over_a_file_or_through_a_link(recording, tmp_path, capsys):
    victim = tmp_path / "victim.txt"
    victim.write_text("keep me")
    out = tmp_path / "fixed.mcap"
    out.symlink_to(victim)
    line = one_line_exit_2(["recover", str(recording), "-o", str(out)], capsys)
    assert "already exists" in line and victim.read_text() == "keep me"
    line = one_line_exit_2(["recover", str(recording), "-o", str(out), "--force"], capsys)
    assert "is a link" in line and victim.read_text() == "keep me"  # not even with --force
    plain = tmp_path / "plain.mcap"
    plain.write_text("old")
    code, _, err = run_cli(["recover", str(recording), "-o", str(plain), "--force"], capsys)
    assert code == 0, err
    assert read_recording(plain).complete  # replaced in one step
    assert not list(tmp_path.glob(".plain.mcap.*"))  # no temporary file left behind


def test_plot_and_replay_plot_do_not_replace_a_file(recording, tmp_path, capsys):
    precious = tmp_path / "precious.png"
    precious.write_bytes(b"a recording someone named .png")
    one_line_exit_2(["plot", str(recording), "-o", str(precious)], capsys)
    assert precious.read_bytes() == b"a recording someone named .png"


def test_recover_refuses_a_recording_still_being_written(tmp_path, capsys):
    live = tmp_path / "live.mcap"
    log = McapLog(live, {"a": "b"}, blocking=True)
    try:
        reserve = files.reserves_of(live)
        assert len(reserve) == 1
        line = one_line_exit_2(["recover", str(live), "-o", str(tmp_path / "x.mcap")], capsys)
        assert "still writing it" in line
        assert reserve[0].exists()  # the live writer keeps its reserve
    finally:
        log.close()


def test_recover_removes_a_dead_writers_reserve(recording, tmp_path):
    cut = tmp_path / "cut.mcap"
    data = recording.read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3])
    reserve = tmp_path / ".cut.mcap.abc123.hgtool-reserve"
    reserve.write_bytes(bytes(1024))
    r = recover(cut, tmp_path / "fixed.mcap")
    assert r.messages > 0 and not reserve.exists()


def test_train_checks_its_output_before_training(recording, tmp_path, capsys):
    line = one_line_exit_2(["train", str(recording), "--out", str(tmp_path / "no" / "m.st")],
                           capsys)
    assert "does not exist" in line
    (tmp_path / "m.st").write_text("x")
    line = one_line_exit_2(["train", str(recording), "--out", str(tmp_path / "m.st")], capsys)
    assert "already exists" in line


def test_a_disk_too_small_for_the_reserve_leaves_no_reserve(tmp_path, monkeypatch):
    import errno

    real = os.fdopen

    class Full:
        def __init__(self, f):
            self.f = f

        def __enter__(self):
            return self

        def __exit__(self, *a):
            self.f.close()

        def write(self, data):
            raise OSError(errno.ENOSPC, "No space left on device")

    def fdopen(fd, mode="r", *a, **k):
        f = real(fd, mode, *a, **k)
        name = os.readlink(f"/proc/self/fd/{fd}")
        return Full(f) if name.endswith(files.RESERVE_SUFFIX) else f

    monkeypatch.setattr("hgtool.log.guarded_file.os.fdopen", fdopen)
    out = tmp_path / "r.mcap"
    McapLog(out, {"a": "b"}, blocking=True).close()
    assert files.reserves_of(out) == [] and read_recording(out).complete


# -- damaged recordings ----------------------------------------------------------------------


def damaged(recording: Path, tmp_path: Path, how: str, which: int) -> tuple[Path, int]:
    """A copy of the recording with chunk ``which`` damaged ``how``; and the number of
    messages outside that chunk."""
    data = bytearray(recording.read_bytes())
    cs = chunks(bytes(data))
    pos, length = cs[which % len(cs)]
    body = pos + 9
    if how == "flip":  # bytes flipped inside the compressed records
        for k in range(body + 60, min(body + 60 + 64, pos + 9 + length)):
            data[k] ^= 0x5A
    elif how == "terabyte":  # the chunk claims 1 TB unpacked
        struct.pack_into("<Q", data, body + 16, 1 << 40)
    elif how == "length":  # the record's length is off
        struct.pack_into("<Q", data, pos + 1, length + 12345)
    elif how == "crc":
        struct.pack_into("<I", data, body + 24, 0xDEADBEEF)
    out = tmp_path / f"{how}-{which}.mcap"
    out.write_bytes(bytes(data))
    intact = tmp_path / "intact.mcap"
    if not intact.exists():
        intact.write_bytes(recording.read_bytes())
    total = count_in(intact)
    return out, total


@pytest.mark.parametrize("how", ["flip", "terabyte", "length", "crc"])
def test_one_damaged_chunk_is_skipped_and_the_rest_kept(recording, tmp_path, capsys, how):
    path, total = damaged(recording, tmp_path, how, 1)
    found = Scan()
    kept = sum(1 for r in scan(path, found) if type(r).__name__ == "RawMessage")
    assert found.damage and "offset" in str(found.damage[0])
    assert 0 < kept < total
    fixed = tmp_path / f"fixed-{how}.mcap"
    r = recover(path, fixed)
    assert r.messages == kept and r.skipped  # every good chunk around it
    assert read_recording(fixed).complete
    found_inspect = inspect(path)
    assert not found_inspect.complete and found_inspect.damage
    code, _, err = run_cli(["inspect", str(path)], capsys)
    assert code == 0 and "DAMAGED" in err and "skipped: offset" in err
    code, _, err = run_cli(["plot", str(path), "-o", str(tmp_path / f"{how}.png")], capsys)
    assert code == 0 and "Traceback" not in err


@pytest.mark.parametrize("how", [None, "flip", "length"])
def test_reading_some_topics_gives_what_reading_all_gives_of_them(recording, tmp_path, how):
    # the scan skips the other topics' messages before slicing them out
    path = recording if how is None else damaged(recording, tmp_path, how, 1)[0]
    topics = ["/arm/state", "/trial", "/vision/target"]
    every, some = read_recording(path), read_recording(path, topics)
    assert some.messages == [m for m in every.messages if m.topic in topics] != []
    assert (some.complete, some.damage, some.metadata) == (every.complete, every.damage,
                                                           every.metadata)


@pytest.mark.parametrize("joints", [
    [{"position": 0.1}] * 4,  # too few
    [{"position": 0.1}] * 4 + [{"position": True}],  # a bool is not a number
    [{"position": 0.1}] * 4 + [{"velocity": 0.0}],
    [{"position": 0.1}] * 4 + ["0.1"],
    [{"position": 0.1}] * 4 + [{"position": "0.1"}],
    [{"position": 0.1}] * 4 + [{"position": 1e308}, {"position": 1e308}],  # overflows
    "joints",
])
def test_arm_messages_without_five_finite_positions_are_malformed(joints):
    from hgtool.log.reader import WELL_FORMED

    good = {"joints": [{"position": 0.1}] * 5 + [{"position": 2}]}
    assert WELL_FORMED["/arm/state"](good) and WELL_FORMED["/arm/command"](good)
    assert not WELL_FORMED["/arm/state"]({"joints": joints})


@settings(max_examples=40, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cuts=st.lists(st.tuples(st.floats(0, 1), st.integers(1, 64), st.integers(1, 255)),
                     min_size=1, max_size=4),
       truncate=st.one_of(st.none(), st.floats(0, 1)))
def test_random_damage_never_crashes_a_reader(recording, tmp_path_factory, cuts, truncate):
    data = bytearray(recording.read_bytes())
    for where, n, xor in cuts:
        start = 8 + int(where * (len(data) - 8 - n))
        for k in range(start, start + n):
            data[k] ^= xor
    if truncate is not None:
        data = data[: int(truncate * len(data))]
    d = tmp_path_factory.mktemp("damaged")
    path = d / "d.mcap"
    path.write_bytes(bytes(data))
    for attempt in (lambda: read_recording(path), lambda: inspect(path),
                    lambda: recover(path, d / "fixed.mcap")):
        try:
            attempt()
        except BadInput as exc:
            assert "\n" not in str(exc)


def test_damaged_recordings_through_every_command(recording, tmp_path, capsys):
    path, _ = damaged(recording, tmp_path, "terabyte", 0)
    for name in COMMANDS:
        args = {"inspect": ["inspect", str(path)],
                "recover": ["recover", str(path), "-o", str(tmp_path / "f.mcap")],
                "plot": ["plot", str(path), "-o", str(tmp_path / "f.png")],
                "train": ["train", str(path), "--out", str(tmp_path / "m.st"), "--epochs", "20",
                          "--rollout-epochs", "0", "--teacher", "commands"]}[name]
        code, _, err = run_cli(args, capsys)
        assert code in (0, 2), (name, err)
        assert "Traceback" not in err and "MemoryError" not in err, (name, err)


def test_garbage_is_not_recovered_into_an_empty_file(tmp_path, capsys):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"\x89MCAP0\r\n" + os.urandom(4096))
    line = one_line_exit_2(["recover", str(junk), "-o", str(tmp_path / "f.mcap")], capsys)
    assert "no message survives" in line and not (tmp_path / "f.mcap").exists()


def test_a_nan_in_a_recording_is_skipped_not_learned(recording, tmp_path, capsys):
    from mcap.writer import CompressionType, Writer

    from hgtool.learn.policy import load_policy
    from hgtool.log.scan import RawMessage

    poisoned = tmp_path / "nan.mcap"
    topics, done = {}, False
    with poisoned.open("wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start()
        ids: dict[int, int] = {}
        schemas: dict[int, int] = {}
        for r in scan(recording, Scan()):
            kind = type(r).__name__
            if kind == "Schema":
                schemas[r.id] = w.register_schema(r.name, r.encoding, r.data)
            elif kind == "Channel":
                topics[r.id] = r.topic
                ids[r.id] = w.register_channel(r.topic, r.message_encoding,
                                               schemas.get(r.schema_id, 0))
            elif kind == "Metadata":
                w.add_metadata(r.name, r.metadata)
            elif isinstance(r, RawMessage):
                data = r.data
                if not done and topics[r.channel_id] == "/arm/command" and r.sequence == 40:
                    text = data.decode()
                    i = text.index('"position":') + len('"position":')
                    j = text.index(",", i)
                    data, done = (text[:i] + "NaN" + text[j:]).encode(), True
                w.add_message(ids[r.channel_id], r.log_time, data, r.publish_time, r.sequence)
        w.finish()
    assert done
    assert read_recording(poisoned).malformed == 1
    out = tmp_path / "m.safetensors"
    code, _, err = run_cli(["train", str(poisoned), "--out", str(out), "--epochs", "20",
                            "--rollout-epochs", "0", "--teacher", "commands"], capsys)
    assert code == 0, err
    load_policy(out)  # every weight finite (the loader checks), nothing learned from NaN


def test_a_file_size_limit_ends_with_a_complete_file(tmp_path):
    import resource
    import subprocess
    import sys

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (5_000_000, 5_000_000))

    p = subprocess.run([sys.executable, "-m", "hgtool", "record", "--sim", "--trials", "8",
                        "--out", "r.mcap"], cwd=tmp_path, preexec_fn=limit,
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 1 and "file-size limit" in p.stderr.splitlines()[-1]
    assert read_recording(tmp_path / "r.mcap").complete
    assert files.reserves_of(tmp_path / "r.mcap") == []
