"""The force-feedback joystick through Linux's evdev (python-evdev): axes in, force out.

- Finding it: the SideWinder Force Feedback 2 (USB 045e:001b) by id or name, else the first
  device with EV_FF and FF_CONSTANT, or a given ``/dev/input/eventN``.
- Axes normalised with each axis's ``absinfo`` (min/max to −1..1; ``flat`` is the
  deadzone); x right, y forward after the rig file's ``axis_signs``; buttons by name.
- The guidance force is **one FF_CONSTANT effect updated in place**: uploaded once, its id
  kept (before python-evdev 2.0 the id is not written back into the effect, and every
  upload without it would allocate a new effect until ENOSPC), then re-uploaded with the
  same id and type. Direction and level follow the kernel's convention (direction u16:
  0x0000 down, 0x4000 left, 0x8000 up, 0xC000 right; level 0..0x7FFF), with per-axis signs
  from the rig file (``hgtool fftest`` finds them).
- Updates only when the force changed, and at most ``max_update_hz`` (the USB control
  queue overflows otherwise); a watchdog zeroes the force when the loop has not updated it
  for ``watchdog_ms``; FF_AUTOCENTER off while guiding, FF_GAIN from the rig file; the
  effect is stopped and erased on every exit.
"""

from __future__ import annotations

import contextlib
import errno
import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from hgtool.drivers.base import Device, JoystickState, deadzone
from hgtool.errors import JoystickFault, RunFault
from hgtool.rig import JoystickCfg

log = logging.getLogger(__name__)

SIDEWINDER_FF2 = (0x045E, 0x001B)
REPLAY_INFINITE = 0xFFFF  # "length 0xFFFF = infinite on current kernels"
LEVEL_MAX = 0x7FFF
AUTOCENTER_FULL = 0xFFFF
WATCHDOG_POLL_S = 0.005


def force_to_effect(fx: float, fy: float) -> tuple[int, int]:
    """(direction u16, level) of the force (fx right, fy forward), kernel convention:
    direction angle from 'down' through 'left' (0x4000), 'up' (0x8000), 'right' (0xC000)."""
    magnitude = min(1.0, math.hypot(fx, fy))
    if magnitude == 0.0:
        return (0, 0)
    angle = math.atan2(-fx, -fy) % (2 * math.pi)  # down (0, −1) → 0, left (−1, 0) → 90°
    return (round(angle / (2 * math.pi) * 0x10000) & 0xFFFF, round(magnitude * LEVEL_MAX))


@dataclass(frozen=True)
class AxisMap:
    """A raw axis to −1..1 from its absinfo; within ``flat`` of the centre it reads 0."""

    min: int
    max: int
    flat: int
    sign: float = 1.0

    def __call__(self, raw: int) -> float:
        half = max((self.max - self.min) / 2, 1e-9)
        value = max(-1.0, min(1.0, (raw - (self.min + self.max) / 2) / half))
        # the flat zone is a deadzone like the mapping's: zero inside, rescaled beyond
        return self.sign * deadzone(value, min(self.flat / half, 0.999))


def _ecodes() -> Any:
    from evdev import ecodes

    return ecodes


def find_device(spec: str) -> Any:
    """The stick: a device path, or ``auto``: a SideWinder FF2 first, then any device with
    a directed force (FF_CONSTANT), then a gamepad that can rumble, then any stick."""
    try:
        import evdev
    except ImportError:
        raise JoystickFault("joystick: python-evdev is not available (it needs Linux)") from None
    ecodes = evdev.ecodes
    if spec != "auto":
        try:
            return evdev.InputDevice(spec)
        except OSError as exc:
            raise JoystickFault(f"joystick: cannot open {spec}: {exc.strerror}") from None
    ranked: list[tuple[int, Any]] = []  # 0: a directed force, 1: rumble, 2: a stick only
    for path in evdev.list_devices():
        try:
            dev = evdev.InputDevice(path)
        except OSError:
            continue
        caps = dev.capabilities()
        effects = caps.get(ecodes.EV_FF, [])
        if (dev.info.vendor, dev.info.product) == SIDEWINDER_FF2 or \
                "sidewinder force feedback 2" in dev.name.lower():
            rank = -1
        elif ecodes.FF_CONSTANT in effects:
            rank = 0
        elif ecodes.FF_RUMBLE in effects and ecodes.ABS_X in caps.get(ecodes.EV_ABS, []):
            rank = 1
        elif ecodes.ABS_X in caps.get(ecodes.EV_ABS, []) and ecodes.EV_KEY in caps:
            rank = 2
        else:
            dev.close()
            continue
        ranked.append((rank, dev))
    if ranked:
        ranked.sort(key=lambda r: r[0])
        for _, other in ranked[1:]:  # only the one returned stays open
            other.close()
        return ranked[0][1]
    raise JoystickFault("joystick: no joystick or gamepad found (`hgtool devices` lists what "
                        "is there)")


