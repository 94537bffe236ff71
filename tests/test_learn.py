"""train: the dataset's layout, the hierarchy's wiring, the model file, determinism, learning."""

import json
import logging
import multiprocessing
import os
import pickle
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from conftest import one_line_exit_2, run_cli
from safetensors.numpy import save_file

from hgtool.bench.learning import ONE_SEQUENCE, one_sequence
from hgtool.errors import BadInput
from hgtool.learn import model as model_mod
from hgtool.learn.config import TrainConfig
from hgtool.learn.dataset import load_trials, settled
from hgtool.learn.evaluation import ee_path, final_errors
from hgtool.learn.levels import fit_policy
from hgtool.learn.model import fit_net
from hgtool.learn.norm import Norm
from hgtool.learn.patterns import level_samples
from hgtool.learn.policy import Net, Policy, load_policy, one_step_level, save_policy
from hgtool.learn.train import learn, split_trials, train_model
from hgtool.log.schemas import joint_states
from hgtool.log.writer import McapLog
from hgtool.rig import Rig
from hgtool.session import RecordOptions, Session
from hgtool.sim.teacher import PersonTeacher, simulated_person

T0 = 1_700_000_000 * 10**9
STEP = 33_333_333
NAMES = ("j1", "j2", "j3", "j4", "j5", "gripper")


def handmade(path: Path, **metadata: str) -> None:
    """Two trials by hand: angles θ_n(t) = 10·n + t (rad, for easy reading), object at (t, −t)."""
    log = McapLog(path, {"version": "test", **metadata}, blocking=True)
    items = []
    k = 0
    for trial, (steps, outcome) in enumerate([(4, "centered"), (3, "timeout")]):
        for t in range(steps + 1):
            t_ns = T0 + k * STEP
            if t == 0:
                items.append(("/trial", t_ns, {"trial": trial, "place": trial, "guidance": True,
                                               "event": "start", "elapsed_ms": 0.0}))
            seen = not (trial == 0 and t == 2)  # the object is lost for one frame
            items.append(("/vision/target", t_ns, {
                "detected": seen, "u": None, "v": None,
                "offset_u": float(t) if seen else None, "offset_v": -float(t) if seen else None,
                "width": 0, "height": 0, "area": 0, "depth_m": None, "clipped": False,
                "category": "near"}))
            items.append(("/arm/command", t_ns,
                          joint_states(t_ns, NAMES, [10.0 * n + t for n in range(1, 6)] + [0.5])))
            if t == steps:
                items.append(("/trial", t_ns, {"trial": trial, "place": trial, "guidance": True,
                                               "event": outcome, "elapsed_ms": 1.0}))
            k += 1
        k += 5  # frames between trials (homing) that belong to no trial
        items.append(("/arm/command", T0 + (k - 1) * STEP, joint_states(0, NAMES, [0.0] * 6)))
    log.put(items)
    log.close()


def test_settling_appends_stillness_to_centred_trials_only(tmp_path):
    path = tmp_path / "hand.mcap"
    handmade(path)
    (tr,), _ = load_trials([path])
    longer = settled(tr, 3)
    assert longer.steps == tr.steps + 3
    assert longer.theta[-4:].tolist() == [tr.theta[-1].tolist()] * 4
    assert longer.obj[-4:].tolist() == [tr.obj[-1].tolist()] * 4
    assert np.all(np.diff(longer.t_ns) > 0)
    both, _ = load_trials([path], include_failed=True)
    assert settled(both[1], 3) is both[1]  # a trial that timed out is left as it was


