"""The rig file's ``[arm]``: the joints as the arm's controller counts them, the arm's
geometry (``[arm.kinematics]``), and how it connects and ends."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import Field, field_validator, model_validator

from hgtool.rig_base import Byte, Degrees, Section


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
    gripper_torque_limit: float | None = Field(0.5, gt=0, le=1)
    """Feetech: the gripper servo's torque cap while torque is on, a share of its most (the
    RAM Torque_Limit, 0-1000 for 0-100 % (unverified), written before torque goes on and
    read back; the servo's own EEPROM limit returns at its next power-up). 0.5, as LeRobot
    caps the SO-101's gripper: jaws closed on an object otherwise stall at full current.
    None leaves the servo's own. The Pioneer's and SSC-32's hobby servos have no such
    register."""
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
