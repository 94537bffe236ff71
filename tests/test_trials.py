"""The trial protocol: the plan, drawn places, and when a trial is over."""

import math

import pytest

from hgtool.arm_model import camera_pose
from hgtool.errors import BadInput
from hgtool.geometry import home_rad, rig_intrinsics, rig_limits, rig_mount
from hgtool.guidance.vision import NOT_FOUND, Target
from hgtool.rig import Rig
from hgtool.trials import TrialJudge, judge, plan_trials, resolve_places


def at(du: float, dv: float) -> Target:
    return Target(True, 160 + du, 120 + dv, du, dv, 20, 20, 400)


def test_plan_rotates_places_and_alternates_guidance():
    plan = plan_trials(6, 5, "alternate")
    assert [p.place for p in plan] == [0, 1, 2, 3, 4, 0]
    assert [p.guided for p in plan] == [True, False, True, False, True, False]
    assert all(p.guided for p in plan_trials(3, 5, "on"))
    assert not any(p.guided for p in plan_trials(3, 5, "off"))


def test_time_to_centre_is_the_start_of_the_final_stay():
    clock = TrialJudge(10.0, hold_s=0.1, timeout_s=10.0)
    clock.start(100.0)
    frames = [(100.0, at(50, 0)), (100.5, at(5, 0)),  # enters...
              (100.55, at(30, 0)),                     # ...leaves before the hold
              (101.0, at(3, 3)), (101.05, at(2, 2))]
    for t, tg in frames:
        assert clock.update(t, tg) is None
    assert clock.update(101.1, at(1, 1)) == "centered"
    assert clock.time_to_center_ms == pytest.approx(1000.0)
    # it first got there at 100.5: the half second after is the overshoot
    assert clock.time_to_reach_ms == pytest.approx(500.0)
    clock.start(200.0)
    assert math.isnan(clock.time_to_reach_ms)


def test_losing_the_object_breaks_the_stay_and_timeout_ends():
    clock = TrialJudge(10.0, hold_s=0.1, timeout_s=2.0)
    clock.start(0.0)
    clock.update(0.5, at(0, 0))
    clock.update(0.55, NOT_FOUND)
    assert clock.stay_start is None
    assert clock.update(2.0, at(40, 0)) == "timeout"
    assert math.isnan(clock.time_to_center_ms)


def test_a_trial_succeeds_only_if_still_centred_over_its_last_half_second():
    t = [k / 30 for k in range(60)]  # 2 s at 30 fps
    approach = [(max(0.0, 60 - 3 * k), 0.0) for k in range(60)]  # inside '□' from frame 17
    ok = judge(t, approach, 10.0, hold_s=0.1, last_s=0.5)
    assert ok.held and ok.reached
    # reached at frame 17 (the first inside), the stay lasting hold_s from there
    assert ok.time_to_center_ms == pytest.approx(1000 * 17 / 30)
    drifted = [*approach[:50], *[(12.0, 0.0)] * 10]  # out again in the last 0.33 s
    j = judge(t, drifted, 10.0, hold_s=0.1, last_s=0.5)
    assert j.reached and not j.held
    lost = [*approach[:55], *[(math.nan, math.nan)] * 5]  # out of view: not centred
    assert not judge(t, lost, 10.0, hold_s=0.1, last_s=0.5).held
    passing = [(60 - 3 * k, 0.0) for k in range(60)]  # through '□' in less than hold_s? no:
    # 7 frames (0.23 s) inside on the way past: reached, not held
    p = judge(t, passing, 10.0, hold_s=0.1, last_s=0.5)
    assert p.reached and not p.held
    never = judge(t, [(40.0, 0.0)] * 60, 10.0, hold_s=0.1, last_s=0.5)
    assert not never.reached and math.isnan(never.time_to_center_ms)


