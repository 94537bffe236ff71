"""The simulated person: seeded, delayed, unsure which way to push until evidence says, and
told that only by what the eyes see and what the force says."""

import math

import numpy as np
import pytest

from hgtool.rig import OperatorCfg
from hgtool.sim.operator import SimOperator

FPS = 30
QUIET = {"motor_noise": 0.0, "perception_noise_px": 0.0, "decision_jitter": 0.0}


def person(**cfg) -> SimOperator:
    return SimOperator(OperatorCfg(**cfg), np.random.default_rng(1), deadzone=0.06)


def closed_loop(op: SimOperator, offset=(60.0, -40.0), seconds=3.0, force=None, sign=1.0,
                px_per_s=150.0):
    """A toy rig: the stick beyond its deadzone moves the view at ``px_per_s`` per unit,
    the object toward the centre when pushed toward it (``sign`` +1, as on the real rig's
    planar mapping) or away (−1). ``force(offset)`` is what the stick renders. Returns the
    sticks and offsets, frame by frame."""
    du, dv = offset
    op.start_trial(0.0)
    sticks, offsets = [], []
    for k in range(int(seconds * FPS)):
        t = k / FPS
        op.see(t, (du, dv))
        f = force((du, dv)) if force is not None else (0.0, 0.0)
        op.advance(t, t + 1 / FPS, f)
        sx, sy = op.stick
        move = [0.0 if abs(s) <= 0.06 else (abs(s) - 0.06) / 0.94 * math.copysign(1, s) for s in (sx, sy)]
        du -= sign * move[0] * px_per_s / FPS
        dv += sign * move[1] * px_per_s / FPS  # stick forward: the object comes down the view
        sticks.append((sx, sy))
        offsets.append((du, dv))
    return np.array(sticks), np.array(offsets)


def toward(gain=0.005, wrong=1.0):
    """A force toward the object's side of the view (stick frame: right, up), or away."""
    return lambda o: (wrong * gain * o[0], -wrong * gain * o[1])


def test_same_seed_same_person():
    def run(seed):
        op = SimOperator(OperatorCfg(), np.random.default_rng(seed))
        return closed_loop(op)[0]

    assert np.array_equal(run(3), run(3))
    assert not np.array_equal(run(3), run(4))


def test_with_no_evidence_the_person_waits_for_the_urgency_bound_then_guesses():
    op = person(**QUIET, decision_s=1.5)
    sticks, offsets = closed_loop(op, seconds=5.0)
    onset = int(np.argmax(np.abs(sticks).max(axis=1) > 1e-6))
    assert onset / FPS == pytest.approx(1.5, abs=2 / FPS)  # nothing was known: the bound fell to 0
    assert np.abs(sticks[:onset]).max() == 0.0
    assert abs(offsets[-1][0]) < 10 and abs(offsets[-1][1]) < 10  # then it centred


def test_a_wrong_guess_is_seen_and_reversed():
    # the person's prior says push toward the object; this rig does the opposite
    op = person(**QUIET, decision_s=0.5, prior_belief=0.3)
    sticks, offsets = closed_loop(op, offset=(60.0, 0.0), seconds=5.0, sign=-1.0)
    first = next(s for s in sticks[:, 0] if abs(s) > 0.06)
    assert first > 0  # pushed right, toward the object: it moved away
    assert op.certainty[0] < -0.9  # the eyes taught the other way
    assert abs(offsets[-1][0]) < 10


def test_the_reaction_delay():
    op = person(**QUIET, decision_s=0.0, prior_belief=1.0, visual_gain=1.0, tentative=1.0)
    op.start_trial(0.0)
    op.see(0.0, (60.0, 0.0))
    assert op.intent(0.19) == (0.0, 0.0)  # not seen yet
    assert op.intent(0.21)[0] == pytest.approx(0.6)


def test_a_force_that_points_the_way_decides_sooner():
    unguided = person(**QUIET)
    guided = person(**QUIET)
    closed_loop(unguided, seconds=0.8)
    closed_loop(guided, seconds=0.8, force=toward())
    assert not any(unguided.decided)
    assert all(guided.decided) and min(guided.certainty) > 0.5


def test_a_zero_force_tells_nothing():
    a, b = (SimOperator(OperatorCfg(), np.random.default_rng(5)) for _ in range(2))
    sa, oa = closed_loop(a)
    sb, ob = closed_loop(b, force=lambda o: (0.0, 0.0))
    assert np.array_equal(sa, sb) and np.array_equal(oa, ob)


def test_a_wrong_force_misleads_until_the_eyes_overrule_it():
    op = person(**QUIET)
    sticks, offsets = closed_loop(op, offset=(60.0, 0.0), seconds=6.0, force=toward(wrong=-1.0))
    assert next(s for s in sticks[:, 0] if abs(s) > 0.06) < 0  # went the way it pushed
    assert op.vetoed[0]  # the eyes saw the object go the wrong way: it stopped listening
    assert op.certainty[0] > 0.9 and abs(offsets[-1][0]) < 15


def test_the_force_moves_an_undecided_hand_as_far_as_it_is_trusted():
    for trust in (0.25, 1.0):
        op = person(**QUIET, force_trust=trust, decision_s=10.0, force_decision_s=10.0,
                    hand_stiffness=2.0, force_gain=1.0)
        op.start_trial(0.0)
        op.advance(0.0, 1.0, (0.4, 0.0))
        # the hand's spring balances the share it gives: x = g·τ·F/k
        assert op.stick[0] == pytest.approx(trust * 0.4 / 2.0, abs=0.01)


def test_practice_moves_the_prior_and_the_trust():
    op = person(**QUIET, practice_rate=0.25)
    closed_loop(op, seconds=4.0, force=toward())
    op.end_trial()
    assert op.prior == pytest.approx([0.25, 0.25])  # a quarter of the way to sure
    assert op.trust == pytest.approx([0.5 + 0.25 * 0.5] * 2)  # the force was right
    liar = person(**QUIET, practice_rate=0.25)
    closed_loop(liar, seconds=6.0, force=toward(wrong=-1.0))
    liar.end_trial()
    assert max(liar.trust) < 0.5
