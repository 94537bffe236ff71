"""The rig file: one TOML file that describes a rig, validated key by key.

Every section has built-in defaults: those of the simulated rig, so that an empty file (or
none) is the simulated rig. A bad file is reported as one line naming the file, the key and
what was expected (see :func:`load_rig`, in :mod:`hgtool.rig_file`, re-exported here).
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

import tomli_w
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    field_validator,
    model_validator,
)

Byte = Annotated[int, Field(ge=0, le=255)]
Hue = Annotated[int, Field(ge=0, le=179)]  # OpenCV's 8-bit hue is 0..179
Sign = Annotated[float, Field(ge=-1.0, le=1.0)]
Metres = Annotated[float, Field(ge=-10.0, le=10.0)]
Degrees = Annotated[float, Field(ge=-360.0, le=360.0)]


class Section(BaseModel):
    # strict: a TOML string is never taken for a number; extra='forbid': typos are errors;
    # no NaN or infinity anywhere (TOML has both, and no rig value can be either).
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, allow_inf_nan=False)


class CameraCfg(Section):
    source: str = "sim"
    """"sim", a device index ("0"), a V4L2 node ("/dev/video0") or a video file."""
    width: int = Field(320, ge=16, le=4096)
    height: int = Field(240, ge=16, le=4096)
    fps: float = Field(30.0, gt=0, le=240)
    fov_diag_deg: float = Field(54.0, gt=10, lt=170)
    timeout_s: float = Field(1.0, gt=0, le=60)


class JoystickCfg(Section):
    device: str = "sim"
    """"sim", "auto" (find the force-feedback stick), "/dev/input/eventN", or "browser"
    (a person at the live view's page)."""
    axis_signs: list[Sign] = Field(default_factory=lambda: [1.0, 1.0], min_length=2, max_length=2)
    force_signs: list[Sign] = Field(default_factory=lambda: [1.0, 1.0], min_length=2, max_length=2)
    gain: float = Field(1.0, ge=0, le=1)
    autocenter_off: bool = True
    max_update_hz: float = Field(100.0, gt=0, le=1000)
    watchdog_ms: float = Field(100.0, gt=0, le=1000)
    start_button: str = "BTN_TRIGGER"
    """Starts a trial (or Enter on the terminal)."""
    abort_button: str = "BTN_THUMB"
    """Aborts the trial under way."""
    end_button: str = "BTN_BASE"
    """Ends the session."""
    deadman_button: str = "BTN_TRIGGER"
    """A live replay runs only while this is held ("" for none)."""


class JointCfg(Section):
    """One joint as the controller knows it (the P2OS ARMINFOpac fields)."""

    name: str
    center: Byte = 128
    ticks_per_90: int = Field(105, ge=1, le=255)
    min: Byte = 23
    max: Byte = 233
    speed_ms: int = Field(20, ge=1, le=127)
    sign: Literal[-1, 1] = 1
    # SSC-32 only: the servo's channel and its pulse-width calibration (µs)
    channel: int | None = Field(None, ge=0, le=31)
    us_center: int = Field(1500, ge=500, le=2500)
    us_per_90: float = Field(1000.0, gt=0, le=2000)
    us_min: int = Field(500, ge=500, le=2500)
    us_max: int = Field(2500, ge=500, le=2500)
    # Feetech only: the servo's bus id (default: its place in the list, from 1) and the
    # step at which the joint is at 0° (the servo's own limits are read from it)
    servo_id: int | None = Field(None, ge=0, le=253)
    steps_center: int = Field(2048, ge=0, le=4095)
    steps_min: int | None = Field(None, ge=0, le=4095)
    """Feetech: the range ``hgtool calibrate-arm`` saw the joint move through (commands stay
    inside it and inside the servo's own limits)."""
    steps_max: int | None = Field(None, ge=0, le=4095)

    @model_validator(mode="after")
    def _ordered(self) -> JointCfg:
        if not self.min <= self.center <= self.max:
            raise ValueError(f"expected min <= center <= max, got {self.min}, {self.center}, {self.max}")
        if not self.us_min < self.us_max:
            raise ValueError(f"expected us_min < us_max, got {self.us_min}, {self.us_max}")
        if self.steps_min is not None and self.steps_max is not None and \
                not self.steps_min < self.steps_max:
            raise ValueError(f"expected steps_min < steps_max, got {self.steps_min}, "
                             f"{self.steps_max}")
        if not self.us_min <= self.us_center <= self.us_max:
            raise ValueError(f"expected us_min <= us_center <= us_max, got {self.us_min}, "
                             f"{self.us_center}, {self.us_max}")
        return self


def _default_joints() -> list[JointCfg]:
    # Documented simulated values (no public default table exists): a symmetric ±90° range
    # on every joint, 105 ticks per 90° (0.857°/tick), one tick per 20 ms (43°/s). Joints
    # 1-3 count ticks against the angle, as ARIA and Player convert them.
    signs: tuple[Literal[-1, 1], ...] = (-1, -1, -1, 1, 1)
    joints = [JointCfg(name=f"j{i + 1}", sign=s) for i, s in enumerate(signs)]
    # The elbow folds further down than up (-130°..+50°), so that the camera can come
    # close to the base while it looks straight down.
    joints[2] = JointCfg(name="j3", sign=-1, center=81)
    return [*joints, JointCfg(name="gripper", min=40, max=200, center=120)]


CameraAxis = Literal["x", "-x", "y", "-y", "z", "-z"]


def _pioneer_dh() -> list[list[float]]:
    # the Pioneer Arm's standard DH table (Player's kinecalc lengths; see arm_model)
    return [[0.0, 0.0, 0.06875, 90.0], [0.0, 0.0, 0.16, 0.0], [90.0, 0.0, 0.0, 90.0],
            [0.0, 0.13775, 0.0, -90.0], [-90.0, 0.0, 0.11321, 0.0]]


def _pioneer_camera_axes() -> list[CameraAxis]:
    return ["z", "-y", "x"]  # image right = z5, image down = −y5, optical axis = x5


class KinematicsCfg(Section):
    """The arm's geometry (default: the Pioneer Arm's): everything that draws the arm, turns
    the stick into joint angles or places the simulated camera reads it from here."""

    dh: list[Annotated[list[Annotated[float, Field(ge=-360, le=360)]],
                       Field(min_length=4, max_length=4)]] = Field(
        default_factory=_pioneer_dh, min_length=5, max_length=5)
    """Standard DH, one row a joint: [θ offset (°), d (m), a (m), α (°)]."""
    links: list[str] = Field(default_factory=lambda: ["link1", "link2", "link3", "link4", "gripper"],
                             min_length=5, max_length=5)
    """The frames' names on /tf (the last is the gripper's)."""
    pitch_joints: list[Annotated[int, Field(ge=2, le=5)]] = Field(
        default_factory=lambda: [2, 3, 5], min_length=3, max_length=3)
    """The shoulder, elbow and wrist joints that fold the arm in its vertical plane."""
    roll_joint: int = Field(4, ge=2, le=5)
    """The joint that turns the gripper about its axis (held at 0 by the planar mapping)."""
    camera_axes: list[CameraAxis] = Field(default_factory=_pioneer_camera_axes,
                                          min_length=3, max_length=3)
    """The camera's x (image right), y (image down) and optical axis, in the last frame's axes."""

    @model_validator(mode="after")
    def _shape(self) -> KinematicsCfg:
        if sorted([*self.pitch_joints, self.roll_joint]) != [2, 3, 4, 5]:
            raise ValueError(f"pitch_joints and roll_joint expected to name joints 2-5 once each, "
                             f"got {self.pitch_joints} and {self.roll_joint}")
        if len({a.lstrip("-") for a in self.camera_axes}) != 3:
            raise ValueError(f"camera_axes expected three different axes, got {self.camera_axes}")
        from hgtool.arm_model import CameraMount
        from hgtool.geometry import kinematics

        # the planar mapping must be solvable for this arm (the camera's place on the
        # gripper does not change which way it looks)
        _ = CameraMount((0.0, 0.0, 0.0), kinematics(self)).planar
        return self


class ArmCfg(Section):
    protocol: Literal["sim", "p2os", "ssc32", "feetech"] = "sim"
    port: str = ""
    baud: Literal[9600, 19200, 38400, 57600, 115200, 1000000] = 9600
    """Bits per second, a whole number (9600.0 is refused: a TOML float is not a baud rate)."""
    joints: list[JointCfg] = Field(default_factory=_default_joints, min_length=6, max_length=6)
    home_deg: list[Degrees] = Field(
        # camera 0.34 m out, 0.25 m above the table, looking straight down (see arm_model)
        default_factory=lambda: [0.0, 15.8339, -69.1349, 0.0, -36.699],
        min_length=5,
        max_length=5,
    )
    camera_offset_m: list[Annotated[float, Field(ge=-0.5, le=0.5)]] = Field(
        # camera on top of the gripper: 3 cm behind its tip, 3.5 cm above the jaws' axis
        default_factory=lambda: [-0.03, 0.035, 0.0],
        min_length=3,
        max_length=3,
    )
    kinematics: KinematicsCfg = KinematicsCfg()
    at_exit: Literal["park", "stop", "home"] = "park"
    torque_at_exit: Literal["hold", "release"] = "hold"
    """Feetech: after the ending pose, keep the servos' torque on (hold) or release it (an
    SO-101 without torque falls under gravity)."""
    home_timeout_s: float = Field(5.0, gt=0, le=60)
    # P2OS connection timings (the controller's; unverified, hence configurable)
    init_wait_s: float = Field(0.7, ge=0, le=10)
    """ARM_INIT resets the controller; arm commands are ignored meanwhile."""
    power_wait_s: float = Field(2.0, ge=0, le=10)
    """After ARM_POWER on the arm shakes for a moment."""
    reply_timeout_s: float = Field(1.0, gt=0, le=30)
    """No reply (or status) for this long is an arm fault."""
    armpac_status_first: bool = True
    """ARMpac byte order: the manual's and Player's (status, then motion), or ARIA's."""

    @field_validator("baud", mode="before")
    @classmethod
    def _whole_baud(cls, value: Any) -> Any:
        if not isinstance(value, int) or isinstance(value, bool):
            raise ValueError(f"expected a whole number of bits per second, got {value!r}")
        return value

    @model_validator(mode="after")
    def _home_in_limits(self) -> ArmCfg:
        from hgtool.joints import limits_deg, servo_params

        for i, (deg, joint, params) in enumerate(zip(self.home_deg, self.joints,
                                                     servo_params(self), strict=False)):
            lo, hi = limits_deg(params)
            if not lo <= deg <= hi:
                raise ValueError(
                    f"home_deg[{i}] expected within {joint.name}'s limits "
                    f"[{lo:.1f}, {hi:.1f}], got {deg}"
                )
        return self


class VisionCfg(Section):
    # A saturated red-orange; when low hue > high hue the range wraps around 180 (reds).
    hsv_low: list[Byte] = Field(default_factory=lambda: [170, 120, 70], min_length=3, max_length=3)
    hsv_high: list[Byte] = Field(default_factory=lambda: [12, 255, 255], min_length=3, max_length=3)
    min_area_px: int = Field(20, ge=1, le=16_777_216)
    open_kernel_px: int = Field(3, ge=1, le=15)
    object_size_mm: list[Annotated[float, Field(gt=0, le=1000)]] = Field(
        default_factory=lambda: [25.0, 30.0], min_length=2, max_length=2
    )
    center_area_px: float = Field(10.0, gt=0, le=200)
    """Half the side of the '□' centre area (px): inside it the object counts as centred."""

    @model_validator(mode="after")
    def _hues(self) -> VisionCfg:
        for name in ("hsv_low", "hsv_high"):
            if getattr(self, name)[0] > 179:
                raise ValueError(f"{name}[0] (hue) expected 0..179, got {getattr(self, name)[0]}")
        return self


class GainPair(Section):
    """The paper's k_pc (positive) and k_nc (negative) coefficients for one category."""

    k_pc: float = Field(ge=0)
    k_nc: float = Field(le=0)


class GuidanceCfg(Section):
    sigma: float = Field(0.5, gt=0, lt=1)
    """The approach ratio σ; the paper used 0.5."""
    scale_per_px: float = Field(0.01, gt=0, le=1)
    """T_Cam→Joy's scale: force (fraction of the device's maximum) per pixel."""
    axis_signs: list[Sign] = Field(default_factory=lambda: [1.0, -1.0], min_length=2, max_length=2)
    """T_Cam→Joy's signs: image u → stick x (right), image v (down) → stick y (forward)."""
    rotation_deg: float = Field(0.0, ge=-180, le=180)
    far_sizes: float = Field(3.0, gt=0, le=100)
    """Offsets over this many object sizes are 'far'."""
    too_close_sizes: float = Field(1.0, gt=0, le=100)
    """Offsets under this many object sizes (but outside the centre area) are 'too close'."""
    coefficient_rule: Literal["approach", "literal"] = "approach"
    """k_pc at or beyond the waypoint along the approach (the same on either side of the
    centre), or as the paper's x_joy ≥ x_offset reads on the signed axes."""
    far: GainPair = GainPair(k_pc=0.6, k_nc=-0.9)
    near: GainPair = GainPair(k_pc=1.2, k_nc=-1.6)
    too_close: GainPair = GainPair(k_pc=0.8, k_nc=-1.0)
    min_force: float = Field(0.15, ge=0, le=1)
    """Smallest force the hand notices (fraction of maximum): smaller non-zero forces are raised to it."""
    max_force: float = Field(0.8, gt=0, le=1)
    waypoint_rate_hz: float = Field(3.0, gt=0, le=100)
    """How fast the waypoint (x_offset, y_offset) closes on its goal (1/time constant)."""
    waypoint_per_px: float = Field(0.012, gt=0, le=1)
    """Goal stick deflection per pixel of offset, for the waypoints."""

    @model_validator(mode="after")
    def _thresholds(self) -> GuidanceCfg:
        if self.too_close_sizes >= self.far_sizes:
            raise ValueError(
                f"too_close_sizes expected below far_sizes ({self.far_sizes}), "
                f"got {self.too_close_sizes}"
            )
        return self


def triple(values: list[int]) -> tuple[int, int, int]:
    """A colour or HSV bound of the rig file (validated to three values) as a 3-tuple."""
    a, b, c = values
    return (a, b, c)


StickAxis = Literal["x", "y", "twist", "throttle"]


def _default_joint_axes() -> dict[StickAxis, int]:
    return {"x": 1, "y": 2}


class MappingCfg(Section):
    mode: Literal["planar", "joint"] = "planar"
    deadzone: float = Field(0.06, ge=0, lt=1)
    yaw_rate_deg_s: float = Field(16.0, gt=0, le=180)
    reach_rate_m_s: float = Field(0.08, gt=0, le=1)
    reach_min_m: float = Field(0.27, gt=0, le=10)
    reach_max_m: float = Field(0.385, gt=0, le=10)
    joint_axes: dict[StickAxis, Annotated[int, Field(ge=1, le=5)]] = Field(
        default_factory=_default_joint_axes)
    joint_rate_deg_s: float = Field(30.0, gt=0, le=180)

    @model_validator(mode="after")
    def _reach(self) -> MappingCfg:
        if self.reach_min_m >= self.reach_max_m:
            raise ValueError(
                f"reach_min_m expected below reach_max_m ({self.reach_max_m}), got {self.reach_min_m}"
            )
        return self


class PlaceCfg(Section):
    """Where the object lies on the table, in the arm's base frame."""

    x_m: Metres
    y_m: Metres
    yaw_deg: Degrees = 0.0


def _default_places() -> list[PlaceCfg]:
    # Five places in view at the home pose (whose view centre is at x = 0.34 m, y = 0),
    # off centre at different distances and in different directions.
    return [
        PlaceCfg(x_m=0.375, y_m=-0.045, yaw_deg=10.0),
        PlaceCfg(x_m=0.310, y_m=0.055, yaw_deg=-20.0),
        PlaceCfg(x_m=0.372, y_m=0.040, yaw_deg=35.0),
        PlaceCfg(x_m=0.300, y_m=-0.030, yaw_deg=0.0),
        PlaceCfg(x_m=0.345, y_m=0.065, yaw_deg=60.0),
    ]


class TrialsCfg(Section):
    hold_s: float = Field(0.1, ge=0, le=10)
    settle_s: float = Field(0.5, ge=0, le=10)
    """After the object is centred, the trial goes on this long, so that a demonstration
    shows the person coming to rest on the target (which a learned model must copy to
    stop there). The time to centre is not changed by it."""
    timeout_s: float = Field(10.0, gt=0, le=600)
    home_tolerance_deg: float = Field(1.0, gt=0, le=20)
    place_margin_px: float = Field(30.0, ge=0, le=200)
    """Drawn places keep the whole object this far inside the image at the start."""
    places: list[PlaceCfg] = Field(default_factory=_default_places, min_length=1, max_length=10_000)

    @model_validator(mode="after")
    def _hold_in_time(self) -> TrialsCfg:
        if self.hold_s >= self.timeout_s:
            raise ValueError(f"hold_s expected below timeout_s ({self.timeout_s}), got {self.hold_s}")
        return self


class OperatorCfg(Section):
    """The simulated person. docs/operator-model.md says where each default comes from."""

    reaction_s: float = Field(0.2, ge=0, le=2)
    """Visual reaction time: the person acts on what they saw this long ago."""
    haptic_reaction_s: float = Field(0.13, ge=0, le=2)
    """The same for what they feel: touch is answered sooner than sight."""
    perception_noise_px: float = Field(2.0, ge=0, le=50)
    decision_s: float = Field(1.8225, ge=0, le=30)
    """With no evidence of which way to push, the person tries a guess after this long (fitted)."""
    decision_jitter: float = Field(0.2, ge=0, le=1)
    practice_rate: float = Field(0.0448, ge=0, le=1)
    """How far one trial's conclusion moves the next trial's starting belief and trust (fitted)."""
    prior_belief: float = Field(0.0, ge=-1, le=1)
    """A newcomer's belief that pushing toward the object brings it to the centre (0: no idea)."""
    evidence_px: float = Field(15.0, gt=0, le=500)
    """Object motion in the view (px) that takes the person from unsure to sure."""
    tentative: float = Field(0.4, ge=0, le=1)
    """Share of the full gain with which an unsure person pushes."""
    force_trust: float = Field(0.5, ge=0, le=1)
    """How far a newcomer believes what an unfamiliar force says."""
    force_decision_s: float = Field(0.4, gt=0, le=10)
    """A fully trusted, clearly felt force decides the direction in this long (a choice reaction)."""
    force_direction: float = Field(0.1, gt=0, le=1)
    """A force component (of the maximum) whose sign is felt clearly."""
    visual_gain: float = Field(1.1, gt=0, le=20)
    """Stick deflection per 100 px of seen offset, when sure."""
    max_deflection: float = Field(0.75, gt=0, le=1)
    min_push: float = Field(0.15, ge=0, le=1)
    """The least deflection a person gives while the object looks off centre: a nudge past
    the stick's deadzone (they feel when nothing moves)."""
    settle_px: float = Field(6.0, ge=0, le=100)
    mass: float = Field(0.02, gt=0, le=10)
    hand_stiffness: float = Field(2.0, gt=0, le=1000)
    damping: float = Field(0.3, ge=0, le=100)
    force_gain: float = Field(1.0, ge=0, le=100)
    motor_noise: float = Field(0.03, ge=0, le=1)


class BaselineCfg(Section):
    """The hand-written controller that every learned figure is read against: the object's
    pixel offset, proportionally, as a stick deflection through the rig's teleoperation
    mapping (a visual servo). Fixed here, never tuned on the places it is tested at."""

    gain: float = Field(1.5, gt=0, le=20)
    """Stick deflection per 100 px of offset (x right for u, y forward for −v)."""
    max_deflection: float = Field(1.0, gt=0, le=1)


class ReplayCfg(Section):
    """The live gates of a learned model (see ``hgtool replay --help``)."""

    max_joint_rate_deg_s: float = Field(90.0, gt=0, le=720)
    """A model step that would move any joint faster than this is a fault: about twice
    the fastest joint a person's full stick commands through the mapping (46°/s on the
    simulated rig's elbow), so that a sane model never meets it and a broken one cannot
    swing the arm."""


class GraspCfg(Section):
    """``--task grasp``: the jaws' geometry and the grasp's rules (hgtool/sim/grasp.py and
    docs/grasp.md say what each does), and the rates the stick drives the extra axes at."""

    open_width_m: float = Field(0.054, gt=0, le=0.5)
    """The gap between the fingers when open (the Pioneer gripper's inner opening)."""
    finger_width_m: float = Field(0.025, gt=0, le=0.2)
    finger_thickness_m: float = Field(0.008, gt=0, le=0.05)
    min_depth_m: float = Field(0.004, gt=0, le=0.1)
    """The tips must be this far below the object's top to grip it."""
    max_yaw_error_deg: float = Field(15.0, gt=0, le=45)
    """Jaws further off square to the object's faces than this: it rolls out (a miss)."""
    weak_yaw_deg: float = Field(8.0, ge=0, le=45)
    weak_depth_m: float = Field(0.006, ge=0, le=0.1)
    slip_per_s: float = Field(0.5, ge=0, le=100)
    """A weak grip (off square over weak_yaw_deg, or shallower than weak_depth_m) lets the
    object fall with this probability per second it is off the table."""
    lift_m: float = Field(0.05, gt=0, le=1)
    lift_hold_s: float = Field(1.0, ge=0, le=30)
    push_turn_deg: float = Field(10.0, ge=0, le=90)
    """A finger that comes down on the object slides it clear and turns it up to this."""
    height_rate_m_s: float = Field(0.04, gt=0, le=1)
    """Full throttle raises or lowers the camera this fast."""
    roll_rate_deg_s: float = Field(45.0, gt=0, le=360)
    """Full twist turns the jaws this fast."""
    grip_rate_s: float = Field(0.5, gt=0, le=10)
    """The jaws open or close fully in this long."""
    clearance_m: float = Field(0.001, ge=0, le=0.1)
    """The lowest the fingertips go: this far over the table."""
    grip_button: str = "BTN_TOP"
    """Each press closes the jaws, or opens them."""
    timeout_s: float = Field(40.0, gt=0, le=600)
    """A grasp trial not lifted by then times out."""


class DistractorCfg(Section):
    """Another object on the simulated table: somewhere, some size, some colour."""

    x_m: Metres
    y_m: Metres
    yaw_deg: Degrees = 0.0
    size_mm: list[Annotated[float, Field(gt=0, le=1000)]] = Field(min_length=2, max_length=2)
    bgr: list[Byte] = Field(min_length=3, max_length=3)


class SimCfg(Section):
    table_z_m: float = Field(-0.40, ge=-10, le=0)
    """The table's height in the arm's base frame (the detector also takes from it how far
    below the camera the object lies)."""
    table_bgr: list[Byte] = Field(default_factory=lambda: [150, 158, 166], min_length=3, max_length=3)
    object_bgr: list[Byte] = Field(default_factory=lambda: [40, 70, 225], min_length=3, max_length=3)
    noise_std: float = Field(3.0, ge=0, le=50)
    # a scene that is not easy (all seeded; none of it by default)
    distractors: list[DistractorCfg] = Field(default_factory=list, max_length=50)
    table_texture: float = Field(0.0, ge=0, le=100)
    """Grey levels of a fixed, blotchy texture on the table (0: uniform)."""
    light_drift: float = Field(0.0, ge=0, le=0.5)
    """The light's level swings by this fraction over ``drift_period_s``."""
    white_balance_drift: float = Field(0.0, ge=0, le=0.5)
    """Each colour channel's gain swings by this fraction, out of step with the others."""
    drift_period_s: float = Field(60.0, gt=0, le=3600)


class Rig(Section):
    name: str = "simulated rig"
    camera: CameraCfg = CameraCfg()
    joystick: JoystickCfg = JoystickCfg()
    arm: ArmCfg = ArmCfg()
    vision: VisionCfg = VisionCfg()
    guidance: GuidanceCfg = GuidanceCfg()
    mapping: MappingCfg = MappingCfg()
    trials: TrialsCfg = TrialsCfg()
    operator: OperatorCfg = OperatorCfg()
    baseline: BaselineCfg = BaselineCfg()
    replay: ReplayCfg = ReplayCfg()
    sim: SimCfg = SimCfg()
    grasp: GraspCfg = GraspCfg()

    def to_toml(self) -> str:
        return tomli_w.dumps(self.model_dump(mode="json", exclude_none=True))  # TOML has no null


# reading a rig file, and its one-line errors (a module of its own; the names stay here)
from hgtool.rig_file import describe_error as describe_error  # noqa: E402
from hgtool.rig_file import load_rig as load_rig  # noqa: E402
from hgtool.rig_file import parse_rig as parse_rig  # noqa: E402
