"""The rig file: one TOML file that describes a rig, validated key by key.

Every section has built-in defaults: those of the simulated rig, so that an empty file (or
none) is the simulated rig. A bad file is reported as one line naming the file, the key and
what was expected (see :func:`load_rig`, in :mod:`hgtool.rig_file`, re-exported here).
"""

from __future__ import annotations

from typing import Annotated, Literal

import tomli_w
from pydantic import Field, model_validator

# the sections and types that live in modules of their own, re-exported: a rig is read
# from ``hgtool.rig`` alone
from hgtool.rig_arm import ArmCfg as ArmCfg
from hgtool.rig_arm import CameraAxis as CameraAxis
from hgtool.rig_arm import JointCfg as JointCfg
from hgtool.rig_arm import KinematicsCfg as KinematicsCfg
from hgtool.rig_base import Byte as Byte
from hgtool.rig_base import Degrees as Degrees
from hgtool.rig_base import Hue as Hue
from hgtool.rig_base import Metres as Metres
from hgtool.rig_base import Section as Section
from hgtool.rig_base import Sign as Sign
from hgtool.rig_base import triple as triple
from hgtool.rig_sim import DistractorCfg as DistractorCfg
from hgtool.rig_sim import GraspCfg as GraspCfg
from hgtool.rig_sim import OperatorCfg as OperatorCfg
from hgtool.rig_sim import SimCfg as SimCfg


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
    """The approach ratio σ; the paper used 0.5. Read as the paper writes the equations
    (pixels from the image's corner), any other value moves the force's balance point off
    the image centre (hgtool warns when it leaves '□'): see divided_force.balance_offset."""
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
    keep_camera_down: bool = True
    """A centring model's poses are put back on the planar mapping's plane: the camera
    looking straight down, its reach within ``[mapping] reach_min_m..reach_max_m``, as
    the person's stick keeps it (see PolicyController's ``plane``)."""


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
