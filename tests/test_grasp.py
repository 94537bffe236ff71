"""--task grasp: the jaws' rules (hgtool/sim/grasp.py), the stick's extra axes, and whole
grasp trials on a simulated SO-101 judged by the simulation's truth."""

import json
import math

import numpy as np
import pytest

from hgtool.rig import GraspCfg, Rig, load_rig
from hgtool.rig_file import RIGS
from hgtool.sim.camera import OBJECT_THICKNESS_M, SceneObject
from hgtool.sim.grasp import GraspWorld, Tool, width_across, yaw_error

TABLE = -0.15
CFG = GraspCfg()
SO101 = load_rig(RIGS / "so101.toml")


def block(x=0.2, y=0.0, yaw=0.0) -> SceneObject:
    return SceneObject(x, y, yaw, (0.025, 0.03), TABLE + OBJECT_THICKNESS_M)


def jaws(cfg=CFG, seed=0) -> GraspWorld:
    return GraspWorld(cfg, TABLE, OBJECT_THICKNESS_M, np.random.default_rng(seed))


def run(world, obj, path, yaw=0.0, t0=0.0, dt=1 / 30):
    """Step the jaws along ``path``: (x, y, tip z, gap) per tick."""
    t = t0
    for x, y, z, gap in path:
        obj = world.step(t, obj, Tool((x, y, z), (math.cos(yaw), math.sin(yaw)), gap), yaw)
        t += dt
    return obj, t


def close_at(x, y, z, frames=20):
    """Open above, come down to z, then close over ``frames`` ticks."""
    return [(x, y, z, CFG.open_width_m)] + [
        (x, y, z, CFG.open_width_m * (1 - k / frames)) for k in range(1, frames + 1)]


def lift(x, y, z, to, frames):
    return [(x, y, z + (to - z) * k / frames, 0.0) for k in range(1, frames + 1)]


def test_square_centred_and_deep_enough_grips_carries_and_lifts():
    world, obj = jaws(), block(yaw=math.radians(5))
    tip = TABLE + 0.002
    obj, t = run(world, obj, close_at(0.205, 0.004, tip))  # 5 mm and 4 mm off centre
    assert [e for e, _ in world.events] == ["grasped"]
    assert world.gap(0.0) == pytest.approx(width_across(obj, (1.0, 0.0)))  # stopped at its width
    assert (obj.x, obj.y) == pytest.approx((0.205, 0.0))  # centred along the closing axis
    obj, t = run(world, obj, lift(0.205, 0.004, tip, tip + 0.08, 30), t0=t)
    assert obj.z == pytest.approx(TABLE + OBJECT_THICKNESS_M + 0.08)  # it rose with the jaws
    obj, t = run(world, obj, [(0.205, 0.004, tip + 0.08, 0.0)] * 40, t0=t)  # held 1.3 s
    assert [e for e, _ in world.events] == ["grasped", "lifted"]


def test_closing_in_the_air_or_too_high_is_a_miss():
    world = jaws()
    run(world, block(), close_at(0.30, 0.0, TABLE + 0.002))  # nothing between the jaws
    assert [e for e, _ in world.events] == ["missed"]
    world = jaws()
    top = TABLE + OBJECT_THICKNESS_M
    run(world, block(), close_at(0.2, 0.0, top - CFG.min_depth_m / 2))  # barely below its top
    assert [e for e, _ in world.events] == ["missed"]


def test_jaws_off_square_let_it_roll_out():
    world = jaws()
    run(world, block(yaw=math.radians(30)), close_at(0.2, 0.0, TABLE + 0.002))
    assert [e for e, _ in world.events] == ["missed"]
    assert yaw_error(math.radians(30), (1.0, 0.0)) == pytest.approx(math.radians(30))
    assert yaw_error(math.radians(80), (1.0, 0.0)) == pytest.approx(math.radians(10))  # every 90°


def test_a_finger_coming_down_on_it_pushes_it_clear():
    world, obj = jaws(), block()
    # the +x finger's centre right over the block: the jaws 3 cm too far to -x
    x = 0.2 - (CFG.open_width_m / 2 + CFG.finger_thickness_m / 2)
    path = [(x, 0.0, TABLE + 0.05 - k * 0.004, CFG.open_width_m) for k in range(13)]
    moved, _ = run(world, obj, path)
    assert "pushed" in [e for e, _ in world.events]
    finger = x + CFG.open_width_m / 2 + CFG.finger_thickness_m / 2
    assert abs(moved.x - finger) >= CFG.finger_thickness_m / 2 + 0.0125 - 1e-9  # clear of it
    assert moved.z == obj.z  # slid on the table


