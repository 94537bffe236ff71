"""The paper's divided force equations, checked against values computed by hand.

Defaults used: σ = 0.5, T = 0.01/px with signs (+1, −1), image centre (160, 120),
far (0.6, −0.9), near (1.2, −1.6), too close (0.8, −1.0), min force 0.15, max 0.8,
waypoints at 3 Hz toward 0.012 stick per px, centre area ±10 px.
"""

import itertools
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hgtool.guidance.divided_force import (
    CamToJoy,
    DividedForceGuidance,
    balance_offset,
    category,
    divided_force_axis,
    shape_force,
    sigma_problem,
)
from hgtool.guidance.vision import NOT_FOUND, Target
from hgtool.rig import GuidanceCfg

DT = 1 / 30
ALPHA = 1 - math.exp(-3.0 * DT)  # the waypoint's first step


def target(u: float, v: float, size: float = 20.0) -> Target:
    return Target(True, u, v, u - 160, v - 120, size, size, size * size)


def guidance(**cfg) -> DividedForceGuidance:
    return DividedForceGuidance(GuidanceCfg(**cfg), (160.0, 120.0), 10.0)


class TestEquation:
    def test_first_branch_when_stick_at_or_beyond_waypoint(self):
        # k_pc·((1−σ)·x_o − σ·x_center) = 0.6·(0.5·200 − 0.5·160) = 12
        assert divided_force_axis(200, 160, 0.2, 0.1, 0.5, 0.6, -0.9) == pytest.approx(12.0)
        assert divided_force_axis(200, 160, 0.1, 0.1, 0.5, 0.6, -0.9) == pytest.approx(12.0)

    def test_second_branch_when_stick_below_waypoint(self):
        # k_nc·(σ·x_center − (1−σ)·x_o) = −0.9·(80 − 100) = 18
        assert divided_force_axis(200, 160, 0.0, 0.1, 0.5, 0.6, -0.9) == pytest.approx(18.0)

    def test_sigma_weights_object_and_centre(self):
        # 1.0·(0.7·200 − 0.3·160) = 140 − 48 = 92
        assert divided_force_axis(200, 160, 1, 0, 0.3, 1.0, -1.0) == pytest.approx(92.0)
        # second branch: −2·(0.3·160 − 0.7·200) = −2·(48 − 140) = 184
        assert divided_force_axis(200, 160, -1, 0, 0.3, 1.0, -2.0) == pytest.approx(184.0)

    def test_both_branches_pull_toward_the_object(self):
        for o in (40.0, 300.0):
            f1 = divided_force_axis(o, 160, 1, 0, 0.5, 0.6, -0.9)
            f2 = divided_force_axis(o, 160, -1, 0, 0.5, 0.6, -0.9)
            assert math.copysign(1, f1) == math.copysign(1, f2) == math.copysign(1, o - 160)


class TestCategories:
    @pytest.mark.parametrize(("u", "v", "expected"), [
        (280, 120, "far"),        # 120 px = 6 object sizes
        (200, 100, "near"),       # 44.7 px = 2.24 sizes
        (175, 120, "too_close"),  # 15 px = 0.75 sizes, outside the ±10 px square
        (165, 115, "centered"),
    ])
    def test_by_offset_in_object_sizes(self, u, v, expected):
        assert category(target(u, v), 10.0, 3.0, 1.0) == expected

    def test_none_when_not_found(self):
        assert category(NOT_FOUND, 10.0, 3.0, 1.0) == "none"

    def test_thresholds_scale_with_object_size(self):
        # the same 60 px offset is far for a 15 px object and near for a 30 px one
        assert category(target(220, 120, 15), 10.0, 3.0, 1.0) == "far"
        assert category(target(220, 120, 30), 10.0, 3.0, 1.0) == "near"