def test_the_arms_step_comes_from_the_metadata_and_bad_values_are_one_line(tmp_path):
    handmade(tmp_path / "old.mcap")
    assert load_trials([tmp_path / "old.mcap"])[0][0].joint_step is None  # before it was kept
    handmade(tmp_path / "ok.mcap", joint_step_rad="[0.015, 0.015, 0.015, 0.015, 0.015]")
    assert load_trials([tmp_path / "ok.mcap"])[0][0].joint_step.tolist() == [0.015] * 5
    for bad in ("[0.015, 0.015]", "tick", "[0.01, 0.01, 0.01, 0.01, -1]"):
        path = tmp_path / f"bad{len(bad)}.mcap"
        handmade(path, joint_step_rad=bad)
        with pytest.raises(BadInput, match=r"metadata hgtool.joint_step_rad: expected a list"):
            load_trials([path])


def test_dataset_layout_on_a_handmade_recording(tmp_path):
    path = tmp_path / "hand.mcap"
    handmade(path)
    trials, sources = load_trials([path])
    assert len(trials) == 1 and sources[0].trials == 1  # the timed-out trial is left out
    tr = trials[0]
    assert tr.steps == 4 and tr.outcome == "centered"
    assert tr.theta[:, 0].tolist() == [10, 11, 12, 13, 14]
    # the lost frame (t = 2) carries the last seen position forward
    assert tr.obj.tolist() == [[0, 0], [1, -1], [1, -1], [3, -3], [4, -4]]

    h = 2
    lvl1 = level_samples(trials, 1, h)
    # [P_O^C(t), θ_1(t), θ_1(t−1), θ_1(t−2)], history before step 0 repeats θ_1(0)
    assert lvl1.x.tolist() == [[0, 0, 10, 10, 10], [1, -1, 11, 10, 10], [1, -1, 12, 11, 10],
                               [3, -3, 13, 12, 11]]
    assert lvl1.y.ravel().tolist() == [11, 12, 13, 14]
    lvl3 = level_samples(trials, 3, h)
    # [P_O^C(t), θ_1(t+1), θ_2(t+1), θ_3(t), θ_3(t−1), θ_3(t−2)]
    assert lvl3.x[1].tolist() == [1, -1, 12, 22, 31, 30, 30]
    assert lvl3.y.ravel().tolist() == [31, 32, 33, 34]
    assert lvl3.current.ravel().tolist() == [30, 31, 32, 33]

    both, _ = load_trials([path], include_failed=True)
    assert [t.outcome for t in both] == ["centered", "timeout"]


def linear_net(w: list[float], bias: float = 0.0) -> Net:
    """A 'net' whose step is exactly w·x + bias: the direct path only."""
    n = len(w)
    return Net(w1=np.zeros((1, n)), b1=np.zeros(1), w2=np.zeros((1, 1)), b2=np.array([bias]),
               ws=np.array([w], dtype=float), norm=Norm(np.zeros(n), np.ones(n), np.zeros(1), np.ones(1)))


def test_each_level_is_fed_the_lower_levels_outputs():
    # level 1 steps by obj_u; level 2 steps by (θ_1(t+1) − 0); the others hold
    nets = [linear_net([1, 0, 0]), linear_net([0, 0, 1, 0]), linear_net([0, 0, 0, 0, 0]),
            linear_net([0, 0, 0, 0, 0, 0]), linear_net([0, 0, 0, 0, 0, 0, 0])]
    policy = Policy("hierarchical", 0, ("j1", "j2", "j3", "j4", "j5"), nets)
    state = policy.start([0.1, 0.2, 0.3, 0.4, 0.5])
    nxt = policy.step(state, [0.05, 0.0])
    assert nxt[0] == pytest.approx(0.15, abs=1e-6)  # 0.1 + 0.05
    assert nxt[1] == pytest.approx(0.2 + 0.15, abs=1e-6)  # fed level 1's output, not θ_1(t)
    assert nxt[2:] == pytest.approx([0.3, 0.4, 0.5])
    assert [h[0] for h in state] == pytest.approx(list(nxt))


@pytest.fixture(scope="module")
def sim_trials(tmp_path_factory):
    path = tmp_path_factory.mktemp("learn") / "sim.mcap"
    result = Session(Rig(), RecordOptions(out=path, trials=15, seed=4, command="test")).run()
    assert result.fault is None
    return path, load_trials([path])