def test_drawn_places_are_seeded_in_view_and_reachable():
    rig = Rig()
    intr, mount, limits = rig_intrinsics(rig), rig_mount(rig), rig_limits(rig)
    a = resolve_places(rig, 20, 7, intr, mount, limits)
    b = resolve_places(rig, 20, 7, intr, mount, limits)
    c = resolve_places(rig, 20, 8, intr, mount, limits)
    assert a == b and a != c
    assert a[:5] == list(rig.trials.places)
    assert len(a) == 20 and len(set((p.x_m, p.y_m) for p in a)) == 20
    import numpy as np

    from hgtool.pinhole import to_camera

    pose = camera_pose(home_rad(rig), mount)
    for p in a[5:]:
        cam = to_camera(np.array([[p.x_m, p.y_m, rig.sim.table_z_m]]), pose)
        u, v = intr.project(cam)[0]
        assert 30 - 1e-6 <= u <= 290 + 1e-6 and 30 - 1e-6 <= v <= 210 + 1e-6
        assert math.hypot(u - 160, v - 120) >= 30


def test_drawn_places_spread_over_the_view():
    # farthest-first: no two recorded places as close as independent draws put some
    rig = Rig()
    intr, mount, limits = rig_intrinsics(rig), rig_mount(rig), rig_limits(rig)
    pose = camera_pose(home_rad(rig), mount)
    import numpy as np

    from hgtool.pinhole import to_camera

    def closest_pair_px(places):
        uv = np.array([intr.project(to_camera(np.array([[p.x_m, p.y_m, rig.sim.table_z_m]]), pose))[0]
                       for p in places])
        gaps = np.hypot(*(uv[:, None] - uv[None]).transpose(2, 0, 1))
        return gaps[np.triu_indices(len(uv), 1)].min()

    for seed in range(3):
        spread = resolve_places(rig, 20, seed, intr, mount, limits)
        uniform = resolve_places(rig, 20, seed, intr, mount, limits, spread=False)
        assert spread[:5] == uniform[:5] == list(rig.trials.places)
        assert closest_pair_px(spread) > 25 > closest_pair_px(uniform)


def test_fewer_places_than_the_rig_has():
    rig = Rig()
    places = resolve_places(rig, 2, 0, rig_intrinsics(rig), rig_mount(rig), rig_limits(rig))
    assert places == list(rig.trials.places[:2])
    with pytest.raises(BadInput):
        resolve_places(rig, 0, 0, rig_intrinsics(rig), rig_mount(rig), rig_limits(rig))


def test_a_place_nobody_can_centre_is_named_and_warned_of(caplog, monkeypatch):
    from hgtool import trials
    from hgtool.rig import PlaceCfg
    from hgtool.trials import place_problem

    monkeypatch.setattr(trials, "_WARNED", set())

    rig = Rig()
    geo = rig_intrinsics(rig), rig_mount(rig), rig_limits(rig)
    assert all(place_problem(p, rig, *geo) is None for p in resolve_places(rig, 20, 3, *geo))
    assert "view" in place_problem(PlaceCfg(x_m=5.0, y_m=5.0), rig, *geo)
    assert "reach" in place_problem(PlaceCfg(x_m=0.4, y_m=-0.06), rig, *geo)  # in view
    bad = rig.model_copy(update={"trials": rig.trials.model_copy(
        update={"places": [rig.trials.places[0], PlaceCfg(x_m=0.2, y_m=0.0)]})})
    with caplog.at_level("WARNING", logger="hgtool.trials"):
        resolve_places(bad, None, 0, *geo)
        resolve_places(bad, None, 1, *geo)  # a study's next session: said once is enough
    [record] = caplog.records
    assert record.getMessage().startswith("[trials] places[1] (0.200, 0.000 m): not in the "
                                          "camera's view")


@pytest.mark.parametrize("xy, held", [((0.4, -0.06), False), ((0.38, -0.05), True)])
def test_the_warning_is_true_the_visual_servo_fails_only_there(xy, held, tmp_path, caplog,
                                                               monkeypatch):
    from hgtool import trials
    from hgtool.replay import dry_run

    monkeypatch.setattr(trials, "_WARNED", set())

    with caplog.at_level("WARNING", logger="hgtool.trials"):
        res = dry_run(None, Rig(), tmp_path / "r.mcap", place=xy, steps=120,
                      controller="visual-servo")
    assert res.trials[0].centered is held
    assert bool(caplog.records) is not held
