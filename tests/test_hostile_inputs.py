"""Hostile inputs: rig files, model files and command-line values drawn to break hgtool,
and signals at awkward moments. Each bad input is exit 2 with one line naming what is
wrong; nothing hangs, nothing is a traceback, and a damaged model never moves an arm."""

import contextlib
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import one_line_exit_2
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from safetensors.numpy import load_file, save_file

from hgtool.errors import BadInput
from hgtool.learn.norm import Norm
from hgtool.learn.policy import Net, Policy, load_policy, save_policy
from hgtool.rig import Rig, load_rig, parse_rig

HYPOTHESIS = settings(max_examples=60, deadline=None, derandomize=True,
                      suppress_health_check=[HealthCheck.function_scoped_fixture])


# -- rig files ---------------------------------------------------------------------------

FIELDS = {  # section → key → a value it accepts
    "arm": {"baud": 9600, "at_exit": "park", "home_timeout_s": 5.0, "camera_offset_m": [0, 0, 0]},
    "camera": {"fps": 30.0, "width": 320, "timeout_s": 1.0},
    "vision": {"object_size_mm": [25.0, 30.0], "min_area_px": 20, "center_area_px": 10.0},
    "guidance": {"sigma": 0.5, "scale_per_px": 0.01, "max_force": 0.8, "rotation_deg": 0.0},
    "mapping": {"reach_min_m": 0.27, "reach_max_m": 0.385, "yaw_rate_deg_s": 16.0},
    "trials": {"hold_s": 0.1, "timeout_s": 10.0, "settle_s": 0.5},
    "sim": {"table_z_m": -0.4, "noise_std": 3.0},
    "replay": {"max_joint_rate_deg_s": 90.0},
}
hostile = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True), st.integers(-(2**70), 2**70),
    st.text(max_size=8), st.booleans(), st.lists(st.floats(allow_nan=True), max_size=4),
    st.dictionaries(st.text(max_size=4), st.integers(), max_size=2))


@HYPOTHESIS
@given(section=st.sampled_from(sorted(FIELDS)), data=st.data(), value=hostile)
def test_any_rig_value_is_accepted_sane_or_refused_in_one_line(section, data, value):
    key = data.draw(st.sampled_from(sorted(FIELDS[section])))
    try:
        rig = parse_rig({section: {key: value}}, "r.toml")
    except BadInput as exc:
        text = str(exc)
        assert "\n" not in text and text.startswith("r.toml: ") and text.count("got") <= 1
        return
    # accepted: every number in the rig is finite
    def finite(v):
        if isinstance(v, float):
            assert math.isfinite(v)
        elif isinstance(v, dict):
            for x in v.values():
                finite(x)
        elif isinstance(v, list):
            for x in v:
                finite(x)
    finite(rig.model_dump())


@pytest.mark.parametrize(("text", "words"), [
    ("[[trials.places]]\nx_m = nan\ny_m = 0.0", "finite"),
    ("[[trials.places]]\nx_m = 0.3\ny_m = 0.0\nyaw_deg = inf", "finite"),
    ("[mapping]\nreach_max_m = inf", "finite"),
    ("[arm]\ncamera_offset_m = [nan, 0.0, 0.0]", "finite"),
    ("[sim]\ntable_z_m = -inf", "finite"),
    ("[vision]\nobject_size_mm = [0.0, 30.0]", "greater than 0"),
    ("[vision]\nobject_size_mm = [-5.0, 30.0]", "greater than 0"),
    ("[arm]\nbaud = 9600.0", "whole number"),
    ("[trials]\nhold_s = 5.0\ntimeout_s = 2.0", "hold_s expected below timeout_s"),
    ("x = " + "[" * 3000 + "]" * 3000, "nested too deeply"),
    ("[camera\n", "TOML syntax error"),
])
def test_bad_rig_files(tmp_path, text, words):
    path = tmp_path / "r.toml"
    path.write_text(text)
    with pytest.raises(BadInput, match=words) as exc:
        load_rig(path)
    assert "\n" not in str(exc.value) and str(exc.value).count("got") <= 1


def test_ssc32_pulse_bounds_the_wrong_way_round(tmp_path):
    joints = "\n".join(f"[[arm.joints]]\nname = \"j{i}\"\nus_min = 2000\nus_max = 1000\n"
                       for i in range(6))
    path = tmp_path / "r.toml"
    path.write_text(joints)
    with pytest.raises(BadInput, match="us_min < us_max"):
        load_rig(path)