def test_a_weak_grip_slips_and_opening_lets_go():
    cfg = CFG.model_copy(update={"slip_per_s": 50.0})
    world, obj = jaws(cfg), block(yaw=math.radians(12))  # off square over weak_yaw_deg
    tip = TABLE + 0.002
    obj, t = run(world, obj, close_at(0.2, 0.0, tip))
    assert world.weak
    obj, t = run(world, obj, lift(0.2, 0.0, tip, tip + 0.05, 30), t0=t)
    assert "dropped" in [e for e, _ in world.events]
    assert obj.z == pytest.approx(TABLE + OBJECT_THICKNESS_M)  # back on the table
    world, obj = jaws(), block()
    obj, t = run(world, obj, close_at(0.2, 0.0, tip))
    obj, t = run(world, obj, lift(0.2, 0.0, tip, tip + 0.02, 10), t0=t)
    obj, _ = run(world, obj, [(0.2, 0.0, tip + 0.02, CFG.open_width_m)] * 2, t0=t)  # open
    assert world.held is None and obj.z == pytest.approx(TABLE + OBJECT_THICKNESS_M)


def test_the_stick_lowers_turns_and_grips_within_limits():
    from hgtool.drivers.base import JoystickState
    from hgtool.geometry import home_rad, rig_limits, rig_mount
    from hgtool.guidance.grasp_mapping import GraspMapping, tool_in_camera

    mount, limits = rig_mount(SO101), rig_limits(SO101)
    m = GraspMapping(SO101.mapping, SO101.grasp, mount, limits, (0.0, 1.7), SO101.sim.table_z_m,
                     "BTN_TOP")
    m.reset(np.append(home_rad(SO101), 1.7))
    h0 = m.pose.height
    for _ in range(300):  # full throttle down for 10 s: it stops at the table
        q = m.step(JoystickState(throttle=-1.0), 1 / 30)
    tip = m.pose.height - float(tool_in_camera(mount)[2])
    assert tip == pytest.approx(SO101.sim.table_z_m + SO101.grasp.clearance_m, abs=1e-9)
    q = m.step(JoystickState(throttle=1.0), 1.0)
    assert m.pose.height == pytest.approx(tip + float(tool_in_camera(mount)[2]) + 0.04) \
        and m.pose.height <= h0
    q = m.step(JoystickState(twist=1.0), 0.5)
    assert q[4] == pytest.approx(math.radians(SO101.grasp.roll_rate_deg_s) * 0.5)
    m.step(JoystickState(buttons=("BTN_TOP",)), 0.1)  # a press: closing
    q = m.step(JoystickState(buttons=("BTN_TOP",)), 1.0)  # still held: no second press
    assert q[5] == pytest.approx(0.0)
    m.step(JoystickState(), 0.1)
    q = m.step(JoystickState(buttons=("BTN_TOP",)), 1.0)  # pressed again: open
    assert q[5] == pytest.approx(1.7)
    assert len(q) == 6


def test_an_arm_that_cannot_turn_its_jaws_is_one_clear_line(tmp_path, capsys):
    from conftest import one_line_exit_2

    err = one_line_exit_2(["record", "--sim", "--task", "grasp", "--config", "pioneer-sidewinder",
                           "--trials", "1", "--out", str(tmp_path / "r.mcap")], capsys)
    assert "roll joint" in err and "--config so101" in err
    assert not (tmp_path / "r.mcap").exists()
    assert Rig().arm.kinematics.roll_joint == 4  # the Pioneer Arm's rolls its forearm


