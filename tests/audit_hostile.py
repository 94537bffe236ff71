"""The hostile-input audit: hundreds of bad inputs through the real entry point, each
classified by how hgtool answered. Not part of the test run (the suites test_hostile_*.py
are); run it to re-measure the table in docs/hardening.md:

    python tests/audit_hostile.py [--json]

Each input runs in-process through ``hgtool.cli.main`` with a 60 s alarm. Outcomes:
``one line`` (the exit code expected, and one error line, or a success where the input is
usable), ``box`` (typer's multi-line usage box), ``traceback``, ``hang``, ``wrong`` (an
exit code other than the one expected, e.g. a bad value accepted).
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import signal
import struct
import sys
import tempfile
from collections import Counter
from collections.abc import Callable
from pathlib import Path

from safetensors import safe_open
from safetensors.numpy import load_file, save_file


class Hang(Exception):
    pass


def run(args: list[str], cwd: Path) -> tuple[int | str, str]:
    """(exit code or 'traceback'/'hang', stderr) of ``hgtool ARGS``."""
    from hgtool.cli import main

    def alarm(signum, frame):
        raise Hang

    err = io.StringIO()
    old_argv, old_cwd = sys.argv, os.getcwd()
    sys.argv = ["hgtool", *args]
    os.chdir(cwd)
    previous_alarm = signal.signal(signal.SIGALRM, alarm)
    signal.alarm(60)
    code: int | str
    from hgtool import ui

    console_file = ui.err._file  # None: it writes to whatever sys.stderr is at the time
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            ui.err.file = err
            main()
        code = 0
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 1
    except Hang:
        code = "hang"
    except BaseException as exc:  # that is what is measured
        code = "traceback"
        err.write(f"{type(exc).__name__}: {exc}")
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous_alarm)
        sys.argv = old_argv
        os.chdir(old_cwd)
        ui.err._file = console_file  # as it was: the tests after this capture it again
    return code, err.getvalue()


def classify(code: int | str, err: str, expected: tuple[int, ...]) -> str:
    if code in ("hang", "traceback") or "Traceback" in err:
        return "hang" if code == "hang" else "traceback"
    if "╭" in err:
        return "box"
    if code not in expected:
        return "wrong"
    if code != 0:
        lines = [ln for ln in err.strip().splitlines() if "error" in ln]
        if len(lines) != 1:
            return "wrong"
    return "one line"


# -- the inputs ------------------------------------------------------------------------------

RIG_KEYS = {
    "arm": ["baud", "at_exit", "home_timeout_s", "camera_offset_m", "home_deg", "init_wait_s",
            "power_wait_s", "reply_timeout_s"],
    "camera": ["fps", "width", "height", "timeout_s", "fov_diag_deg"],
    "vision": ["object_size_mm", "min_area_px", "center_area_px", "hsv_low", "open_kernel_px"],
    "guidance": ["sigma", "scale_per_px", "max_force", "rotation_deg", "far_sizes",
                 "axis_signs"],
    "mapping": ["reach_min_m", "reach_max_m", "yaw_rate_deg_s", "deadzone"],
    "trials": ["hold_s", "timeout_s", "settle_s", "place_margin_px"],
    "sim": ["table_z_m", "noise_std"],
    "replay": ["max_joint_rate_deg_s"],
}
BAD_VALUES = ["nan", "inf", "-inf", "-1e300", "1e300", '"x"', "true", "[]", "{a = 1}"]


def rig_inputs(d: Path) -> list[tuple[str, list[str], tuple[int, ...]]]:
    out = []
    for section, keys in RIG_KEYS.items():
        for key in keys:
            for i, value in enumerate(BAD_VALUES):
                f = d / f"{section}-{key}-{i}.toml"
                f.write_text(f"[{section}]\n{key} = {value}\n")
                out.append((f"rig {section}.{key} = {value}",
                            ["record", "--sim", "--trials", "1", "--config", str(f),
                             "--out", str(d / f"o-{f.stem}.mcap")], (2,)))
    extra = {
        "place-nan": "[[trials.places]]\nx_m = nan\ny_m = 0.0\n",
        "place-inf-yaw": "[[trials.places]]\nx_m = 0.3\ny_m = 0.0\nyaw_deg = inf\n",
        "size-zero": "[vision]\nobject_size_mm = [0.0, 30.0]\n",
        "us-swapped": "".join(f'[[arm.joints]]\nname = "j{i}"\nus_min = 2000\nus_max = 1000\n'
                              for i in range(6)),
        "hold-over-timeout": "[trials]\nhold_s = 5.0\ntimeout_s = 2.0\n",
        "baud-float": "[arm]\nbaud = 9600.0\n",
        "deep": "x = " + "[" * 5000 + "]" * 5000 + "\n",
        "syntax": "[camera\n",
        "unknown-key": "[camera]\nfsp = 30\n",
        "unknown-section": "[cameras]\nfps = 30\n",
        "bom-bad": "\ufeff[camera\n",
        "empty-name": '[[arm.joints]]\nname = ""\n',
    }
    for name, text in extra.items():
        f = d / f"{name}.toml"
        f.write_text(text)
        out.append((f"rig {name}", ["record", "--sim", "--trials", "1", "--config", str(f),
                                    "--out", str(d / f"o-{name}.mcap")], (2,)))
    for name, path in {"dev-zero": "/dev/zero", "missing": str(d / "nope.toml"),
                       "folder": str(d)}.items():
        out.append((f"rig {name}", ["record", "--sim", "--trials", "1", "--config", path,
                                    "--out", str(d / f"o-{name}.mcap")], (2,)))
    return out


def cli_inputs(d: Path, model: Path, rec: Path) -> list[tuple[str, list[str], tuple[int, ...]]]:
    ro = d / "readonly"
    ro.mkdir(exist_ok=True)
    ro.chmod(0o500)
    existing = d / "existing.mcap"
    existing.write_bytes(b"precious")
    link = d / "link.mcap"
    if not link.exists():
        link.symlink_to(d / "victim")
    o = str(d / "cli-out.mcap")
    cases: list[tuple[str, list[str]]] = []
    numbers = ["-1", "0", "x", "1e3", "99999999999999999999999", "nan", "--", ""]
    for opt in ("--trials", "--places", "--seed", "--baud", "--command-noise", "--view-port",
                "--foxglove-port"):
        for v in numbers:
            if v == "0" and opt in ("--seed", "--command-noise", "--view-port", "--foxglove-port"):
                continue  # a good value of these
            cases.append((f"record {opt} {v!r}", ["record", "--sim", opt, v, "--out", o]))
    for v in ("nan,nan", "inf,0", "0.3", "a,b", "1e9,0", ",", "0.3,0.0,1"):
        cases.append((f"replay --place {v}", ["replay", str(model), "--dry-run", "--place", v,
                                              "--out", o]))
    for opt in ("--places", "--steps", "--seed", "--speed", "--trial"):
        for v in ("-1", "x", "99999999999999999999") if opt == "--seed" else \
                ("-1", "0", "x", "99999999999999999999"):
            cases.append((f"replay {opt} {v}", ["replay", str(model), "--dry-run", opt, v,
                                                "--out", o]))
    for opt in ("--history", "--hidden", "--epochs", "--rollout-epochs", "--val-fraction",
                "--seed", "--settle-steps"):
        for v in ("-1", "x", "99999999999999999999"):
            cases.append((f"train {opt} {v}", ["train", str(rec), "--out", str(d / "m.st"),
                                               opt, v]))
    conflicts = [
        ["replay", str(model), "--dry-run", "--held-out"],
        ["replay", str(model), "--dry-run", "--trial", "1", "--held-out", "--recording", str(rec)],
        ["replay", str(model), "--dry-run", "--sim"],
        ["replay", str(model), "--places", "3"],
        ["replay", str(model), "--dry-run", "--places", "3", "--place", "0.3,0"],
        ["replay", str(model), "--dry-run", "--open-loop"],
        ["replay", str(model), "--dry-run", "--controller", "magic"],
        ["record", "--sim", "--guidance", "sometimes"],
        ["record", "--sim", "--fault", "camera@soon"],
        ["record", "--sim", "--fault", "printer@1s"],
        ["record", "--sim", "--arm-port", "/dev/null", "--arm-protocol", "p2os", "--fault",
         "arm@1s"],
        ["record", "--sim", "--arm-protocol", "kuka", "--arm-port", "/dev/null"],
        ["train", str(rec), "--out", str(d / "m2.st"), "--arch", "deep"],
        ["train", str(rec), "--out", str(d / "m2.st"), "--teacher", "god"],
        ["bench", "centering", "--trials", "1"],
        ["bench", "centering", "--operator", "cat"],
        ["bench", "loop", "--resolution", "big"],
        ["sim-arm", "--protocol", "can"],
        ["record", "--bogus"],
        ["nonsense"],
    ]
    cases += [(" ".join(a[:4]), [*a, "--out", o] if a[0] in ("record", "replay") else a)
              for a in conflicts]
    root = os.geteuid() == 0  # root writes into a read-only folder: no test of it then
    paths = {
        "record into a missing folder": ["record", "--sim", "--out", str(d / "no/r.mcap")],
        "record into a read-only folder": ["record", "--sim", "--out", str(ro / "r.mcap")],
        "record over a file": ["record", "--sim", "--out", str(existing)],
        "record over a link": ["record", "--sim", "--out", str(link)],
        "record to a folder": ["record", "--sim", "--out", str(d)],
        "train into a missing folder": ["train", str(rec), "--out", str(d / "no/m.st")],
        "train into a read-only folder": ["train", str(rec), "--out", str(ro / "m.st")],
        "train over a file": ["train", str(rec), "--out", str(existing)],
        "train to a folder": ["train", str(rec), "--out", str(d)],
        "plot over a file": ["plot", str(rec), "-o", str(existing)],
        "plot through a link": ["plot", str(rec), "-o", str(link)],
        "plot into a read-only folder": ["plot", str(rec), "-o", str(ro / "p.png")],
        "recover over itself": ["recover", str(rec), "-o", str(rec)],
        "recover over a file": ["recover", str(rec), "-o", str(existing)],
        "recover through a link": ["recover", str(rec), "-o", str(link), "--force"],
        "replay --plot over a file": ["replay", str(model), "--dry-run", "--place", "0.34,0",
                                      "--steps", "5", "--plot", str(existing), "--out", o],
        "inspect a folder": ["inspect", str(d)],
        "inspect /dev/null": ["inspect", "/dev/null"],
        "inspect a missing file": ["inspect", str(d / "nope.mcap")],
        "replay a missing model": ["replay", str(d / "nope.st"), "--dry-run", "--out", o],
        "train nothing": ["train", str(d / "nope.mcap"), "--out", str(d / "m3.st")],
    }
    cases += [(name, args) for name, args in paths.items()
              if not (root and "read-only" in name)]
    return [(name, args, (2,)) for name, args in cases]


def model_inputs(d: Path, model: Path) -> list[tuple[str, list[str], tuple[int, ...]]]:
    with safe_open(str(model), framework="numpy") as f:
        header = json.loads(f.metadata()["hgtool"])
    tensors = load_file(str(model))
    edits: dict[str, Callable[[dict, dict], object]] = {}
    for key, values in {"nets": [0, -1, 3, 6, 10**9, "5", None, 4.5],
                        "history": [-1, 0, 7, 10**9, "3", None],
                        "arch": ["deep", None, 1],
                        "joint_names": [["a"], ["j1"] * 5, [], None, "j1", [1, 2, 3, 4, 5]],
                        "format_version": [1, 99, None, "3"],
                        "format": ["other", None],
                        "normalisation": [None, {}, [], "x"],
                        "hold": [None, {}, [], {"x_mean": [0, 0]}]}.items():
        for v in values:
            edits[f"header {key} = {json.dumps(v)}"] = lambda h, t, k=key, v=v: h.__setitem__(k, v)
    edits["header is a list"] = "list"
    for net in ("net1", "net3", "net5"):
        for field in ("x_std", "d_std", "x_mean"):
            for v in ([-0.0] if field != "x_mean" else [], [float("nan")], [1e400], "x"):
                def f(h, t, net=net, field=field, v=v):
                    n = h["normalisation"][net]
                    n[field] = v * len(n[field]) if isinstance(v, list) else v
                edits[f"{net}.{field} = {v}"] = f
    for name in ("net1.w1", "net2.b1", "net4.w2", "net5.ws", "hold.w1"):
        if name not in tensors:
            continue
        shape = tensors[name].shape
        edits[f"{name} missing"] = lambda h, t, n=name: t.pop(n)
        edits[f"{name} wrong shape"] = lambda h, t, n=name, s=shape: t.__setitem__(
            n, tensors[n].reshape(-1)[: max(1, tensors[n].size - 1)].copy())
        edits[f"{name} NaN"] = lambda h, t, n=name: t.__setitem__(n, t[n] * float("nan"))
        edits[f"{name} int"] = lambda h, t, n=name: t.__setitem__(n, t[n].astype("int32"))
    edits["extra tensor"] = lambda h, t: t.__setitem__("evil", tensors["net1.b1"])
    out = []
    for i, (name, edit) in enumerate(edits.items()):
        h, t = json.loads(json.dumps(header)), dict(tensors)
        if edit == "list":
            h = [h]
        else:
            edit(h, t)
        f = d / f"model-{i}.safetensors"
        save_file(t, str(f), metadata={"hgtool": json.dumps(h)})
        out.append((f"model {name}", ["replay", str(f), "--dry-run", "--place", "0.34,0.0",
                                      "--steps", "10", "--out", str(d / f"mr-{i}.mcap")], (2,)))
    for i, raw in enumerate([b"", b"x" * 100, b"\xff" * 8 + b"{}", struct.pack("<Q", 10**12)]):
        f = d / f"junk-{i}.safetensors"
        f.write_bytes(raw)
        out.append((f"model junk {i}", ["replay", str(f), "--dry-run", "--out",
                                        str(d / f"mj-{i}.mcap")], (2,)))
    return out


def recording_inputs(d: Path, rec: Path, model: Path) -> list[tuple[str, list[str], tuple[int, ...]]]:
    data = rec.read_bytes()
    chunks, pos = [], 8
    while pos + 9 <= len(data):
        op, length = struct.unpack_from("<BQ", data, pos)
        if op == 0x06:
            chunks.append((pos, length))
        if op == 0x0F:
            break
        pos += 9 + length
    variants: dict[str, bytes] = {}
    for k, (p, length) in enumerate(chunks[:3]):
        b = bytearray(data)
        for i in range(p + 80, p + 150):
            b[i] ^= 0x5A
        variants[f"chunk {k} flipped"] = bytes(b)
        b = bytearray(data)
        struct.pack_into("<Q", b, p + 9 + 16, 1 << 40)
        variants[f"chunk {k} claims 1 TB"] = bytes(b)
        b = bytearray(data)
        struct.pack_into("<Q", b, p + 1, length + 999)
        variants[f"chunk {k} length off"] = bytes(b)
        b = bytearray(data)
        struct.pack_into("<I", b, p + 9 + 24, 0xDEADBEEF)
        variants[f"chunk {k} CRC wrong"] = bytes(b)
    for frac in (0.0, 0.01, 0.3, 0.5, 0.9, 0.999):
        variants[f"cut at {frac:.0%}"] = data[: max(8, int(len(data) * frac))]
    variants["magic only"] = data[:8]
    variants["empty"] = b""
    variants["not MCAP"] = b"hello world" * 100
    variants["garbage after magic"] = data[:8] + bytes(range(256)) * 40
    variants["footer zeroed"] = data[:-30] + bytes(30)
    variants["summary flipped"] = data[:-2000] + bytes(x ^ 0xFF for x in data[-2000:-8]) + data[-8:]
    variants["two files glued"] = data + data
    variants["middle zeroed"] = data[: len(data) // 2] + bytes(4096) + data[len(data) // 2 + 4096:]
    variants["random bytes"] = data[:8] + os.urandom(100_000)
    rng = __import__("random").Random(7)
    for k in range(6):  # a few bytes flipped anywhere
        b = bytearray(data)
        for _ in range(4):
            at = rng.randrange(8, len(b))
            b[at] ^= 1 << rng.randrange(8)
        variants[f"bits flipped {k}"] = bytes(b)
    for frac in (0.1, 0.7):
        variants[f"cut at {frac:.0%} and flipped"] = bytes(
            x ^ (0x01 if i % 997 == 0 else 0) for i, x in enumerate(data[: int(len(data) * frac)]))
    out = []
    for i, (name, raw) in enumerate(variants.items()):
        f = d / f"rec-{i}.mcap"
        f.write_bytes(raw)
        commands = {
            "inspect": ["inspect", str(f)],
            "recover": ["recover", str(f), "-o", str(d / f"rr-{i}.mcap")],
            "plot": ["plot", str(f), "-o", str(d / f"rp-{i}.png")],
            "train": ["train", str(f), "--out", str(d / f"rm-{i}.st"), "--epochs", "10",
                      "--rollout-epochs", "0", "--teacher", "commands"],
            "replay": ["replay", str(model), "--dry-run", "--recording", str(f), "--trial", "1",
                       "--out", str(d / f"rx-{i}.mcap")],
        }
        for cmd, args in commands.items():
            out.append((f"recording {name} · {cmd}", args, (0, 2)))  # usable, or refused
    return out


def audit() -> tuple[dict[str, Counter[str]], list[str]]:
    """Every input run and classified: the table (group → outcome counts) and a line for
    each input not answered in one line."""
    from hgtool.rig import Rig
    from hgtool.session import RecordOptions, Session

    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        rec = d / "r.mcap"
        Session(Rig(), RecordOptions(out=rec, trials=4, seed=3, command="audit",
                                     view=False)).run()
        model = d / "m.safetensors"
        code, err = run(["train", str(rec), "--out", str(model), "--epochs", "20",
                         "--rollout-epochs", "0"], d)
        assert code == 0, err
        groups = {
            "rig TOML": rig_inputs(d),
            "CLI values and output paths": cli_inputs(d, model, rec),
            "model files": model_inputs(d, model),
            "recordings × 5 commands": recording_inputs(d, rec, model),
        }
        table: dict[str, Counter[str]] = {}
        bad: list[str] = []
        for group, inputs in groups.items():
            counts: Counter[str] = Counter()
            for name, args, expected in inputs:
                code, err = run(args, d)
                outcome = classify(code, err, expected)
                counts[outcome] += 1
                if outcome != "one line":
                    bad.append(f"{group}: {name}: {outcome} (exit {code}): "
                               f"{err.strip().splitlines()[-1] if err.strip() else ''}")
            table[group] = counts
        (d / "readonly").chmod(0o700)
    return table, bad


def main() -> None:
    table, bad = audit()
    kinds = ("one line", "box", "traceback", "hang", "wrong")
    if "--json" in sys.argv:
        print(json.dumps({"table": {g: dict(c) for g, c in table.items()}, "not_clean": bad}))
        return
    print("| inputs (runs) | " + " | ".join(kinds) + " |")
    print("|---|" + "---|" * len(kinds))
    for group, counts in table.items():
        total = sum(counts.values())
        print(f"| {group} ({total}) | " + " | ".join(str(counts[k]) for k in kinds) + " |")
    for line in bad:
        print(line)


if __name__ == "__main__":
    main()
