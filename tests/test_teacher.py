"""The simulated person as a teacher: what they would command at a state, and whether they
push at all; the mapping's move from a pose; and the hold net in the policy."""

import math
from dataclasses import replace

import numpy as np
import pytest

from hgtool.arm_model import PlanarPose, planar_ik, planar_pose
from hgtool.drivers.base import JoystickState
from hgtool.geometry import home_rad, rig_limits, rig_mount
from hgtool.guidance.divided_force import DividedForceGuidance
from hgtool.guidance.mapping import PlanarMapping
from hgtool.guidance.vision import Target
from hgtool.learn.dataset import Trial
from hgtool.learn.policy import Hold, Policy
from hgtool.rig import Rig
from hgtool.sim.teacher import PersonTeacher

RIG = Rig()
HOME = home_rad(RIG)
MOUNT = rig_mount(RIG)


def trial(offsets, guided=False, force=None) -> Trial:
    n = len(offsets)
    theta = np.repeat(HOME[None], n, axis=0)
    return Trial("t", 0, 0, guided, "centered", np.arange(n, dtype=np.int64),
                 np.array(offsets, dtype=float), theta, (0.35, 0.0, 0.0),
                 force=None if force is None else np.array(force, dtype=float))


def test_the_person_pushes_toward_the_object_and_lets_go_near_the_centre():
    t = PersonTeacher(RIG)
    labelled = t.label(trial([(60.0, 0.0), (3.0, -2.0), (0.0, 0.0)]))
    step = labelled.target - labelled.theta[:-1]
    # object right of centre: the base turns right (θ1 falls, as the planar mapping turns it)
    assert step[0, 0] < 0 and abs(step[0, 1]) < 1e-9
    assert np.all(step[1] == 0.0)  # within settle_px: let go, the arm stays
    assert list(labelled.pushing) == [True, False]


def test_in_a_guided_trial_the_answer_carries_the_push_of_the_force():
    t = PersonTeacher(RIG)
    plain = t.label(trial([(30.0, 0.0), (30.0, 0.0)]))
    pushed = t.label(trial([(30.0, 0.0), (30.0, 0.0)], guided=True, force=[(0.4, 0.0)] * 2))
    a = (plain.target - plain.theta[:-1])[0, 0]
    b = (pushed.target - pushed.theta[:-1])[0, 0]
    assert b < a < 0  # the same way, further: the hand is pushed along with the force


def test_the_person_labels_many_states_at_once_as_one_at_a_time_to_the_bit():
    t = PersonTeacher(RIG)
    rng = np.random.default_rng(3)
    settle = RIG.operator.settle_px
    offsets = np.vstack([rng.uniform(-160, 160, (400, 2)), rng.uniform(-3 * settle, 3 * settle, (400, 2)),
                         [[0.0, 0.0], [settle, settle], [-settle, 0.0], [settle + 1e-9, 0.0]]])
    forces = rng.normal(0.0, 0.6, offsets.shape)
    for felt in (None, forces):
        one = np.array([[s.x, s.y] for s in (t.stick(o, None if felt is None else felt[k])
                                             for k, o in enumerate(offsets))])
        assert np.array_equal(t.sticks(offsets, felt), one)
        assert np.array_equal(np.signbit(t.sticks(offsets, felt)), np.signbit(one))
    intents = [t.person.practised_intent((float(u), float(v))) for u, v in offsets]
    assert list(t.pushing(offsets)) == [bool(x or y) for x, y in intents]
    assert t.pushing(offsets[:0]).shape == (0,)


def test_nearby_copies_stay_on_the_mapping_plane_and_see_the_object_from_there():
    t = PersonTeacher(RIG)
    demo = trial([(40.0, -20.0)] * 4)
    (copy,) = t.nearby([demo], 1, math.radians(2.0), np.random.default_rng(0))
    for q, seen in zip(copy.theta, copy.obj, strict=True):
        p = planar_pose(q, MOUNT)
        assert math.degrees(q[1] + q[2] + q[4]) == pytest.approx(-90.0, abs=1e-6)  # looking down
        assert p.height == pytest.approx(planar_pose(HOME, MOUNT).height, abs=1e-9)
        assert np.allclose(seen, t.seen_from(q, demo.object_place))
    assert not np.allclose(copy.theta, demo.theta)  # moved
    assert copy.target is not None and copy.pushing is not None


def test_a_guided_demonstrations_copies_carry_the_push_of_the_force():
    t = PersonTeacher(RIG)
    plain = replace(trial([(60.0, 0.0)] * 4), object_place=(0.33, -0.04, 0.0))
    guided = replace(plain, guided=True, force=np.array([(0.5, -0.3)] * 4))
    (a,) = t.nearby([plain], 1, math.radians(2.0), np.random.default_rng(0))
    (b,) = t.nearby([guided], 1, math.radians(2.0), np.random.default_rng(0))
    assert np.array_equal(a.theta, b.theta) and np.array_equal(a.obj, b.obj)  # the same copy
    assert a.pushing is not None and a.pushing.all()  # the object is off centre: a push
    assert not np.allclose(a.target, b.target)  # the decision alone is not the answer