SMALL = TrainConfig(epochs=80, rollout_epochs=25, hidden=16, seed=3)


def test_lower_levels_train_on_the_trained_levels_outputs(sim_trials, monkeypatch):
    _, (trials, _) = sim_trials
    seen = []
    real = model_mod.fit_net

    def spy(x_tr, *a, **k):
        seen.append(x_tr.copy())
        return real(x_tr, *a, **k)

    monkeypatch.setattr("hgtool.learn.model.fit_net", spy)
    train, val = split_trials(trials, 0.2, 0)
    cfg = TrainConfig(epochs=20, rollout_epochs=5, hidden=8, teacher_forcing=False)
    policy, _ = fit_policy(train, val, cfg)
    recorded = np.concatenate([t.theta[1:, 0] for t in train])
    level2_lower = seen[1][:, 2]  # level 2: [obj (2), θ_1(t+1), ...]
    # exactly the trained level 1's outputs on each step's inputs, not the recording
    level1 = np.concatenate([one_step_level(policy.nets[0], t, np.zeros((t.steps, 0)), 1, 3)[:, 0]
                             for t in train])
    assert np.allclose(level2_lower, level1, atol=1e-12)
    assert not np.allclose(level2_lower, recorded, rtol=0, atol=1e-7)
    seen.clear()
    fit_policy(train, val, TrainConfig(epochs=20, rollout_epochs=5, hidden=8, teacher_forcing=True))
    assert np.array_equal(seen[1][:, 2], recorded)


def test_the_direct_path_holds_an_exact_linear_coupling():
    # θ_5's step when the camera must keep looking down: −90° − θ_2(t+1) − θ_3(t+1) − θ_5(t)
    rng = np.random.default_rng(0)
    x = rng.normal(size=(400, 4)) * [0.3, 0.2, 0.5, 0.4]
    d = -np.pi / 2 - x[:, :1] - x[:, 1:2] - x[:, 2:3] + 1e-3 * np.tanh(x[:, 3:4])
    fit = fit_net(x[:300], d[:300], x[300:], d[300:], hidden=8, epochs=3, seed=0)
    net = Net(**model_mod.net_weights(fit.net), norm=fit.norm)
    # the coupling's terms span ~1 rad; what is left is the 1e-3 nonlinear part, or less
    assert np.abs(net(x[300:]) - d[300:]).max() < 1e-3


def test_the_learned_arm_keeps_the_camera_looking_down(sim_trials):
    # joints 2, 3 and 5 share the camera's pitch; the teleoperation keeps it at −90°
    _, (trials, _) = sim_trials
    pitch = np.degrees(np.vstack([t.theta for t in trials])[:, [1, 2, 4]].sum(1))
    assert np.allclose(pitch, -90.0, atol=1e-6)
    policy = learn(*split_trials(trials, SMALL.val_fraction, SMALL.seed), SMALL).policy
    for tr in trials[:5]:
        learned = policy.rollout(tr.obj, tr.theta[0], tr.steps)
        assert np.abs(np.degrees(learned[:, [1, 2, 4]].sum(1)) + 90.0).max() < 0.05


def test_short_training_learns_the_task(sim_trials, tmp_path):
    path, _ = sim_trials
    # the shipped nets' size: with 16 units on 15 trials one held-out replay of three runs
    # off in about one of six training seeds (measured with both ways of labelling the
    # moved copies), which says more of a net that small than of the learning
    cfg = replace(SMALL, hidden=TrainConfig().hidden)
    report = train_model([path], cfg, tmp_path / "m.safetensors", ask=simulated_person)
    errs = report.to_json()
    # one-step errors of a fraction of a degree
    assert all(e["val"] < 0.3 for e in errs["joint_error_deg"].values())
    # the learned sequence ends far closer than not moving at all would
    trials, _ = load_trials([path])
    _, val = split_trials(trials, SMALL.val_fraction, SMALL.seed)
    still = [e.final_mm for e in final_errors(hold_still(), val)]
    assert errs["final_error_mm"]["median"] < 0.35 * float(np.median(still))


