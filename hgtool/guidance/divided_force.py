"""Divided force guidance (paper, section II.A): the object's offset becomes a stick force.

The paper's equations, per axis (shown for x; y is the same with y's symbols)::

    F_x = k_pc · T((1 − σ)·x_o − σ·x_center)     if x_joy ≥ x_offset
    F_x = k_nc · T(σ·x_center − (1 − σ)·x_o)     if x_joy < x_offset

with P_O^C = (x_o, y_o) the object in the image, P_Center^C = (x_center, y_center) the
image centre, σ the approach ratio (0 < σ < 1), k_pc > 0 and k_nc < 0 the positive and
negative coefficients, (x_joy, y_joy) the stick position, (x_offset, y_offset) the
changing waypoint, and T = T_Cam→Joy.

Where the paper is ambiguous, hgtool chooses (and the rig file can change):

- Camera units are pixels with the origin at the image's top-left corner, as the image
  gives them. At the paper's σ = 0.5 each branch is ±k·T(½(x_o − x_center)): the force
  points from the image centre toward the object. Other σ move the balance point to
  x_o = σ/(1 − σ)·x_center.
- k_nc is negative, as "positive and negative coefficients" says, so both branches pull
  the same way and only their strength differs: k_pc while the stick is at or beyond the
  waypoint, |k_nc| while it is short of it.
- *At or beyond* is measured along the direction of the approach (``coefficient_rule =
  "approach"``, the default): on each axis, x_joy ≥ x_offset when the object lies on that
  axis's positive side and x_joy ≤ x_offset when it lies on the negative side. So the
  same offset to the left or to the right, with the stick as far short of the waypoint,
  gets the same coefficient and a mirrored force. Read literally (``"literal"``), the
  comparison x_joy ≥ x_offset is made on the signed axes whichever side the object is
  on: short of the waypoint on the right is k_nc, on the left k_pc, so the force is
  stronger on one side than on the other for no reason the paper gives.
- Each coefficient pair is chosen by the distance category, in units of the object's own
  size in the image (which makes the force independent of object size and distance):
  ``far`` beyond ``far_sizes``, ``too_close`` within ``too_close_sizes`` (yet outside the
  centre area), ``near`` between.
- T_Cam→Joy is linear: ``scale_per_px · R(rotation) · diag(axis_signs)``. The default
  signs send image right to stick right and image up to stick forward: the direction the
  stick must go to bring the camera over the object.
- The waypoint starts at the stick's rest position each trial and closes, at
  ``waypoint_rate_hz``, on the deflection that would move the arm toward the object
  (``waypoint_per_px`` per pixel of offset, through the same T): the step-by-step
  approach of the paper's changing offset.
- A non-zero force weaker than ``min_force`` is raised to it (same direction), so that the
  small forces near the goal are felt; forces are capped at ``max_force``. Inside the
  centre area '□' the force is zero, and when the object is not found there is no force.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hgtool.geometry import rig_intrinsics
from hgtool.guidance.vision import Target
from hgtool.rig import GainPair, GuidanceCfg, Rig

CATEGORIES = ("far", "near", "too_close", "centered", "none")


def balance_offset(sigma: float, center: tuple[float, float]) -> tuple[float, float]:
    """Where the equations balance, as an offset from the image centre (px, u right, v
    down): (1 − σ)·x_o = σ·x_center, so x_o = σ/(1 − σ)·x_center, an offset of
    x_center·(2σ − 1)/(1 − σ) per axis. Zero only at σ = ½, the paper's value; the paper's
    "centered ... this force is effectively set to zero" holds there alone."""
    k = (2.0 * sigma - 1.0) / (1.0 - sigma)
    return (center[0] * k, center[1] * k)


def sigma_problem(rig: Rig, image_center: tuple[float, float]) -> str | None:
    """Why the rig's σ would have the divided force pull the stick away from centring (its
    balance point outside the centre area '□' about ``image_center``), or None."""
    du, dv = balance_offset(rig.guidance.sigma, image_center)
    if max(abs(du), abs(dv)) <= rig.vision.center_area_px:
        return None
    return (f"[guidance] sigma = {rig.guidance.sigma:g}: the paper's equations (in pixels from "
            f"the image's corner) then balance the force {abs(du):.0f} px "
            f"{'right' if du > 0 else 'left'} of and {abs(dv):.0f} px "
            f"{'below' if dv > 0 else 'above'} the image centre, outside '□', so it pulls "
            "the stick away from centring; only 0.5, the paper's value, balances it there")


def beyond(joy: float, offset: float, approach: float = 1.0) -> bool:
    """Whether the stick is at or beyond the waypoint along ``approach`` (its sign: the
    direction in which the stick must go toward the object on this axis; +1 is the
    paper's literal x_joy ≥ x_offset; 0: no approach on this axis, so nowhere to fall short)."""
    return approach == 0 or (joy - offset) * (-1.0 if approach < 0 else 1.0) >= 0


def divided_force_axis(o: float, center: float, joy: float, offset: float, sigma: float,
                       k_pc: float, k_nc: float, approach: float = 1.0) -> float:
    """One axis of the paper's equations before T_Cam→Joy: k_pc·((1−σ)·o − σ·c) at or
    beyond the waypoint (see :func:`beyond`), k_nc·(σ·c − (1−σ)·o) short of it."""
    if beyond(joy, offset, approach):
        return k_pc * ((1.0 - sigma) * o - sigma * center)
    return k_nc * (sigma * center - (1.0 - sigma) * o)


@dataclass(frozen=True)
class CamToJoy:
    """T_Cam→Joy: scale · R(rotation) · diag(signs)."""

    scale: float
    signs: tuple[float, float]
    rotation_rad: float = 0.0

    def direction(self, a: float, b: float) -> tuple[float, float]:
        """R · diag(signs) · (a, b), without the scale."""
        a, b = a * self.signs[0], b * self.signs[1]
        c, s = math.cos(self.rotation_rad), math.sin(self.rotation_rad)
        return (c * a - s * b, s * a + c * b)

    def __call__(self, a: float, b: float) -> tuple[float, float]:
        x, y = self.direction(a, b)
        return (self.scale * x, self.scale * y)


def category(target: Target, center_area_px: float, far_sizes: float,
             too_close_sizes: float) -> str:
    """far / near / too_close by the offset in object sizes; centered inside '□'; none if unseen."""
    if not target.detected:
        return "none"
    if target.inside(center_area_px):
        return "centered"
    distance = math.hypot(target.offset_u, target.offset_v) / max(target.size_px, 1.0)
    if distance > far_sizes:
        return "far"
    if distance < too_close_sizes:
        return "too_close"
    return "near"


def shape_force(fx: float, fy: float, min_force: float, max_force: float) -> tuple[float, float]:
    """Raise a non-zero force to at least ``min_force`` and cap it at ``max_force`` (its direction kept)."""
    magnitude = math.hypot(fx, fy)
    if magnitude == 0.0:
        return (0.0, 0.0)
    target = min(max(magnitude, min_force), max_force)
    return (fx * target / magnitude, fy * target / magnitude)


@dataclass(frozen=True)
class GuidanceForce:
    """What the guidance asks of the stick in one frame (forces in −1..1 of the device's maximum)."""

    enabled: bool
    fx: float
    fy: float
    category: str  # one of CATEGORIES: how far the object is (see category())
    # the divided force's own; another law (hgtool.guidance.law) may leave them
    k: tuple[float, float] = (0.0, 0.0)  # the coefficient used on each axis (k_pc or k_nc)
    waypoint: tuple[float, float] = (0.0, 0.0)
    sigma: float = 0.0

    @property
    def magnitude(self) -> float:
        return math.hypot(self.fx, self.fy)


class DividedForceGuidance:
    """The guidance force frame by frame: the equations plus the waypoint that moves."""

    @classmethod
    def for_rig(cls, rig: Rig) -> DividedForceGuidance:
        """The guidance the rig file's ``[guidance]`` describes, about its camera's centre."""
        return cls(rig.guidance, rig_intrinsics(rig).center, rig.vision.center_area_px)

    def __init__(self, cfg: GuidanceCfg, image_center: tuple[float, float],
                 center_area_px: float) -> None:
        self.cfg = cfg
        self.center = image_center
        self.center_area_px = center_area_px
        self.t = CamToJoy(cfg.scale_per_px, (cfg.axis_signs[0], cfg.axis_signs[1]),
                          math.radians(cfg.rotation_deg))
        self.waypoint = (0.0, 0.0)

    def reset(self, rest: tuple[float, float] = (0.0, 0.0)) -> None:
        """A new trial: the waypoint starts where the stick rests."""
        self.waypoint = rest

    def gains(self, cat: str) -> GainPair:
        return {"far": self.cfg.far, "near": self.cfg.near}.get(cat, self.cfg.too_close)

    def _advance_waypoint(self, target: Target, dt: float) -> None:
        gx, gy = self.t.direction(target.offset_u, target.offset_v)
        g = self.cfg.waypoint_per_px
        goal = (max(-1.0, min(1.0, gx * g)), max(-1.0, min(1.0, gy * g)))
        alpha = 1.0 - math.exp(-self.cfg.waypoint_rate_hz * dt)
        wx, wy = self.waypoint
        self.waypoint = (wx + alpha * (goal[0] - wx), wy + alpha * (goal[1] - wy))

    def step(self, target: Target, joy: tuple[float, float], dt: float,
             enabled: bool = True) -> GuidanceForce:
        cfg = self.cfg
        cat = category(target, self.center_area_px, cfg.far_sizes, cfg.too_close_sizes)
        if cat in ("none", "centered"):
            if cat == "centered":
                self.waypoint = (0.0, 0.0)  # the goal reached: the stick may rest
            return GuidanceForce(enabled, 0.0, 0.0, cat, (0.0, 0.0), self.waypoint, cfg.sigma)
        self._advance_waypoint(target, dt)
        gains = self.gains(cat)
        (jx, jy), (wx, wy) = joy, self.waypoint
        # the approach in stick space: where the stick must go to bring the camera over it
        ax, ay = self.t.direction(target.offset_u, target.offset_v) \
            if cfg.coefficient_rule == "approach" else (1.0, 1.0)
        ex = divided_force_axis(target.u, self.center[0], jx, wx, cfg.sigma, gains.k_pc,
                                gains.k_nc, ax)
        ey = divided_force_axis(target.v, self.center[1], jy, wy, cfg.sigma, gains.k_pc,
                                gains.k_nc, ay)
        kx = gains.k_pc if beyond(jx, wx, ax) else gains.k_nc
        ky = gains.k_pc if beyond(jy, wy, ay) else gains.k_nc
        fx, fy = shape_force(*self.t(ex, ey), cfg.min_force, cfg.max_force)
        if not enabled:
            fx = fy = 0.0
        return GuidanceForce(enabled, fx, fy, cat, (kx, ky), self.waypoint, cfg.sigma)