def test_the_force_along_a_copy_is_the_rigs_law_run_over_its_views():
    t = PersonTeacher(RIG)
    q = np.repeat(HOME[None], 4, axis=0)
    z = np.full(4, planar_pose(HOME, MOUNT).height)  # the camera's height along it
    # the demonstration felt a push to the right; a copy that sees the object on the left
    # is pushed to the left, as the person there would be, not as the demonstration was
    demo = trial([(60.0, 0.0)] * 4, guided=True, force=[(0.5, 0.0)] * 4)
    pushes = {}
    for u in (60.0, -60.0):
        seen = np.array([(u, 0.0)] * 4)
        forces, felt = t._felt_along([(demo, q, seen, z)], t._intents(seen[:-1]))
        assert felt.all() and forces.shape == (3, 2)
        pushes[u] = forces
    assert np.allclose(pushes[-60.0][:, 0], -pushes[60.0][:, 0]) and pushes[60.0][0, 0] != 0
    by_hand = DividedForceGuidance.for_rig(RIG)
    by_hand.reset((0.0, 0.0))
    side = t.side_m * t.intrinsics.f / (planar_pose(HOME, MOUNT).height - t.object_z)
    cx, cy = t.intrinsics.center
    for k, (jx, jy) in enumerate(t._intents(np.array([(60.0, 0.0)] * 3)).tolist()):
        f = by_hand.step(Target(True, cx + 60.0, cy, 60.0, 0.0, side, side, side * side),
                         (jx, jy), 1.0 / RIG.camera.fps)
        assert (f.fx, f.fy) == pytest.approx(tuple(pushes[60.0][k]))
    # another law guided it: not the rig's to run, the force that trial felt
    other = replace(demo, guidance_law="spring.py:Spring")
    forces, felt = t._felt_along([(other, q, np.array([(-60.0, 0.0)] * 4), z)],
                                 t._intents(np.array([(-60.0, 0.0)] * 3)))
    assert felt.all() and np.array_equal(forces, np.array([(0.5, 0.0)] * 3))
    forces, felt = t._felt_along([(trial([(60.0, 0.0)] * 4), q, np.array([(60.0, 0.0)] * 4), z)],
                                 t._intents(np.array([(60.0, 0.0)] * 3)))
    assert not felt.any()  # unguided: nothing felt


def test_trials_labelled_and_copied_in_one_batch_are_as_one_at_a_time_to_the_bit():
    t = PersonTeacher(RIG)
    rng = np.random.default_rng(4)
    demos = [trial(rng.uniform(-120, 120, (n, 2)).tolist(), guided=g,
                   force=rng.normal(0.0, 0.5, (n, 2)).tolist() if g else None)
             for n, g in ((6, True), (3, False), (9, True), (2, False))]
    demos[1] = replace(demos[1], object_place=None)  # no place: no copies of it
    for one, batch in zip((t.label_all([d])[0] for d in demos), t.label_all(demos), strict=True):
        assert np.array_equal(one.target, batch.target)
        assert np.array_equal(one.pushing, batch.pushing)
    r1, r2 = np.random.default_rng(9), np.random.default_rng(9)
    singly = [c for d in demos for c in t.nearby([d], 3, math.radians(3.0), r1)]
    together = t.nearby(demos, 3, math.radians(3.0), r2)
    assert len(singly) == len(together) == 9 and r1.random() == r2.random()  # the same draws
    for a, b in zip(singly, together, strict=True):
        for name in ("obj", "theta", "target", "pushing"):
            assert np.array_equal(getattr(a, name), getattr(b, name)), name


def test_views_all_over_the_image_are_judged_like_the_person_would():
    t = PersonTeacher(RIG)
    offsets, pushes = t.views(500, np.random.default_rng(1))
    inside = np.all(np.abs(offsets) <= RIG.operator.settle_px, axis=1)
    assert np.array_equal(pushes == 0.0, inside)
    assert offsets[:, 0].min() < -100 and offsets[:, 0].max() > 100  # the whole width


def test_the_mapping_moves_a_pose_off_its_plane_back_onto_it():
    m = PlanarMapping(RIG.mapping, MOUNT, rig_limits(RIG))
    on = m.move(HOME, JoystickState(x=0.5), 1 / 30)
    m.reset(HOME)
    assert np.allclose(HOME + on, m.step(JoystickState(x=0.5), 1 / 30))  # on it: as teleoperated
    tilted = HOME + np.array([0.0, 0.0, 0.0, 0.0, math.radians(2.0)])
    back = tilted + m.move(tilted, JoystickState(x=0.5), 1 / 30)
    assert math.degrees(back[1] + back[2] + back[4]) == pytest.approx(-90.0, abs=1e-6)


def test_a_push_beyond_the_reach_limit_moves_nothing_along_it():
    m = PlanarMapping(RIG.mapping, MOUNT, rig_limits(RIG))
    p = planar_pose(HOME, MOUNT)
    far = planar_ik(PlanarPose(p.yaw, RIG.mapping.reach_max_m + 0.002, p.height), MOUNT)
    assert far is not None
    moved = far + m.move(far, JoystickState(y=0.8), 1 / 30)
    assert planar_pose(moved, MOUNT).reach == pytest.approx(planar_pose(far, MOUNT).reach, abs=1e-9)


def test_the_hold_net_keeps_every_joint_where_it_is():
    from test_learn import linear_net

    moving = [linear_net([0.0] * (n + 3), math.radians(1.0)) for n in range(5)]
    # by hand: Σ tanh(±(u or v) − 5 px) + 3 — negative ('let go') near the centre only
    w1 = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]]) * 0.5
    hold = Hold(w1, np.full(4, -2.5), np.ones((1, 4)), np.array([3.0]), np.zeros(2), np.ones(2))
    assert not hold.moves(np.array([1.0, 1.0])) and hold.moves(np.array([40.0, 0.0]))
    policy = Policy("hierarchical", 0, ("j1", "j2", "j3", "j4", "j5"), moving, hold=hold)
    state = policy.start(HOME)
    assert np.array_equal(policy.step(state, np.array([1.0, 1.0])), HOME)
    assert not np.allclose(policy.step(state, np.array([40.0, 0.0])), HOME)
    unheld = replace(policy, hold=None)
    assert not np.allclose(unheld.step(unheld.start(HOME), np.array([1.0, 1.0])), HOME)