def test_repeats_are_the_other_trials_from_the_same_start(sim_trials):
    from dataclasses import replace

    from hgtool.learn.evaluation import repeat_errors

    _, (trials, _) = sim_trials
    first = trials[0]
    same = [t for t in trials if t.place == first.place and t.index != first.index]
    (rep,) = repeat_errors([first], trials)
    assert len(same) >= 2 and rep.trial == first.index and rep.final_mm > 0
    # a trial repeated exactly (a copy under another number) ends 0 mm away
    twin = replace(first, index=999)
    (exact,) = repeat_errors([first], [first, twin])
    assert exact.final_mm == 0.0
    assert repeat_errors([first], [first]) == []  # nothing to compare with
    # against the mean end of the others, exactly that distance
    (mean,) = repeat_errors([first], trials, mean_end=True)
    ends = np.array([ee_path(t)[-1] for t in same])
    assert mean.final_mm == pytest.approx(
        1000 * np.linalg.norm(ends.mean(axis=0) - ee_path(first)[-1]))
    (mean_exact,) = repeat_errors([first], [first, twin], mean_end=True)
    assert mean_exact.final_mm == 0.0


def test_the_servo_step_is_one_tick_at_the_trials_end(sim_trials):
    from dataclasses import replace

    from hgtool.arm_model import end_effector
    from hgtool.learn.evaluation import servo_steps

    _, (trials, _) = sim_trials
    first = trials[0]
    tick = np.radians(90 / 105)  # the simulated arm's default ticks per 90°
    # as the simulated arm told the recording: one tick a joint
    assert first.joint_step == pytest.approx([tick] * 5)
    (step,) = servo_steps([first])
    q, end = first.theta[-1], ee_path(first)[-1]
    moves = [1000 * np.linalg.norm(end_effector(q + np.eye(5)[j] * s)[:3, 3] - end)
             for j, s in enumerate(first.joint_step)]
    assert step.final_mm == pytest.approx(max(moves)) and step.final_mm > 3  # mm, base or shoulder
    assert step.final_pct == pytest.approx(100 * step.final_mm / step.path_mm)
    # rounded: the end the arm stands at for the commanded one, a whole tick on every joint
    (rounded,) = servo_steps([first], rounded=True)
    stand = np.round(q / tick) * tick
    assert rounded.final_mm == pytest.approx(1000 * np.linalg.norm(end_effector(stand)[:3, 3] - end))
    assert 0 < rounded.final_mm < step.final_mm  # under half a step a joint: under one step
    exact = replace(first, theta=np.vstack([first.theta[:-1], stand]))  # an end on the grid
    assert servo_steps([exact], rounded=True)[0].final_mm == pytest.approx(0.0, abs=1e-9)
    # no step recorded, no figure
    assert servo_steps([replace(first, joint_step=None)]) == []


def test_the_papers_test_learns_one_sequence_and_replays_it(sim_trials):
    _, (trials, _) = sim_trials
    res = one_sequence(trials, SMALL, 1)
    (still,) = final_errors(hold_still(), trials[:1])  # the one picked: the first
    assert res.name == ONE_SEQUENCE and len(res.final_pct) == 1
    assert res.final_pct[0] < 0.25 * still.final_pct


def hold_still() -> Policy:
    return Policy("hierarchical", 0, ("j1", "j2", "j3", "j4", "j5"),
                  [linear_net([0.0] * (3 + n)) for n in range(5)])


