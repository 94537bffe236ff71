"""Learning the pick (--task grasp): the teacher that reads the routine off the state, the
model that drives the jaws, its file, and its replay beside the person and the baseline."""

import json
import math
from pathlib import Path

import numpy as np
import pytest
from conftest import one_line_exit_2, run_cli

from hgtool.learn.config import TrainConfig
from hgtool.learn.dataset import GRASP_JOINTS, GRASP_VIEW, load_trials, recorded_rig
from hgtool.learn.jaws import closing, jaws_of
from hgtool.learn.patterns import PICK_EXTRAS
from hgtool.learn.policy import Jaws, Policy, load_policy
from hgtool.learn.train import train_model
from hgtool.rig import load_rig
from hgtool.rig_file import RIGS
from hgtool.sim.grasp_teacher import GraspTeacher
from hgtool.sim.teacher import simulated_person

SO101 = RIGS / "so101.toml"


@pytest.fixture(scope="module")
def grasps(tmp_path_factory) -> Path:
    from hgtool.session import RecordOptions, Session

    out = tmp_path_factory.mktemp("grasps") / "g.mcap"
    result = Session(load_rig(SO101), RecordOptions(out=out, trials=6, places=3, seed=3,
                                                    task="grasp")).run()
    assert result.fault is None and all(t.lifted for t in result.trials)
    return out