def test_a_byte_order_mark_is_fine(tmp_path):
    path = tmp_path / "r.toml"
    path.write_bytes(b"\xef\xbb\xbf[arm]\nat_exit = \"stop\"\n")
    assert load_rig(path).arm.at_exit == "stop"


def test_a_rig_file_that_never_ends_is_refused(capsys):
    line = one_line_exit_2(["record", "--sim", "--config", "/dev/zero", "--out", "/tmp/x.mcap"],
                           capsys)
    assert "larger than" in line


# -- model files -------------------------------------------------------------------------


def tiny_policy(history: int = 1, hidden: int = 3) -> Policy:
    rng = np.random.default_rng(0)
    nets = []
    for n in range(1, 6):
        inputs = 2 + (n - 1) + history + 1
        norm = Norm(np.zeros(inputs), np.ones(inputs), np.zeros(1), np.full(1, 0.01))
        nets.append(Net(rng.normal(size=(hidden, inputs)) * 0.1, np.zeros(hidden),
                        rng.normal(size=(1, hidden)) * 0.1, np.zeros(1),
                        np.zeros((1, inputs)), norm))
    return Policy("hierarchical", history, ("j1", "j2", "j3", "j4", "j5"), nets)


@pytest.fixture
def model(tmp_path) -> Path:
    path = tmp_path / "m.safetensors"
    save_policy(path, tiny_policy())
    return path


def rewrite(path: Path, header_edit=None, tensor_edit=None) -> Path:
    from safetensors import safe_open

    with safe_open(str(path), framework="numpy") as f:
        header = json.loads(f.metadata()["hgtool"])
    tensors = load_file(str(path))
    if header_edit:
        header = header_edit(header)
    if tensor_edit:
        tensor_edit(tensors)
    out = path.with_name("bad.safetensors")
    out.unlink(missing_ok=True)
    save_file(tensors, str(out), metadata={"hgtool": json.dumps(header)})
    return out


def edit(key, value):
    def f(h):
        h[key] = value
        return h
    return f


@pytest.mark.parametrize(("header_edit", "words"), [
    (edit("nets", 0), "nets expected 5"),
    (edit("nets", -1), "nets expected a whole number"),
    (edit("nets", 3), "nets expected 5"),
    (edit("nets", "5"), "nets expected a whole number"),
    (edit("history", 7), "expected shape"),
    (edit("history", -2), "history expected"),
    (edit("joint_names", ["a", "b", "c"]), "nets expected 3"),
    (edit("joint_names", ["j1", "j1", "j3", "j4", "j5"]), "distinct"),
    (edit("arch", "deep"), "arch expected"),
    (lambda h: [h], "is a list"),
    (lambda h: {**h, "normalisation": {**h["normalisation"],
                                       "net2": {**h["normalisation"]["net2"], "x_std": [0.0] * 5}}},
     "x_std expected positive"),
    (lambda h: {**h, "normalisation": {**h["normalisation"],
                                       "net1": {**h["normalisation"]["net1"], "d_mean": [1e400]}}},
     "finite"),
])
def test_damaged_headers_are_refused(model, header_edit, words):
    bad = rewrite(model, header_edit=header_edit)
    with pytest.raises(BadInput, match=words) as exc:
        load_policy(bad)
    assert "\n" not in str(exc.value) and str(bad) in str(exc.value)


@pytest.mark.parametrize(("tensor_edit", "words"), [
    (lambda t: t.pop("net3.w2"), "net3.w2 is missing"),
    (lambda t: t.__setitem__("net2.w1", np.zeros((3, 9), np.float32)), "net2.w1 expected shape"),
    (lambda t: t.__setitem__("net1.b1", np.full(3, np.nan, np.float32)), "non-finite"),
    (lambda t: t.__setitem__("net1.b2", np.zeros(1, np.int32)), "float32"),
    (lambda t: t.__setitem__("extra", np.zeros(1, np.float32)), "unexpected tensors"),
])
def test_damaged_tensors_are_refused(model, tensor_edit, words):
    with pytest.raises(BadInput, match=words):
        load_policy(rewrite(model, tensor_edit=tensor_edit))


header_values = st.one_of(st.none(), st.booleans(), st.integers(-3, 12), st.floats(),
                          st.text(max_size=5), st.lists(st.integers(-1, 6), max_size=6))