def test_model_file_round_trip(sim_trials, tmp_path):
    path, (trials, _) = sim_trials
    out = tmp_path / "m.safetensors"
    train_model([path], SMALL, out, ask=simulated_person)
    policy = load_policy(out)
    header = policy.header
    assert header["arch"] == "hierarchical" and header["history"] == 3
    assert header["joint_names"] == ["j1", "j2", "j3", "j4", "j5"]
    assert header["recordings"][0]["trials"] == 15 and len(header["recordings"][0]["sha256"]) == 64
    assert header["camera"]["width"] == 320 and header["camera"]["f_px"] == pytest.approx(392.52, abs=0.01)
    assert header["hgtool_version"]
    # the saved model is the model: same outputs after the round trip
    assert header["teacher"] == "person"  # a simulated recording: the person was asked
    pol2 = learn(*split_trials(trials, SMALL.val_fraction, SMALL.seed), SMALL,
                 teacher=PersonTeacher(Rig())).policy
    assert np.allclose(policy.one_step(trials[0]), pol2.one_step(trials[0]), atol=1e-6)
    save_policy(tmp_path / "again.safetensors", policy)
    again = load_policy(tmp_path / "again.safetensors")
    assert np.array_equal(again.rollout(trials[0].obj, trials[0].theta[0], trials[0].steps),
                          policy.rollout(trials[0].obj, trials[0].theta[0], trials[0].steps))


def test_same_seed_same_weights(sim_trials, tmp_path):
    path, _ = sim_trials
    train_model([path], SMALL, tmp_path / "a.safetensors", ask=simulated_person)
    train_model([path], SMALL, tmp_path / "b.safetensors", ask=simulated_person)
    assert (tmp_path / "a.safetensors").read_bytes() == (tmp_path / "b.safetensors").read_bytes()


def test_the_same_model_from_worker_processes_as_from_this_one(sim_trials, tmp_path):
    """With the person as teacher the levels, the hold net and the held-out runs are jobs
    for workers (learn.workers): spawned or not, the file must be the same, byte for byte."""
    from dataclasses import replace

    path, _ = sim_trials
    cfg = replace(SMALL, epochs=40)
    here = train_model([path], replace(cfg, workers=0), tmp_path / "here.safetensors",
                       ask=simulated_person)
    there = train_model([path], replace(cfg, workers=2), tmp_path / "there.safetensors",
                        ask=simulated_person)
    assert here.teacher == "person" and here.final_mode == "closed loop"
    assert [e.final_mm for e in there.final] == [e.final_mm for e in here.final]
    assert (tmp_path / "here.safetensors").read_bytes() == \
        (tmp_path / "there.safetensors").read_bytes()


def test_nothing_held_out_is_no_closed_loop_run():
    from types import SimpleNamespace

    from hgtool.learn.train import Taught

    asked = []
    teacher = SimpleNamespace(closed_loop_errors=lambda *a: asked.append(a) or [])
    taught = Taught(SimpleNamespace(task="center"), [], teacher, 0.0)  # type: ignore[arg-type]
    assert taught.held_out([], SMALL) == ([], "closed loop") and asked == []


def test_flat_baseline_trains_through_the_same_pipeline(sim_trials, tmp_path):
    path, _ = sim_trials
    cfg = TrainConfig(arch="flat", epochs=60, rollout_epochs=10, hidden=16)
    report = train_model([path], cfg, tmp_path / "flat.safetensors", ask=simulated_person)
    assert load_policy(tmp_path / "flat.safetensors").arch == "flat"
    assert report.to_json()["final_error_mm"]["median"] is not None