class TestGuidanceStep:
    def test_near_stick_behind_waypoint_uses_k_nc(self):
        g = guidance()
        f = g.step(target(200, 100), (0.0, 0.0), DT)
        # waypoint goal (40·0.012, 20·0.012) = (0.48, 0.24); first step ALPHA of the way
        assert f.waypoint == pytest.approx((0.48 * ALPHA, 0.24 * ALPHA))
        # e_x = −1.6·(80 − 100) = 32, e_y = −1.6·(60 − 50) = −16; T → (0.32, 0.16)
        assert (f.fx, f.fy) == pytest.approx((0.32, 0.16))
        assert f.k == (-1.6, -1.6)
        assert f.category == "near"

    def test_near_stick_past_waypoint_uses_k_pc(self):
        f = guidance().step(target(200, 100), (0.5, 0.5), DT)
        # e_x = 1.2·(100 − 80) = 24, e_y = 1.2·(50 − 60) = −12; T → (0.24, 0.12)
        assert (f.fx, f.fy) == pytest.approx((0.24, 0.12))
        assert f.k == (1.2, 1.2)

    def test_far(self):
        f = guidance().step(target(280, 120), (0.5, 0.0), DT)
        # x: 0.5 ≥ waypoint → 0.6·(140 − 80) = 36 → 0.36; y: 0 ≥ 0 → 0.6·(60 − 60) = 0
        assert (f.fx, f.fy) == pytest.approx((0.36, 0.0))
        assert f.category == "far"

    def test_too_close_is_raised_to_the_minimum_force(self):
        f = guidance().step(target(175, 120), (0.0, 0.0), DT)
        # x: 0 < waypoint → −1.0·(80 − 87.5) = 7.5 → 0.075, below 0.15 → raised to 0.15
        assert (f.fx, f.fy) == pytest.approx((0.15, 0.0))
        assert f.category == "too_close"

    def test_capped_at_the_maximum_force(self):
        f = guidance().step(target(310, 10), (-1.0, -1.0), DT)
        # x: −0.9·(80 − 155) = 67.5 → 0.675; y: −0.9·(60 − 5) = −49.5 → +0.495
        # |F| = 0.837 > 0.8 → scaled by 0.8/0.837
        scale = 0.8 / math.hypot(0.675, 0.495)
        assert (f.fx, f.fy) == pytest.approx((0.675 * scale, 0.495 * scale))
        assert f.magnitude == pytest.approx(0.8)

    def test_zero_inside_the_centre_area_and_when_not_found(self):
        g = guidance()
        centred = g.step(target(165, 115), (0.3, 0.3), DT)
        assert (centred.fx, centred.fy, centred.category) == (0.0, 0.0, "centered")
        lost = g.step(NOT_FOUND, (0.3, 0.3), DT)
        assert (lost.fx, lost.fy, lost.category) == (0.0, 0.0, "none")

    def test_disabled_guidance_renders_no_force_but_reports_the_category(self):
        f = guidance().step(target(200, 100), (0.0, 0.0), DT, enabled=False)
        assert (f.fx, f.fy, f.enabled, f.category) == (0.0, 0.0, False, "near")

    def test_waypoint_approaches_its_goal_step_by_step(self):
        g = guidance()
        xs = [g.step(target(200, 120), (0.0, 0.0), DT).waypoint[0] for _ in range(60)]
        assert all(b > a for a, b in itertools.pairwise(xs))
        assert xs[-1] == pytest.approx(0.48, abs=0.01)
        g.reset()
        assert g.waypoint == (0.0, 0.0)


def test_cam_to_joy_rotation_and_signs():
    t = CamToJoy(0.01, (1.0, -1.0), math.radians(90))
    # diag(signs)·(10, 0) = (10, 0); rotated 90° → (0, 10); scaled → (0, 0.1)
    assert t(10, 0) == pytest.approx((0.0, 0.1))
    assert t.direction(0, 10) == pytest.approx((10.0, 0.0))


def test_shape_force_keeps_direction():
    assert shape_force(0.0, 0.0, 0.15, 0.8) == (0.0, 0.0)
    fx, fy = shape_force(0.03, 0.04, 0.15, 0.8)  # |F| = 0.05 → 0.15
    assert (fx, fy) == pytest.approx((0.09, 0.12))


