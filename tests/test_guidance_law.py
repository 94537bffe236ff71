"""A guidance law of one's own (hgtool.guidance.law): wired in place of the divided force,
held to the loop's rules, named in the recording, refused in one line when it is broken."""

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
from conftest import one_line_exit_2, run_cli

import hgtool
from hgtool.guidance.divided_force import DividedForceGuidance, GuidanceForce
from hgtool.guidance.law import CheckedLaw, LawFile
from hgtool.learn.dataset import load_trials
from hgtool.log.reader import read_recording
from hgtool.rig import Rig
from hgtool.session import RecordOptions, Session

SPRING = Path(__file__).parent.parent / "examples" / "spring_guidance.py"


class Silent:
    """A law that never pushes."""

    def __init__(self, rig: Rig) -> None:
        pass

    def reset(self, rest=(0.0, 0.0)) -> None:
        pass

    def step(self, target, joy, dt, enabled=True) -> GuidanceForce:
        return GuidanceForce(enabled, 0.0, 0.0, "none")


class Stubborn(Silent):
    """A law that pushes right whatever it is told, ``enabled`` or not."""

    def step(self, target, joy, dt, enabled=True) -> GuidanceForce:
        return GuidanceForce(enabled, 0.5, 0.0, "far")


def times(tmp_path: Path, name: str, **options) -> list[float]:
    opts = RecordOptions(out=tmp_path / f"{name}.mcap", trials=4, seed=3, command="test",
                         view=False, **options)
    result = Session(Rig(), opts).run()
    assert result.fault is None
    return [t.time_ms for t in result.trials]


def test_the_rigs_own_law_given_as_a_law_changes_nothing_and_silence_is_unguided(tmp_path):
    divided = times(tmp_path, "divided")
    assert times(tmp_path, "again", guidance_law=DividedForceGuidance.for_rig) == divided
    unguided = times(tmp_path, "off", guidance="off")
    assert unguided != divided  # the force helps this simulated person
    assert times(tmp_path, "silent", guidance_law=Silent) == unguided


class Numpy(Silent):
    """A law whose forces are numpy scalars, as maths in numpy gives them."""

    def step(self, target, joy, dt, enabled=True) -> GuidanceForce:
        return GuidanceForce(enabled, np.float32(0.25), np.int64(0), "far")


def test_a_numpy_number_is_a_number(tmp_path):
    times(tmp_path, "numpy", guidance_law=Numpy)
    forces = [m.data for m in read_recording(tmp_path / "numpy.mcap").topic("/guidance/force")]
    assert any(f["fx"] == 0.25 and f["fy"] == 0.0 for f in forces)


def test_off_means_off_whatever_the_law_says(tmp_path):
    times(tmp_path, "stubborn", guidance="alternate", guidance_law=Stubborn)
    rec = read_recording(tmp_path / "stubborn.mcap")
    forces = [m.data for m in rec.topic("/guidance/force")]
    assert {(f["fx"], f["fy"]) for f in forces if not f["enabled"]} == {(0.0, 0.0)}
    assert any(f["fx"] == 0.5 for f in forces if f["enabled"])
    assert rec.metadata["hgtool"]["guidance_law"] == f"{Stubborn.__module__}.Stubborn"


def test_the_spring_example_records_and_runs_a_study(tmp_path, capsys):
    law = f"{SPRING}:SpringGuidance"
    code, out, err = run_cli(["record", "--sim", "--trials", "3", "--guidance-law", law,
                              "--out", str(tmp_path / "s.mcap"), "--json"], capsys)
    assert code == 0, err
    assert all(t["centered"] for t in json.loads(out)["trials"])
    rec = read_recording(tmp_path / "s.mcap")
    digest = hashlib.sha256(SPRING.read_bytes()).hexdigest()
    assert rec.metadata["hgtool"]["guidance_law"] == f"{SPRING}:SpringGuidance (sha256 {digest})"
    pushes = [abs(m.data["fx"]) for m in rec.topic("/guidance/force") if m.data["fx"]]
    assert pushes and max(pushes) <= Rig().guidance.max_force
    code, out, err = run_cli(["inspect", str(tmp_path / "s.mcap"), "--json"], capsys)
    assert json.loads(out)["guidance_law"].startswith(f"{SPRING}:SpringGuidance (sha256 ")
    assert "guided by" in err
    # two simulated people side by side: the law crosses to their processes as its name
    code, out, err = run_cli(["bench", "centering", "--operator", "sim", "--people", "2",
                              "--trials", "2", "--places", "1", "--guidance-law", law,
                              "--out", str(tmp_path / "study"), "--json"], capsys)
    assert code == 0, err
    study = json.loads(out)
    assert study["trials"] == 8 and study["timeouts"] == {"guided": 0, "unguided": 0}
    meta = read_recording(tmp_path / "study" / "guided-2.mcap").metadata["hgtool"]
    assert meta["guidance_law"].startswith(f"{SPRING}:SpringGuidance")


def test_the_recording_names_the_code_that_ran_not_the_file_as_it_is_later(tmp_path):
    path = tmp_path / "spring.py"
    source = SPRING.read_bytes()
    path.write_bytes(source)
    law = LawFile.parse(f"{path}:SpringGuidance")  # loaded here, once a process
    path.write_text("# rewritten after the law was loaded\n")
    hgtool.record(None, tmp_path / "s.mcap", trials=1, view=False, guidance_law=law)
    meta = read_recording(tmp_path / "s.mcap").metadata["hgtool"]
    assert meta["guidance_law"].endswith(f"(sha256 {hashlib.sha256(source).hexdigest()})")