class TestRefusals:
    def test_pickle_is_never_loaded(self, tmp_path):
        evil = tmp_path / "model.safetensors"
        evil.write_bytes(pickle.dumps({"weights": [1, 2, 3]}))
        with pytest.raises(BadInput, match="not an hgtool model"):
            load_policy(evil)

    def test_foreign_safetensors(self, tmp_path):
        foreign = tmp_path / "foreign.safetensors"
        save_file({"w": np.zeros(3, np.float32)}, str(foreign), metadata={"other": "x"})
        with pytest.raises(BadInput, match="without hgtool's header"):
            load_policy(foreign)

    def test_incompatible_version(self, tmp_path):
        old = tmp_path / "old.safetensors"
        header = {"format": "hgtool.model", "format_version": 99, "hgtool_version": "9.0"}
        save_file({"w": np.zeros(3, np.float32)}, str(old), metadata={"hgtool": json.dumps(header)})
        with pytest.raises(BadInput, match=r"format version 99 from hgtool 9\.0"):
            load_policy(old)

    def test_cli_says_so_in_one_line(self, tmp_path, capsys):
        evil = tmp_path / "m.safetensors"
        evil.write_bytes(b"\x80\x04not a model")
        err = one_line_exit_2(["bench", "inference", str(evil)], capsys)
        assert "not an hgtool model" in err

    def test_recordings_that_are_not(self, tmp_path, capsys):
        junk = tmp_path / "junk.mcap"
        junk.write_text("hello")
        err = one_line_exit_2(["train", str(junk), "--out", str(tmp_path / "m.safetensors")], capsys)
        assert "not an MCAP file" in err
        err = one_line_exit_2(["train", str(tmp_path / "none"), "--out", str(tmp_path / "m")], capsys)
        assert "no such file or folder" in err


def test_truncated_recording_is_read_up_to_its_last_chunk(sim_trials, tmp_path, caplog):
    path, (trials, _) = sim_trials
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.7)])
    with caplog.at_level(logging.WARNING):
        got, sources = load_trials([cut])
    assert not sources[0].complete
    assert 0 < len(got) < len(trials)
    assert "was cut short" in caplog.text
    assert got[0].theta.tolist() == trials[0].theta.tolist()


def test_cli_train_json(sim_trials, tmp_path, capsys):
    path, _ = sim_trials
    out = tmp_path / "m.safetensors"
    code, stdout, err = run_cli(["train", str(path), "--out", str(out), "--epochs", "40",
                                 "--rollout-epochs", "5", "--hidden", "8", "--json"], capsys)
    assert code == 0, err
    data = json.loads(stdout)
    assert set(data) == {"model", "arch", "history", "trials", "joint_error_deg", "final_error_mm",
                         "final_error_pct", "repeat_error_pct", "repeat_mean_error_pct",
                         "servo_step_mm", "servo_step_pct", "servo_rounding_pct", "train_seconds",
                         "final_error_mode", "teacher", "dagger"}
    assert (data["teacher"], data["final_error_mode"]) == ("person", "closed loop")
    # no rounds for a centring policy: nothing to choose among
    assert data["dagger"] == {"success_at_training_places": [], "chosen": None}
    assert data["trials"] == {"train": 12, "val": 3}
    assert "% of the path travelled" in err and "another demonstration" in err
    assert "the mean end of those" in err and "one servo step at the end" in err
    assert "rounded to the servo step" in err
    assert data["servo_step_pct"]["median"] > 0
    err = one_line_exit_2(["train", str(path), "--out", str(out)], capsys)
    assert "already exists" in err


def test_a_recording_that_is_not_there_is_one_line_and_nothing_else(tmp_path, capsys):
    """The error comes before any level trains: no progress display, not even its blank line."""
    missing = tmp_path / "none.mcap"
    err = one_line_exit_2(["train", str(missing), "--out", str(tmp_path / "m.safetensors")],
                          capsys)
    assert err == f"hgtool: error: {missing}: no such file or folder"


