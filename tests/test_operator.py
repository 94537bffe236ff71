"""The simulated person: seeded, delayed, hesitant without guidance, moved by the force."""

import math

import numpy as np
import pytest

from hgtool.rig import OperatorCfg
from hgtool.sim.operator import SimOperator

FPS = 30


def run(op: SimOperator, offset=(60.0, -40.0), seconds=3.0, force=(0.0, 0.0), guided=False):
    """Show a fixed offset frame by frame; return the stick trajectory."""
    op.start_trial(0.0, guided)
    path = []
    for k in range(int(seconds * FPS)):
        t = k / FPS
        op.see(t, offset)
        op.advance(t, t + 1 / FPS, force)
        path.append(op.stick)
    return np.array(path)


def test_same_seed_same_person():
    a = run(SimOperator(OperatorCfg(), np.random.default_rng(3)))
    b = run(SimOperator(OperatorCfg(), np.random.default_rng(3)))
    c = run(SimOperator(OperatorCfg(), np.random.default_rng(4)))
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_hesitates_then_pushes_toward_the_object():
    cfg = OperatorCfg(motor_noise=0.0, perception_noise_px=0.0)
    op = SimOperator(cfg, np.random.default_rng(1))
    path = run(op)
    onset = op.t_onset
    assert onset > 1.0  # a novice hesitates about 2.3 s (±20%)
    before = path[: int(onset * FPS) - 1]
    assert np.abs(before).max() == 0.0
    # then right and forward (object right of and above the centre)
    assert path[-1][0] > 0.2 and path[-1][1] > 0.1


def test_reaction_delay():
    cfg = OperatorCfg(motor_noise=0.0, perception_noise_px=0.0, hesitation_s=0.0,
                      hesitation_final_s=0.0)
    op = SimOperator(cfg, np.random.default_rng(1))
    op.start_trial(0.0, guided=False)
    op.see(0.0, (60.0, 0.0))
    assert op.intent(0.19) == (0.0, 0.0)
    assert op.intent(0.21)[0] == pytest.approx(0.9 * 0.6)


def test_guidance_force_ends_the_hesitation():
    cfg = OperatorCfg(motor_noise=0.0, perception_noise_px=0.0)
    unguided = SimOperator(cfg, np.random.default_rng(1))
    guided = SimOperator(cfg, np.random.default_rng(1))
    pu = run(unguided, seconds=1.0)
    pg = run(guided, seconds=1.0, force=(0.3, 0.2), guided=True)
    assert np.abs(pu).max() == 0.0
    assert pg[-1][0] > 0.3  # moving within 1 s: felt the force, knew the direction


def test_the_force_physically_moves_a_relaxed_hand():
    cfg = OperatorCfg(motor_noise=0.0)
    op = SimOperator(cfg, np.random.default_rng(1))
    op.start_trial(0.0, guided=False)  # hesitating: the hand holds the stick at rest
    op.advance(0.0, 1.0, (0.4, 0.0))
    # at equilibrium the hand's spring balances the force: x = g·F/k = 1.0·0.4/2.0
    assert op.stick[0] == pytest.approx(0.2, abs=0.01)


def test_practice_makes_faster():
    cfg = OperatorCfg()
    op = SimOperator(cfg, np.random.default_rng(1))
    op.start_trial(0.0, False)
    first_gain = op.gain
    for _ in range(20):
        op.end_trial()
    op.start_trial(0.0, False)
    assert op.gain > first_gain
    assert op.gain == pytest.approx(cfg.visual_gain_final, rel=0.05)
    assert math.isfinite(op.t_onset)