def test_a_script_passes_a_law_to_the_api(tmp_path):
    result = hgtool.record(None, tmp_path / "api.mcap", trials=2, seed=1, view=False,
                           guidance_law=LawFile.parse(f"{SPRING}:SpringGuidance"))
    assert result.fault is None and all(t.centered for t in result.trials)
    # its trials say so to the teacher, which then cannot run the law along its copies
    trials, _ = load_trials([tmp_path / "api.mcap"])
    assert trials and all(t.guidance_law and "SpringGuidance" in t.guidance_law for t in trials)


def write(tmp_path: Path, text: str) -> str:
    path = tmp_path / "law.py"
    path.write_text(text)
    return str(path)


@pytest.mark.parametrize(("source", "spec", "says"), [
    (None, "no-colon", "expected FILE.py:NAME"),
    (None, "missing.py:Law", "no such file"),
    ("def broken(:\n", "Law", "cannot be loaded: SyntaxError"),
    ("raise RuntimeError('no')\n", "Law", "cannot be loaded: RuntimeError: no (law.py:1)"),
    ("import sys\nsys.exit(3)\n", "Law", "cannot be loaded: SystemExit: 3 (law.py:2)"),
    ("x = 1\n", "Law", "has no Law"),
    ("Law = 3\n", "Law", "Law is not a class or function"),
    ("def Law(rig):\n    return 1 / 0\n", "Law", "making it for the rig failed: ZeroDivisionError"),
    ("def Law(rig):\n    return object()\n", "Law", "what it made has no reset()"),
])
def test_a_broken_law_is_one_line_before_anything_runs(tmp_path, capsys, source, spec, says):
    if source is not None:
        spec = f"{write(tmp_path, source)}:{spec}"
    out = tmp_path / "r.mcap"
    line = one_line_exit_2(["record", "--sim", "--trials", "1", "--guidance-law", spec,
                            "--out", str(out)], capsys)
    assert says in line and not out.exists()


def test_with_variants_each_law_is_a_row_and_without_the_study_takes_one(tmp_path, capsys):
    from hgtool.bench.variants import run_variants, variants

    spring = LawFile.parse(f"{SPRING}:SpringGuidance")
    rig = Rig()
    chosen = [v for v in variants(rig, [spring, Silent]) if v.law is not None]
    assert [v.name for v in chosen] == ["law spring_guidance.py:SpringGuidance",
                                        f"law {Silent.__module__}.Silent"]
    unguided = times(tmp_path, "off", guidance="off")
    rows = run_variants(rig, sum(unguided) / len(unguided), people=1, seed=3, trials=4,
                        places=None, command="test", chosen=chosen)
    assert rows[0].mean_ms < rows[1].mean_ms  # the spring helps; silence is no force at all
    assert rows[1].mean_ms == pytest.approx(sum(unguided) / len(unguided))
    line = one_line_exit_2(["bench", "centering", "--guidance-law", f"{SPRING}:SpringGuidance",
                            "--guidance-law", f"{SPRING}:SpringGuidance",
                            "--out", str(tmp_path / "v")], capsys)
    assert "takes one law" in line and not (tmp_path / "v").exists()


@pytest.mark.parametrize(("step", "says"), [
    ("return GuidanceForce(enabled, 2.0, 0.0, 'far')", "a force of (2.0, 0.0)"),
    ("return GuidanceForce(enabled, float('nan'), 0.0, 'far')", "a force of (nan, 0.0)"),
    ("return GuidanceForce(enabled, 0.1, 0.0, 'close')", "category 'close'"),
    ("return GuidanceForce(enabled, 'left', 0.0, 'far')", "a force of ('left', 0.0)"),
    ("return (0.1, 0.0)", "gave a tuple, not a GuidanceForce"),
    ("return {}[target]", "step failed: KeyError"),
])
def test_a_law_that_breaks_the_rules_mid_run_ends_the_session_safely(tmp_path, capsys, step,
                                                                     says):
    spec = write(tmp_path, "from hgtool import GuidanceForce\n\n\nclass Law:\n"
                 "    def __init__(self, rig):\n        self.calls = 0\n\n"
                 "    def reset(self, rest=(0.0, 0.0)):\n        pass\n\n"
                 "    def step(self, target, joy, dt, enabled=True):\n"
                 "        self.calls += 1\n        if self.calls < 40:\n"
                 "            return GuidanceForce(enabled, 0.0, 0.0, 'none')\n"
                 f"        {step}\n")
    out = tmp_path / "r.mcap"
    code, _, err = run_cli(["record", "--sim", "--trials", "2", "--guidance-law",
                            f"{spec}:Law", "--out", str(out)], capsys)
    assert code == 1 and "Traceback" not in err
    assert f"guidance law {spec}:Law" in err and says in err
    rec = read_recording(out)
    assert rec.complete
    last = rec.topic("/guidance/force")[-1].data
    assert (last["fx"], last["fy"]) == (0.0, 0.0)
    assert rec.topic("/trial")[-1].data["event"] == "abort"


def test_a_checked_law_refuses_what_has_no_step():
    with pytest.raises(hgtool.BadInput, match="has no step"):
        CheckedLaw(type("Half", (), {"reset": lambda self, rest=(0, 0): None})(), "half")