def test_recordings_of_two_arms_or_two_tasks_are_one_line_before_any_training(sim_trials,
                                                                                tmp_path, capsys):
    """Every arm's joints are named j1..j5 and gripper: a Pioneer Arm's and an SO-101's
    angles must not be learnt as one arm's (nor a pick beside a centring)."""
    from hgtool.rig import load_rig
    from hgtool.rig_file import RIGS

    pioneer = sim_trials[0]
    so101 = load_rig(RIGS / "so101.toml")
    other, pick = tmp_path / "so101.mcap", tmp_path / "pick.mcap"
    Session(so101, RecordOptions(out=other, trials=2, seed=1, command="test")).run()
    Session(so101, RecordOptions(out=pick, trials=1, seed=1, command="test", task="grasp")).run()
    out = str(tmp_path / "m.safetensors")
    err = one_line_exit_2(["train", str(pioneer), str(other), "--out", out], capsys)
    assert f"{other}: recorded on another arm than {pioneer}" in err
    err = one_line_exit_2(["train", str(other), str(pick), "--out", out], capsys)
    assert "two tasks (center and grasp)" in err
    assert not (tmp_path / "m.safetensors").exists()


@pytest.mark.parametrize(("option", "value", "says"), [
    ("--workers", "abc", "--workers: expected auto or a count from 0 to 8, got 'abc'"),
    ("--workers", "9", "--workers: expected auto or a count from 0 to 8"),
    ("--max-samples", "-3", "--max-samples: expected auto or a count of 0 or more"),
])
def test_bad_worker_and_sample_counts_are_one_line(sim_trials, tmp_path, capsys, option, value,
                                                   says):
    path, _ = sim_trials
    err = one_line_exit_2(["train", str(path), "--out", str(tmp_path / "m.safetensors"),
                           option, value], capsys)
    assert says in err
    assert not (tmp_path / "m.safetensors").exists()


def test_bench_learning_runs(sim_trials, capsys):
    path, _ = sim_trials
    code, stdout, err = run_cli(["bench", "learning", str(path), "--folds", "2", "--epochs", "20",
                                 "--rollout-epochs", "3", "--hidden", "8", "--sequences", "2",
                                 "--places", "2", "--json"], capsys)
    assert code == 0, err
    data = json.loads(stdout)
    assert [v["name"] for v in data["variants"]] == [
        "hierarchical", "hierarchical, no history", "flat", "hierarchical, commands",
        "paper-faithful", ONE_SEQUENCE]
    assert [v["trials"] for v in data["variants"]] == [15, 15, 15, 15, 15, 2]
    modes = [v["final_error_mode"] for v in data["variants"]]
    assert modes == ["closed loop"] * 3 + ["open loop"] * 3  # the person's answers drive; commands roll out
    assert "the paper's test" in err
    assert data["paper_final_error_pct"] == 4.4
    # each variant's first model, the visual servo and the person at the same new places
    assert data["new_places"] == 2
    for v in data["variants"][:5]:
        assert set(v["places"]) == {"success_rate", "reached_rate", "time_to_center_ms"}
    assert set(data["baseline"]) == set(data["operator"]) == {"success_rate", "reached_rate",
                                                              "time_to_center_ms"}
    assert "the visual servo" in err
    # beside them, what the person and the arm allow, over every trial
    refs = {r["name"]: r for r in data["references"]}
    assert list(refs) == ["the person's repeats", "their mean end", "rounded to the servo step"]
    assert all(r["trials"] == 15 and r["final_error_pct"]["median"] > 0 for r in refs.values())
    assert "rounded to the servo step" in err


def test_bench_learning_measures_what_guidance_teaches(capsys):
    code, stdout, err = run_cli(["bench", "learning", "--guidance-effect", "--sim", "6",
                                 "--sim-places", "3", "--places", "2", "--epochs", "20",
                                 "--rollout-epochs", "3", "--hidden", "8", "--json"], capsys)
    assert code == 0, err
    data = json.loads(stdout)
    assert [(r["demonstrations"], r["teacher"]) for r in data["rows"]] == [
        ("guided", "person"), ("guided", "commands"), ("unguided", "person"), ("unguided", "commands")]
    for r in data["rows"]:
        assert {"success_rate", "reached_rate", "time_to_center_ms", "final_error_pct"} <= set(r)
    assert set(data["baseline"]) == {"success_rate", "reached_rate", "time_to_center_ms"}
    err = one_line_exit_2(["bench", "learning", "--guidance-effect"], capsys)
    assert "--sim N" in err