class TestCoefficientRule:
    """k_pc or k_nc by where the stick is along the approach, whichever side the object is on."""

    def test_left_and_right_get_the_same_strength(self):
        right = guidance().step(target(220, 120), (0.0, 0.0), DT)  # 60 px right: near
        left = guidance().step(target(100, 120), (0.0, 0.0), DT)  # 60 px left
        # both short of the waypoint: k_nc's strength, −1.6·(80 − 110) = 48 → 0.48
        assert right.fx == pytest.approx(0.48) and left.fx == pytest.approx(-0.48)
        assert right.k[0] == left.k[0] == -1.6

    def test_the_literal_reading_differs_by_side(self):
        cfg = {"coefficient_rule": "literal"}
        right = guidance(**cfg).step(target(220, 120), (0.0, 0.0), DT)
        left = guidance(**cfg).step(target(100, 120), (0.0, 0.0), DT)
        # right: 0 < waypoint → k_nc, 0.48; left: 0 ≥ a negative waypoint → k_pc,
        # 1.2·(0.5·100 − 80) = −36 → −0.36
        assert (right.fx, left.fx) == pytest.approx((0.48, -0.36))

    @given(u=st.floats(-150, 150), v=st.floats(-110, 110), jx=st.floats(-1, 1),
           jy=st.floats(-1, 1), size=st.floats(8, 60), steps=st.integers(1, 20))
    @settings(max_examples=200, deadline=None)
    def test_mirrored_offsets_get_mirrored_forces(self, u, v, jx, jy, size, steps):
        def seen(du: float) -> Target:  # offsets exactly mirrored (not through 160 ± u)
            return Target(True, 160 + du, 120 + v, du, v, size, size, size * size)

        a, b = guidance(), guidance()
        for _ in range(steps):
            fa = a.step(seen(u), (jx, jy), DT)
            fb = b.step(seen(-u), (-jx, jy), DT)  # mirrored left-right
        assert fb.fx == pytest.approx(-fa.fx, abs=1e-9)
        assert fb.fy == pytest.approx(fa.fy, abs=1e-9)
        assert fb.k == fa.k and fb.category == fa.category
        assert b.waypoint == pytest.approx((-a.waypoint[0], a.waypoint[1]), abs=1e-12)


class TestSigma:
    @pytest.mark.parametrize("sigma", [0.2, 0.35, 0.5, 0.65, 0.8])
    def test_the_force_balances_where_balance_offset_says(self, sigma):
        du, dv = balance_offset(sigma, (160.0, 120.0))
        for o, c in ((160 + du, 160.0), (120 + dv, 120.0)):
            for joy in (-0.5, 0.5):  # either branch
                assert divided_force_axis(o, c, joy, 0.0, sigma, 1.2, -1.6) == pytest.approx(0.0, abs=1e-9)
        assert (du == 0.0 and dv == 0.0) == (sigma == 0.5)  # at the centre only at ½

    def test_only_the_papers_sigma_balances_at_the_centre(self):
        from hgtool.rig import Rig

        assert sigma_problem(Rig(), (160.0, 120.0)) is None
        rig = Rig().model_copy(update={"guidance": GuidanceCfg(sigma=0.35)})
        # 0.35 / 0.65 · 160 = 86 px: 74 px left of the centre; 0.35 / 0.65 · 120: 55 px above
        assert "74 px left of and 55 px above" in sigma_problem(rig, (160.0, 120.0))
        near = Rig().model_copy(update={"guidance": GuidanceCfg(sigma=0.505)})
        assert sigma_problem(near, (160.0, 120.0)) is None  # 3.2 px and 2.4 px off: inside '□'

    def test_a_session_with_such_a_sigma_says_so_once(self, tmp_path, caplog):
        from hgtool.rig import Rig
        from hgtool.session import RecordOptions, Session

        rig = Rig().model_copy(update={"guidance": GuidanceCfg(sigma=0.3)})
        with caplog.at_level("WARNING", logger="hgtool.trials"):
            for k in range(2):
                Session(rig, RecordOptions(out=tmp_path / f"{k}.mcap", trials=1, seed=1,
                                           command="hgtool test")).run()
        said = [r.getMessage() for r in caplog.records if "sigma = 0.3" in r.getMessage()]
        assert len(said) == 1 and "away from centring" in said[0]