def test_grasp_trials_on_a_simulated_so101_are_lifted_as_the_truth_says(tmp_path, capsys):
    """Without a rig file, --task grasp runs on the shipped SO-101 (and says so)."""
    from conftest import run_cli

    from hgtool.log.reader import read_recording

    out = tmp_path / "g.mcap"
    code, stdout, stderr = run_cli(["record", "--sim", "--task", "grasp", "--trials", "3",
                                    "--seed", "3", "--out", str(out), "--json"], capsys)
    assert code == 0 and "--config so101" in stderr
    trials = json.loads(stdout)["trials"]
    assert all(t["lifted"] and t["time_to_lift_ms"] > t["time_ms"] for t in trials)
    rec = read_recording(out)
    events = [m.data["event"] for m in rec.topic("/trial")]
    assert events.count("grasped") >= 3 and events.count("lifted") == 3
    spans = rec.trial_spans()
    assert [end.data["event"] for _, end in spans] == ["lifted"] * 3  # a grasp trial ends there
    grip = [m.data["joints"][5]["position"] for m in rec.topic("/arm/command")]
    assert max(grip) - min(grip) > 1.0  # the gripper was commanded closed, and open again
    truth = rec.topic("/sim/truth")
    heights = [m.data["object"][2] for m in truth]
    assert max(heights) - min(heights) >= 0.05  # the object truly rose
    # inspect and plot read a pick's centring on the way, and its lift at the end
    code, stdout, stderr = run_cli(["inspect", str(out), "--json"], capsys)
    assert code == 0, stderr
    seen = json.loads(stdout)["trials"]
    assert [(t["task"], t["outcome"]) for t in seen] == [("grasp", "lifted")] * 3
    to_tenths = {"abs": 0.05}  # record's summary rounds to 0.1 ms, the file to 0.001
    assert [t["time_to_center_ms"] for t in seen] == pytest.approx(
        [t["time_ms"] for t in trials], **to_tenths)
    assert [t["time_to_lift_ms"] for t in seen] == pytest.approx(
        [t["time_to_lift_ms"] for t in trials], **to_tenths)
    assert "time to lift (ms)" in stderr
    from hgtool.log.series import trial_series

    assert [s.time_ms for s in trial_series(rec)] == pytest.approx(
        [t["time_ms"] for t in trials], **to_tenths)


def test_a_gripped_block_stalls_the_gripper_servo_where_the_jaws_met_it():
    from hgtool.sim.world import SimWorld

    world = SimWorld(SO101, seed=0, t0=0.0)
    grasping = world.enable_grasp()
    servo = world.servos.servos[5]
    grasping.jaws.closed_on = 0.025  # as if the jaws had just closed on a 25 mm block
    here = servo.position
    grasping._stall()
    closed = world.servos.servos[5].joint
    world.servos.set_targets_deg([*world.servos.degrees[:5], math.degrees(grasping.closed_rad)])
    world.servos.advance(5.0)
    assert servo.position == here  # it stalls against the block, and reports so
    grasping.jaws.closed_on = None  # let go: it moves on to where it was sent
    grasping._stall()
    world.servos.advance(10.0)
    assert servo.position != here and closed is servo.joint


def test_the_baseline_picks_at_new_places_on_the_detectors_output_beside_the_person(tmp_path, capsys):
    """The hand-written pick (a state machine on the detector's target and the arm's
    reported joints) and the simulated person at the same new places, judged by truth."""
    from conftest import one_line_exit_2, run_cli

    out = tmp_path / "r.mcap"
    code, stdout, stderr = run_cli(
        ["replay", "--dry-run", "--task", "grasp", "--places", "3", "--seed", "1",
         "--controller", "visual-servo", "--config",
         str(RIGS / "so101.toml"), "--out", str(out),
         "--json"], capsys)
    assert code == 0, stderr
    j = json.loads(stdout)
    assert j["task"] == "grasp" and j["trials"] == 3
    assert j["success_rate"] == 1.0 and j["operator_success_rate"] == 1.0
    # the baseline knows no reaction time: it is quicker than the person
    assert j["time_to_lift_ms"]["median"] < j["operator_time_to_lift_ms"]["median"]
    stderr = one_line_exit_2(["replay", "--dry-run", "--task", "grasp", "--config",
                              str(RIGS / "so101.toml"), "--out", str(tmp_path / "r2.mcap")],
                             capsys)
    assert "give a model file" in stderr


def test_a_grasp_trial_tells_its_presenter_each_phase(tmp_path):
    from hgtool.presenter import SimPresenter
    from hgtool.session import Hooks, RecordOptions, Session

    told: list[str] = []

    class Listening(SimPresenter):
        def tell(self, event: str) -> None:
            told.append(event)

    hooks = Hooks(presenter=lambda s: Listening(s.world))
    result = Session(SO101, RecordOptions(out=tmp_path / "g.mcap", trials=1, seed=3,
                                          task="grasp"), hooks=hooks).run()
    assert result.trials[0].lifted
    assert told[0] == "centered" and "grasped" in told and told[-1] == "lifted"