@pytest.mark.skipif("forkserver" not in multiprocessing.get_all_start_methods(),
                    reason="a fork server")
def test_a_ctrl_c_while_the_fork_server_imports_ends_quietly():
    """A terminal's Ctrl-C goes to the whole foreground group, the fork server too, which
    imports torch for seconds before it ignores SIGINT itself: it must not die there with a
    traceback. The owner gets its KeyboardInterrupt as before."""
    script = ("from hgtool.learn.workers import Workers\n"
              "import multiprocessing.forkserver as fs, os, signal, time\n"
              # Python's own handler, whatever this test inherited (nohup ignores SIGINT)
              "signal.signal(signal.SIGINT, signal.default_int_handler)\n"
              "try:\n"
              "    with Workers(1):\n"
              "        print('started', flush=True)\n"
              "        time.sleep(30)\n"
              "except KeyboardInterrupt:\n"
              "    time.sleep(1.0)  # time for a server that took it to die of it\n"
              "    server = fs._forkserver._forkserver_pid\n"
              "    print('interrupted', os.waitpid(server, os.WNOHANG) == (0, 0), flush=True)\n")
    with subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE,
                          stderr=subprocess.PIPE, text=True, start_new_session=True) as owner:
        assert owner.stdout is not None and owner.stdout.readline() == "started\n"
        time.sleep(1.0)  # the server is importing torch (2.5 s and more here)
        os.killpg(owner.pid, signal.SIGINT)
        out, err = owner.communicate(timeout=60)
    assert out == "interrupted True\n" and owner.returncode == 0  # the server lives on
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err


@pytest.mark.skipif(not os.path.isdir("/proc")
                    or "forkserver" not in multiprocessing.get_all_start_methods(),
                    reason="a fork server, seen through /proc")
def test_the_fork_server_ends_with_the_process_that_started_it():
    """Left to itself the fork server outlives its owner by the 0.8 s it takes to finalize
    torch, holding the owner's stdout open: a pipe's reader waited for it."""
    script = ("from hgtool.learn.workers import Workers\n"
              "import multiprocessing.forkserver as fs, os\n"
              "with Workers(1) as w:\n"
              "    assert w.submit(os.getpid).result() != os.getpid()\n"
              "print(fs._forkserver._forkserver_pid, flush=True)\n")
    # the owner's end, not its pipe's: that closes only when the server has let go of it
    with subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE,
                          text=True) as owner:
        assert owner.stdout is not None
        pid = int(owner.stdout.readline())
        assert owner.wait(timeout=120) == 0
        gone_by = time.monotonic() + 0.4  # well before it would have ended by itself

        def alive() -> bool:
            try:
                with open(f"/proc/{pid}/stat") as f:
                    return f.read().rsplit(")", 1)[1].split()[0] != "Z"
            except FileNotFoundError:
                return False

        while alive() and time.monotonic() < gone_by:
            time.sleep(0.01)
        assert not alive()


def test_training_with_no_held_out_trial_says_so(sim_trials, caplog):
    """--val-fraction 0 (or one trial) leaves the report's held-out columns blank: a
    warning says why, and what to do."""
    path, _ = sim_trials
    with caplog.at_level(logging.WARNING, logger="hgtool.learn.train"):
        report = train_model([path], replace(SMALL, val_fraction=0.0, epochs=10,
                                             rollout_epochs=2, workers=1), None)
    assert report.trials_val == 0
    (warning,) = [r.getMessage() for r in caplog.records if "held-out" in r.getMessage()]
    assert warning.startswith("no held-out trial (--val-fraction 0): nothing measures")