@HYPOTHESIS
@given(key=st.sampled_from(["nets", "history", "arch", "joint_names", "normalisation", "hold",
                            "format_version"]),
       value=header_values)
def test_any_header_loads_a_working_policy_or_is_refused(tmp_path_factory, key, value):
    d = tmp_path_factory.mktemp("m")
    path = d / "m.safetensors"
    save_policy(path, tiny_policy())
    bad = rewrite(path, header_edit=edit(key, value))
    try:
        policy = load_policy(bad)
    except BadInput as exc:
        assert "\n" not in str(exc)
        return
    state = policy.start(np.zeros(5))
    assert np.all(np.isfinite(policy.step(state, (10.0, -5.0))))  # every joint predicted


def test_a_damaged_model_never_moves_the_arm(model, tmp_path, capsys):
    bad = rewrite(model, header_edit=edit("nets", 0))
    line = one_line_exit_2(["replay", str(bad), "--dry-run", "--out", str(tmp_path / "r.mcap")],
                           capsys)
    assert "damaged hgtool model" in line and not (tmp_path / "r.mcap").exists()


# -- command-line values -------------------------------------------------------------------


@pytest.mark.parametrize("args", [
    ["record", "--sim", "--seed", "-1"],
    ["record", "--sim", "--baud", "-9600"],
    ["record", "--sim", "--baud", "123"],
    ["record", "--sim", "--trials", "99999999999999999999999"],
    ["record", "--sim", "--places", "100000"],
    ["record", "--sim", "--trials", "x"],
    ["record", "--sim", "--guidance", "sometimes"],
    ["record", "--sim", "--fault", "camera@soon"],
    ["record", "--sim", "--arm-port", "/dev/null", "--arm-protocol", "p2os", "--fault", "arm@1s"],
    ["record", "--bogus"],
    ["replay", "MODEL", "--dry-run", "--held-out"],
    ["replay", "MODEL", "--dry-run", "--trial", "1", "--held-out", "--recording", "r.mcap"],
    ["replay", "MODEL", "--dry-run", "--sim"],
    ["replay", "MODEL", "--dry-run", "--place", "nan,nan"],
    ["replay", "MODEL", "--dry-run", "--place", "inf,0"],
    ["replay", "MODEL", "--dry-run", "--place", "0.3"],
    ["replay", "MODEL", "--dry-run", "--places", "3", "--place", "0.3,0"],
    ["replay", "MODEL", "--places", "3"],
    ["replay", "MODEL", "--dry-run", "--controller", "magic"],
    ["train", "nothing-here.mcap", "--out", "m.st"],
    ["inspect", "/dev/null"],
    ["bench", "centering", "--trials", "1"],
])
def test_bad_command_lines_are_one_line_exit_2(args, model, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    args = [str(model) if a == "MODEL" else a for a in args]
    out = [] if args[0] in ("inspect", "bench", "train") or "--out" in args else \
        ["--out", str(tmp_path / "o.mcap")]
    one_line_exit_2(args + out, capsys)
    assert not (tmp_path / "o.mcap").exists()


def test_json_is_valid_json_with_null_for_non_finite(capsys):
    from hgtool import ui

    ui.print_json({"a": math.nan, "b": [math.inf, 1.0], "c": {"d": -math.inf}})
    assert json.loads(capsys.readouterr().out) == {"a": None, "b": [None, 1.0], "c": {"d": None}}


# -- signals -------------------------------------------------------------------------------


def hgtool(*args: str, cwd: Path) -> subprocess.Popen:
    # with faulthandler: a run that hangs can be made to say where (``ended``)
    return subprocess.Popen([sys.executable, "-X", "faulthandler", "-m", "hgtool", *args],
                            cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})