@pytest.fixture(scope="module")
def model(grasps, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("model") / "m.safetensors"
    train_model([grasps], TrainConfig(dagger_rounds=0, epochs=100), out, ask=simulated_person)
    return out


def test_grasp_trials_carry_the_jaws_the_view_and_the_truth(grasps):
    trials, _ = load_trials([grasps])
    assert len(trials) == 6 and all(t.task == "grasp" and t.outcome == "lifted" for t in trials)
    t = trials[0]
    assert t.theta.shape[1] == 6 and t.obj.shape[1] == len(GRASP_VIEW)
    assert t.truth is not None and t.truth.shape == (len(t.t_ns), 4)
    assert not np.isnan(t.obj).any()  # carried forward, a cut block's angle 0
    assert t.truth[-1, 2] - t.truth[0, 2] >= 0.05  # the object rose with the jaws


def test_the_teacher_answers_what_the_person_did_where_the_routine_is_plain(grasps):
    """The teacher's answer, read off the state alone, is the person's recorded next
    command (to 0.2° on every joint) at most steps, and nearly always once the jaws are
    shut and lifting; it differs where the person reacts late (0.2 s) or still centres on
    the image's centre, where the routine already aims at the grasp point."""
    trials, sources = load_trials([grasps])
    teacher = GraspTeacher(recorded_rig(trials, sources))
    everywhere, lifting = [], []
    for t in trials:
        label = teacher.answers(t.theta[:-1], t.truth[:-1])
        same = np.all(np.abs(label - t.theta[1:]) < math.radians(0.2), axis=1)
        shut = t.theta[:-1, 5] < t.theta[0, 5] - 0.5
        everywhere.append(same.mean())
        lifting.append(same[shut].mean())
    assert float(np.median(everywhere)) >= 0.5 and float(np.median(lifting)) >= 0.8


def test_jaws_closing_above_the_table_are_pressed_on_down_to_it(grasps):
    """A policy's early call (the jaws closing a few mm above the table, the block between
    them) is answered with "go on down while they close"; at the table, "keep still"."""
    trials, sources = load_trials([grasps])
    teacher = GraspTeacher(recorded_rig(trials, sources))
    t = trials[0]
    q, obj = t.theta[:-1].copy(), t.truth[:-1]
    frames = teacher.mount.arm.link_frames_batch(q[:, :5])[:, -1]
    tip = frames[:, 2, 3] - teacher.table_z
    reach = np.hypot(*(obj[:, :2] - frames[:, :2, 3]).T) <= teacher.rig.grasp.finger_width_m / 2
    shut = int(np.argmax(q[:, 5] < teacher.open - 1e-3))  # where the person began to close
    above = [i for i in range(shut) if reach[i] and 0.003 < tip[i] - tip[shut] < 0.005]
    assert above, "the person's descent passes 3-5 mm over where they closed"
    half = (teacher.open + teacher.closed) / 2
    early, at_table = q[[above[-1]]].copy(), q[[shut]].copy()
    early[0, 5] = at_table[0, 5] = half
    down = teacher.sticks(early, obj[[above[-1]]])[0]
    still = teacher.sticks(at_table, obj[[shut]])[0]
    assert down[3] < 0 and down[4] == 1.0  # down, the jaws still to close
    assert still[3] == 0 and still[4] == 1.0


def test_the_jaws_are_a_decision_and_the_model_file_says_what_it_sees(model):
    policy = load_policy(model)
    assert policy.task == "grasp" and policy.joint_names == GRASP_JOINTS
    assert policy.view == GRASP_VIEW and policy.hold is None
    assert policy.jaws is not None and policy.jaws.closed < policy.jaws.open
    jaws = Jaws(0.0, 1.0, 0.1)
    assert float(jaws.move(0.5, 3.0)) == pytest.approx(0.4)  # closing: at its rate
    assert float(jaws.move(0.95, -3.0)) == pytest.approx(1.0)  # opening: to the open end


def test_closing_labels_read_the_gripper_commands():
    class Data:
        current = np.array([[1.0], [0.9], [0.0], [0.0], [0.5], [1.0]])
        y = np.array([[0.9], [0.8], [0.0], [0.1], [0.6], [1.0]])

    assert closing(Data(), Jaws(0.0, 1.0, 0.1)).tolist() == [1, 1, 1, 0, 0, 0]


def test_jaws_of_reads_the_stroke_and_rate(grasps):
    trials, _ = load_trials([grasps])
    jaws = jaws_of(trials)
    assert jaws.closed < jaws.open and 0 < jaws.rate < jaws.open - jaws.closed


def test_a_learned_pick_replays_beside_the_person_and_the_baseline(model, tmp_path, capsys):
    code, stdout, stderr = run_cli(
        ["replay", str(model), "--dry-run", "--task", "grasp", "--places", "2", "--seed", "5",
         "--config", str(SO101), "--out", str(tmp_path / "r.mcap"), "--json"], capsys)
    assert code == 0, stderr
    j = json.loads(stdout)
    assert j["controller"] == "model" and j["trials"] == 2
    assert 0.0 <= j["success_rate"] <= 1.0
    assert j["operator_success_rate"] == 1.0 and j["baseline"]["success_rate"] == 1.0
    from hgtool.log.reader import read_recording

    rec = read_recording(tmp_path / "r.mcap", topics=["/arm/command", "/replay/prediction"])
    said = {m.log_time: m.data["joints"][5]["position"] for m in rec.topic("/replay/prediction")}
    grip = {m.log_time: m.data["joints"][5]["position"] for m in rec.topic("/arm/command")}
    assert said and all(grip[t] == g for t, g in said.items())  # the model's jaws drive the arm
    rig = load_rig(SO101)
    from hgtool.geometry import rig_mount

    arm = rig_mount(rig).arm
    tips = [arm.link_frames(np.array([j["position"] for j in m.data["joints"][:5]]))[-1][2, 3]
            for m in rec.topic("/arm/command")]
    # the floor gate: the fingertips never below the table's clearance
    assert min(tips) >= rig.sim.table_z_m + rig.grasp.clearance_m - 1e-6


def test_a_picking_model_is_refused_for_the_centring_task(model, tmp_path, capsys):
    stderr = one_line_exit_2(["replay", str(model), "--dry-run", "--places", "2",
                              "--config", str(SO101), "--out", str(tmp_path / "r.mcap")], capsys)
    assert "--task grasp" in stderr


def test_a_live_pick_on_the_simulated_rig_keeps_the_gates(model, tmp_path, capsys):
    """Live (--sim: the simulated hand holds the deadman): the plan confirmed, the model
    drives the jaws too, the fingertips never below the table's clearance."""
    out = tmp_path / "live.mcap"
    code, stdout, stderr = run_cli(["replay", str(model), "--task", "grasp", "--config",
                                    str(SO101), "--sim", "--yes", "--steps", "150",
                                    "--out", str(out), "--json"], capsys)
    assert code == 0, stderr
    j = json.loads(stdout)
    assert j["mode"] == "live" and j["task"] == "grasp" and j["steps"] > 0
    from hgtool.geometry import rig_mount
    from hgtool.log.reader import read_recording

    rig = load_rig(SO101)
    arm = rig_mount(rig).arm
    rec = read_recording(out, topics=["/arm/command", "/trial"])
    assert rec.topic("/trial")[0].data.get("task") == "grasp"
    tips = [arm.link_frames(np.array([j["position"] for j in m.data["joints"][:5]]))[-1][2, 3]
            for m in rec.topic("/arm/command")]
    assert min(tips) >= rig.sim.table_z_m + rig.grasp.clearance_m - 1e-6


def test_the_replay_bench_runs_the_pick_pipeline_beside_the_person_and_the_grasp_servo():
    from hgtool.bench.replay import run_pipeline, summary

    runs = run_pipeline(load_rig(SO101), [3], [1], trials=4, places=2, new_places=1,
                        cfg=TrainConfig(dagger_rounds=0, epochs=40, hidden=8), task="grasp")
    (r,) = runs
    assert r.task == "grasp" and r.held_out_final_pct is None  # no held-out run of a pick
    assert r.success_rate in (0.0, 1.0) and r.operator_success_rate == 1.0
    assert r.baseline_success_rate == 1.0 and r.baseline_ms and r.baseline_ms > 0
    assert r.operator_ms and r.operator_ms > 0  # times to lift, not to centre
    assert summary(runs)["success_rate_min"] == r.success_rate


@pytest.mark.parametrize(("rates", "kept"), [((0.5, 1.0, 0.5), 1), ((1.0, 0.25, 1.0), 2)])
def test_dagger_keeps_the_iterate_that_picked_best_at_the_training_places(grasps, monkeypatch,
                                                                          rates, kept):
    """Each iterate is judged by its own drive at the training places (the last one too);
    the best is kept, a tie going to the later one (it learnt from more states)."""
    from dataclasses import replace

    import hgtool.learn.train as train_mod

    trials, _ = load_trials([grasps])
    fits = iter(range(10))
    monkeypatch.setattr(train_mod, "fit_policy", lambda *a, **k: (f"policy {next(fits)}", [0]))

    class Teacher:
        def label_all(self, ts):
            return list(ts)

        def nearby(self, *args):
            return []

        def visited(self, policy, ts, seed, part=(0, 1)):
            lifted = round(rates[int(policy.split()[1])] * 4)
            return [replace(t, outcome="lifted" if i < lifted else "timeout")
                    for i, t in enumerate(trials[:4])]

    got = train_mod.learn(trials[:5], trials[5:], TrainConfig(dagger_rounds=2), teacher=Teacher())
    assert got.policy == f"policy {kept}"
    assert got.dagger == train_mod.Dagger(list(rates), kept)


def test_daggers_drive_is_the_same_side_by_side_and_covers_each_place_once(grasps, model):
    """A DAgger drive is two sessions, each a share of the training places: run here one
    after the other or on two workers, it gives the same states and labels."""
    from hgtool.learn.train import drive
    from hgtool.learn.workers import Workers

    trials, sources = load_trials([grasps])
    teacher, policy = GraspTeacher(recorded_rig(trials, sources)), load_policy(model)
    here = drive(teacher, policy, trials, 5, Workers(0))
    with Workers(2) as workers:
        there = drive(teacher, policy, trials, 5, workers)
    assert sorted(t.object_place for t in here) == sorted({t.object_place for t in trials})
    assert len(there) == len(here) == 3
    for a, b in zip(here, there, strict=True):
        assert a.object_place == b.object_place and a.outcome == b.outcome
        assert np.array_equal(a.theta, b.theta) and np.array_equal(a.target, b.target)


def test_grasp_trials_carry_what_the_hand_feels_of_the_jaws(grasps):
    """Each step carries the gripper's position as the arm last reported it before that
    step's command: open as commanded at the start; at the end, stopped by the block it
    holds, wider than the closed command."""
    from hgtool.log.reader import read_recording

    trials, _ = load_trials([grasps])
    rec = read_recording(grasps, topics=["/arm/state"])
    times = np.array([m.log_time for m in rec.topic("/arm/state")])
    for t in trials:
        felt = t.gripper_reported
        assert felt is not None and felt.shape == (len(t.t_ns),)
        before = rec.topic("/arm/state")[int(np.searchsorted(times, t.t_ns[5])) - 1]
        assert before.log_time < t.t_ns[5]
        assert felt[5] == before.data["joints"][5]["position"]
        assert felt[5] == pytest.approx(t.theta[5, 5], abs=0.02)  # open, as told
        assert felt[-1] - t.theta[-1, 5] > 0.1  # the block holds the jaws apart


def _as_version_4(policy):
    """``policy`` as a version 4 model had it: no extra inputs (each net's columns for
    them dropped)."""
    from dataclasses import replace

    from hgtool.learn.norm import Norm

    view = len(policy.view)
    extra = [view, view + 1 + policy.joints + 1]  # after the view; after the pose and the tips

    def drop(net):
        keep = ~np.isin(np.arange(net.w1.shape[1]), extra)
        n = net.norm
        return replace(net, w1=net.w1[:, keep], ws=net.ws[:, keep],
                       norm=Norm(n.x_mean[keep], n.x_std[keep], n.d_mean, n.d_std))

    return replace(policy, nets=[drop(n) for n in policy.nets], extras=())


def test_a_pick_feels_the_jaws_and_a_version_4_pick_still_loads(model, tmp_path):
    import json as json_mod

    from safetensors import safe_open
    from safetensors.numpy import save

    from hgtool.learn.policy import save_policy

    policy = load_policy(model)
    assert policy.extras == PICK_EXTRAS and policy.header["extra_inputs"] == list(PICK_EXTRAS)
    state = policy.start(np.r_[np.zeros(5), policy.jaws.closed])
    nets_in = policy.nets[-1].w1.shape[1]
    assert nets_in == len(GRASP_VIEW) + 2 + 6 + 1 + 5 + policy.history + 1  # + 2 extras
    # what the jaws feel reaches the nets: the same state, closed on nothing or on a block
    view = np.array([0.0, 0.0, 40.0, 0.0])
    on_nothing = policy.step([h.copy() for h in state], view, policy.jaws.closed)
    on_block = policy.step([h.copy() for h in state], view, policy.jaws.closed + 0.5)
    assert not np.allclose(on_nothing, on_block)
    old = tmp_path / "v4.safetensors"
    save_policy(old, _as_version_4(policy))
    with safe_open(str(old), framework="numpy") as f:
        header = json_mod.loads(f.metadata()["hgtool"])
        tensors = {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118 - not a dict
    del header["extra_inputs"]
    header["format_version"] = 4
    old.write_bytes(save(tensors, metadata={"hgtool": json_mod.dumps(header)}))
    v4 = load_policy(old)
    assert v4.extras == ()
    assert np.all(np.isfinite(v4.step(v4.start(np.r_[np.zeros(5), v4.jaws.open]), view)))


def test_the_controller_feeds_a_feeling_model_the_loops_last_report(model):
    from dataclasses import replace

    from hgtool.geometry import rig_limits
    from hgtool.policy_controller import PolicyController

    policy, limits = load_policy(model), rig_limits(load_rig(SO101))
    report = [np.r_[np.zeros(5), 0.42]]
    c = PolicyController(policy, limits, gripper_rad=(0.0, 1.0), reported=lambda: report[0])
    assert c.gripper_reported() == 0.42
    report[0] = None  # before the arm's first report: as commanded
    assert c.gripper_reported() is None
    deaf = PolicyController(replace(policy, extras=()), limits, gripper_rad=(0.0, 1.0),
                            reported=lambda: np.r_[np.zeros(5), 0.42])
    assert deaf.gripper_reported() is None


def test_a_picks_inputs_judge_squareness_either_way_and_feel_the_jaws():
    from hgtool.learn.patterns import pick_inputs

    view = np.array([[1.0, 2.0, 30.0, -7.0], [1.0, 2.0, 30.0, 7.0]])
    theta, tips, felt = np.zeros((2, 6)), np.array([0.01, 0.02]), np.array([0.5, 0.9])
    x = pick_inputs(view, theta, tips, felt)
    assert x[:, 4].tolist() == [7.0, 7.0]  # 7° off square, whichever way
    assert x[:, -1].tolist() == [0.5, 0.9] and x[:, -2].tolist() == [0.01, 0.02]
    v4 = pick_inputs(view, theta, tips, felt, ())
    assert v4.shape == (2, 4 + 6 + 1) and np.array_equal(v4[:, :4], view)


def test_a_pick_that_says_close_shuts_the_jaws_on_the_simulated_arm(tmp_path):
    """A hand-made pick (its arm's levels hold still, its jaws' level always says close):
    the jaws close at their own rate, and the gripper reports it."""
    from test_learn import linear_net

    from hgtool.geometry import arm_kinematics, gripper_stroke_rad
    from hgtool.log.reader import read_recording
    from hgtool.replay_grasp import grasp_dry_run

    rig = load_rig(SO101)
    closed, opened = gripper_stroke_rad(rig)
    seen = len(GRASP_VIEW) + len(PICK_EXTRAS) + 6 + 1
    nets = [linear_net([0.0] * (seen + n)) for n in range(1, 6)]
    nets.append(linear_net([0.0] * (seen + 6), 5.0))  # the jaws' logit: 5, close
    policy = Policy("hierarchical", 0, GRASP_JOINTS, nets, view=GRASP_VIEW,
                    jaws=Jaws(closed, opened, (opened - closed) / 10),
                    fingertips=(arm_kinematics(rig.arm), rig.sim.table_z_m), extras=PICK_EXTRAS)
    got = grasp_dry_run(policy, rig, tmp_path / "r.mcap", places=1, steps=45, baseline=False)
    assert got.driven.lifted == [False]  # closed in the air, over the table: nothing lifted
    rec = read_recording(tmp_path / "r.mcap", topics=["/arm/command", "/arm/state"])
    told = [m.data["joints"][5]["position"] for m in rec.topic("/arm/command")]
    felt = [m.data["joints"][5]["position"] for m in rec.topic("/arm/state")]
    assert min(told) == pytest.approx(closed) and min(felt) < closed + 0.1