class EvdevHaptics(Device):
    """A stick or gamepad through evdev, open from construction (``dev`` from
    :func:`find_device`); it owns ``dev`` and closes it. ``with`` closes it too.

    ``rendering`` says how the guidance reaches the hand: ``constant`` (a directed force,
    FF_CONSTANT: a SideWinder-class stick), ``rumble`` (FF_RUMBLE at the force's magnitude:
    an ordinary gamepad; the direction is the live view's arrow) or ``none``.

    Raises: JoystickFault when the device has no stick axis, or fails in use."""

    def __init__(self, dev: Any, cfg: JoystickCfg, clock: Callable[[], float] = time.monotonic,
                 ecodes: Any = None) -> None:
        from evdev import ff

        self.ff = ff
        self.ec = ecodes or _ecodes()
        self.dev, self.cfg, self.clock = dev, cfg, clock
        ec = self.ec
        caps = dev.capabilities()
        effects = caps.get(ec.EV_FF, [])
        # how the guidance reaches the hand: a directed force, a rumble whose strength is the
        # force's magnitude (an ordinary gamepad), or not at all (the live view's arrow only)
        self.rendering = "constant" if ec.FF_CONSTANT in effects else \
            "rumble" if ec.FF_RUMBLE in effects else "none"
        if ec.EV_ABS not in caps or ec.ABS_X not in caps.get(ec.EV_ABS, []):
            raise JoystickFault(f"joystick: {dev.path} ({dev.name}) has no stick (no ABS_X axis)")
        self.axes: dict[str, tuple[int, AxisMap]] = {}
        for name, code, sign in (("x", ec.ABS_X, cfg.axis_signs[0]), ("y", ec.ABS_Y, cfg.axis_signs[1]),
                                 ("twist", ec.ABS_RZ, 1.0), ("throttle", ec.ABS_THROTTLE, 1.0)):
            if code in caps.get(ec.EV_ABS, []):
                info = dev.absinfo(code)
                self.axes[name] = (code, AxisMap(info.min, info.max, info.flat, sign))
        self.raw = {code: (m.min + m.max) // 2 for code, m in self.axes.values()}
        self.pressed: set[int] = set()
        self._lock = threading.Lock()
        self._sent = (0, 0)  # (direction, level) on the device
        self._wanted = (0, 0)
        self._last_upload = -math.inf
        self._last_update = clock()
        self.uploads = 0
        self.fault: str | None = None
        self._closed = False
        self._stop = threading.Event()
        self.effect_id = -1
        if self.rendering != "none":
            self._write(ec.EV_FF, ec.FF_GAIN, round(cfg.gain * 0xFFFF))
            if cfg.autocenter_off and self.rendering == "constant":
                self._write(ec.EV_FF, ec.FF_AUTOCENTER, 0)
            kind = ff.EffectType(ff_constant_effect=ff.Constant(0, ff.Envelope(0, 0, 0, 0))) \
                if self.rendering == "constant" else ff.EffectType(ff_rumble_effect=ff.Rumble(0, 0))
            self.effect = ff.Effect(
                ec.FF_CONSTANT if self.rendering == "constant" else ec.FF_RUMBLE, -1, 0,
                ff.Trigger(0, 0), ff.Replay(REPLAY_INFINITE, 0), kind)
            self.effect_id = self._upload()  # the first upload allocates the id: keep it
            self._write(ec.EV_FF, self.effect_id, 1)  # play (at level 0 until told otherwise)
        self._watchdog = threading.Thread(target=self._watch, name="ff-watchdog", daemon=True)
        self._watchdog.start()

    def _write(self, etype: int, code: int, value: int) -> None:
        try:
            self.dev.write(etype, code, value)
        except OSError as exc:
            self._gone(exc)

    def _gone(self, exc: OSError) -> None:
        self.fault = f"joystick: {self.dev.path} failed ({exc.strerror or exc}); unplugged?"
        raise JoystickFault(self.fault) from None

    def _upload(self) -> int:
        try:
            new_id = self.dev.upload_effect(self.effect)
        except OSError as exc:
            self._gone(exc)
        self.effect.id = new_id  # python-evdev < 2.0 does not write it back
        self.uploads += 1
        self._last_upload = self.clock()
        return new_id

    def _apply(self, direction: int, level: int) -> None:
        """Update the one effect in place (same id, same type). A rumble has no direction:
        both motors run at the force's magnitude."""
        if self.rendering == "constant":
            self.effect.direction = direction
            self.effect.u.ff_constant_effect.level = level
        elif self.rendering == "rumble":
            strength = min(0xFFFF, level * 2)
            self.effect.u.ff_rumble_effect.strong_magnitude = strength
            self.effect.u.ff_rumble_effect.weak_magnitude = strength
        else:
            self._sent = (direction, level)
            return
        self._upload()
        self._sent = (direction, level)

    def _flush(self) -> None:
        """Send the wanted force if it differs from the device's and the rate allows."""
        if self._wanted != self._sent and \
                self.clock() - self._last_upload >= 1.0 / self.cfg.max_update_hz:
            self._apply(*self._wanted)

    def set_force(self, fx: float, fy: float) -> None:
        if self.fault:
            raise JoystickFault(self.fault)
        sx, sy = self.cfg.force_signs
        wanted = force_to_effect(fx * sx, fy * sy)
        with self._lock:
            self._last_update = self.clock()
            self._wanted = wanted
            self._flush()

    def _watch(self) -> None:
        while not self._stop.wait(WATCHDOG_POLL_S):
            with self._lock:
                try:
                    if self.clock() - self._last_update > self.cfg.watchdog_ms / 1000.0 and \
                            self._wanted != (0, 0):
                        log.warning("force watchdog: no update for %.0f ms, force zeroed",
                                    self.cfg.watchdog_ms)
                        self._wanted = (0, 0)
                    self._flush()  # also sends what the rate limit held back
                except RunFault:
                    return

    def read(self) -> JoystickState:
        if self.fault:
            raise JoystickFault(self.fault)
        ec = self.ec
        try:
            while (event := self.dev.read_one()) is not None:
                if event.type == ec.EV_ABS:
                    self.raw[event.code] = event.value
                elif event.type == ec.EV_KEY:
                    (self.pressed.add if event.value else self.pressed.discard)(event.code)
        except OSError as exc:
            if exc.errno != errno.EAGAIN:
                self._gone(exc)
        values = {name: m(self.raw[code]) for name, (code, m) in self.axes.items()}
        names = sorted({n for c in self.pressed for n in self.button_names(c)})
        return JoystickState(values.get("x", 0.0), values.get("y", 0.0),
                             values.get("twist", 0.0), values.get("throttle", 0.0), tuple(names))

    def button_names(self, code: int) -> tuple[str, ...]:
        """Every name evdev has for a button (288 is both BTN_JOYSTICK and BTN_TRIGGER)."""
        name = self.ec.BTN.get(code) or self.ec.KEY.get(code) or str(code)
        return (name,) if isinstance(name, str) else tuple(name)

    def close(self) -> None:
        """Stop and erase the effect; give the stick its autocenter back."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        self._watchdog.join(timeout=1)
        ec = self.ec
        steps = [] if self.rendering == "none" else [
            lambda: self.dev.write(ec.EV_FF, self.effect_id, 0),
            lambda: self.dev.erase_effect(self.effect_id)]
        if self.rendering == "constant" and self.cfg.autocenter_off:
            steps.append(lambda: self.dev.write(ec.EV_FF, ec.FF_AUTOCENTER, AUTOCENTER_FULL))
        for step in steps:
            try:
                step()
            except OSError as exc:  # a device that is gone has dropped its effects already
                log.info("joystick close: %s", exc)
        with contextlib.suppress(OSError, AttributeError):
            self.dev.close()  # its file descriptor