def ended(p: subprocess.Popen, timeout: float = 20) -> str:
    """The run's stderr once it has ended; if it has not within ``timeout``, the test fails
    with every thread's stack (SIGABRT makes faulthandler print them)."""
    try:
        return p.communicate(timeout=timeout)[1]
    except subprocess.TimeoutExpired:
        p.send_signal(signal.SIGABRT)
        err = p.communicate(timeout=10)[1]
        pytest.fail(f"still running {timeout:.0f} s after the signal; its threads:\n{err[-6000:]}")


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_ends_record_safely_with_a_complete_file(tmp_path, sig):
    from hgtool.log.reader import read_recording

    p = hgtool("record", "--sim", "--realtime", "--trials", "3", "--out", "r.mcap", cwd=tmp_path)
    deadline = time.monotonic() + 20
    while not (tmp_path / "r.mcap").exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(1.0)  # well into the first trial
    p.send_signal(sig)
    err = ended(p)
    assert p.returncode == 1, err
    name = "SIGTERM" if sig == signal.SIGTERM else "Ctrl-C"
    assert err.strip().splitlines()[-1].startswith(f"hgtool: error: interrupted ({name})")
    rec = read_recording(tmp_path / "r.mcap")
    assert rec.complete and rec.topic("/trial")[-1].data["event"] == "abort"
    force = rec.topic("/guidance/force")[-1].data
    assert (force["fx"], force["fy"]) == (0.0, 0.0)


def test_a_signal_before_anything_started_says_so(tmp_path):
    p = hgtool("record", "--sim", "--realtime", "--trials", "3", "--out", "r.mcap", cwd=tmp_path)
    time.sleep(0.05)  # still importing
    p.send_signal(signal.SIGTERM)
    err = ended(p)
    assert p.returncode in (1, 130, -signal.SIGTERM), err
    if p.returncode == 130:
        assert err.strip().splitlines()[-1] == "hgtool: interrupted (SIGTERM)"
    assert "Traceback" not in err


def test_shutdown_is_not_cut_short_by_more_signals(tmp_path, monkeypatch):
    """Signals that arrive while the safe ending runs wait for it to finish."""
    from hgtool import signals

    done = []
    with pytest.raises(KeyboardInterrupt), signals.deferred():
        os.kill(os.getpid(), signal.SIGINT)
        os.kill(os.getpid(), signal.SIGTERM)
        done.append("closed")
    assert done == ["closed"]


def test_rig_defaults_hold():
    assert Rig().replay.max_joint_rate_deg_s == 90.0


def test_a_held_exchange_hands_its_signal_to_the_handler_before_it():
    """Inside the safe ending a held block's signal is only noted (the ending goes on);
    outside, it ends the run after the block, not in its middle."""
    from hgtool import signals

    done = []
    with pytest.raises(KeyboardInterrupt), signals.deferred():
        with signals.held():
            os.kill(os.getpid(), signal.SIGINT)
            done.append("sent")
        done.append("ending went on")
    with signals.installed(), pytest.raises(KeyboardInterrupt), signals.held():
        os.kill(os.getpid(), signal.SIGTERM)
        done.append("sent whole")
    assert done == ["sent", "ending went on", "sent whole"]
    assert signals.reason() == "interrupted (SIGTERM)"


def test_a_held_block_holds_under_any_handler_and_nested():
    """Under a handler of its own a held block notes the signal (not swapping handlers);
    under another (Python's own Ctrl-C) it swaps them; nested, the outer block raises it."""
    from hgtool import signals

    done = []
    before = signal.signal(signal.SIGINT, signal.default_int_handler)  # nohup ignores it
    try:
        for handler in (contextlib.nullcontext(), signals.installed()):
            with handler, pytest.raises(KeyboardInterrupt), signals.held():
                with signals.held():
                    os.kill(os.getpid(), signal.SIGINT)
                    done.append("inner whole")
                done.append("outer whole")
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, before)
    assert done == ["inner whole", "outer whole"] * 2


message_values = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**70), 2**70) | st.text(max_size=6)
    | st.floats(allow_nan=True, allow_infinity=True) | st.builds(np.float64, st.floats()),
    lambda inner: st.lists(inner, max_size=4)
    | st.dictionaries(st.text(max_size=4) | st.integers(-5, 5), inner, max_size=4),
    max_leaves=12)


@HYPOTHESIS
@given(payload=message_values)
def test_a_messages_json_is_the_json_modules_in_value_and_in_what_it_refuses(payload):
    """The writer's orjson encoding refuses what ``json.dumps(allow_nan=False)`` refuses
    (a NaN, an infinity) with the same error, and writes the same values otherwise."""
    from hgtool.log.writer import to_json

    try:
        expected = json.loads(json.dumps(payload, allow_nan=False))
    except (ValueError, TypeError) as exc:
        with pytest.raises(type(exc)):
            to_json(payload)
        return
    assert json.loads(to_json(payload)) == expected
