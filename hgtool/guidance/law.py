"""A guidance law: what the loop asks each frame for the force on the stick.

The paper's divided force (:class:`~hgtool.guidance.divided_force.DividedForceGuidance`)
is one. A script or a file of your own can bring another, to try a design on the
simulated people before running real ones: ``hgtool bench centering --guidance-law
FILE.py:NAME`` (Table I with it), ``hgtool record --guidance-law FILE.py:NAME`` (a
recording, or a person at a real stick), ``hgtool.record(..., guidance_law=NAME)``.
NAME is called with the rig (a class, or a function) and gives the law: ``reset(rest)``
at each trial's start (where the stick rests), ``step(target, joy, dt, enabled)`` each
frame, a :class:`GuidanceForce`. ``examples/spring_guidance.py`` is one, measured in
docs/operator-model.md.

Whatever the law, the loop holds it to the same rules (:class:`CheckedLaw`): no force
while the guidance is off or nobody drives (``enabled`` false), each axis within −1..1 of
the device's maximum, a category of :data:`CATEGORIES`; a law that breaks one, or raises,
ends the session safely in one line that names the law (force to zero, the arm holds,
the recording complete).
"""

from __future__ import annotations

import hashlib
import math
import sys
import traceback
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from types import ModuleType
from typing import Protocol

from hgtool.errors import BadInput, RunFault
from hgtool.guidance.divided_force import CATEGORIES, GuidanceForce
from hgtool.guidance.vision import Target
from hgtool.rig import Rig


class GuidanceLaw(Protocol):
    """The force on the stick, frame by frame."""

    def reset(self, rest: tuple[float, float] = (0.0, 0.0)) -> None:
        """A new trial; ``rest``: where the stick is."""
        ...

    def step(self, target: Target, joy: tuple[float, float], dt: float,
             enabled: bool = True) -> GuidanceForce:
        """This frame's force: ``target`` as detected, ``joy`` the stick (−1..1 each way),
        ``dt`` seconds since the last frame; ``enabled`` false: the force must be zero."""
        ...


LawMaker = Callable[[Rig], GuidanceLaw]


def describe(maker: LawMaker) -> str:
    """The law's name: ``PATH:NAME``, or the maker's module and name."""
    if isinstance(maker, LawFile):
        return f"{maker.path}:{maker.name}"
    return f"{getattr(maker, '__module__', '?')}.{getattr(maker, '__qualname__', repr(maker))}"


def provenance(maker: LawMaker) -> str:
    """What a recording says of the law it was made with: its name, and a file's digest
    (of the code that ran, should the file change later)."""
    if isinstance(maker, LawFile):
        return f"{describe(maker)} (sha256 {maker.loaded()[1]})"
    return describe(maker)


# a file's module and the SHA-256 of the source it ran, loaded once a process
_LOADED: dict[Path, tuple[ModuleType, str]] = {}


@dataclass(frozen=True)
class LawFile:
    """A law maker from a Python file, ``PATH:NAME``. It pickles as the two names, so that
    a study's worker processes load the file themselves."""

    path: Path
    name: str

    @classmethod
    def parse(cls, spec: str) -> LawFile:
        """``PATH:NAME`` checked: the file exists, loads, and NAME in it can be called."""
        path, sep, name = spec.rpartition(":")
        if not sep or not path or not name.isidentifier():
            raise BadInput(f"--guidance-law: expected FILE.py:NAME (a class or function in "
                           f"that file that takes the rig), got {spec!r}")
        law = cls(Path(path).expanduser().resolve(), name)
        law.maker()
        return law

    def loaded(self) -> tuple[ModuleType, str]:
        """The file's module and its source's digest (loaded at the first call)."""
        if self.path not in _LOADED:
            if not self.path.is_file():
                raise BadInput(f"{self.path}: no such file (--guidance-law)")
            _LOADED[self.path] = _load(self.path)
        return _LOADED[self.path]

    def maker(self) -> LawMaker:
        maker = getattr(self.loaded()[0], self.name, None)
        if maker is None:
            raise BadInput(f"{self.path}: has no {self.name} (--guidance-law)")
        if not callable(maker):
            raise BadInput(f"{self.path}: {self.name} is not a class or function that takes "
                           "the rig (--guidance-law)")
        return maker  # type: ignore[no-any-return]

    def __call__(self, rig: Rig) -> GuidanceLaw:
        return self.maker()(rig)


def _load(path: Path) -> tuple[ModuleType, str]:
    source = path.read_bytes()
    name = f"hgtool_law_{hashlib.sha256(str(path).encode()).hexdigest()[:12]}"
    module = ModuleType(name)
    module.__file__ = str(path)
    sys.modules[name] = module  # dataclasses and pickling look their module up there
    try:
        exec(compile(source, str(path), "exec"), module.__dict__)
    except (Exception, SystemExit) as exc:  # a file that calls exit() is one that fails
        del sys.modules[name]
        raise BadInput(f"{path}: cannot be loaded: {_where(exc)}") from None
    return module, hashlib.sha256(source).hexdigest()


def _where(exc: BaseException) -> str:
    """``Type: message (file:line)``, the innermost frame, for a one-line error."""
    frames = traceback.extract_tb(exc.__traceback__)
    if isinstance(exc, SyntaxError):
        at = f" ({exc.filename}:{exc.lineno})"
    else:
        at = f" ({Path(frames[-1].filename).name}:{frames[-1].lineno})" if frames else ""
    return f"{type(exc).__name__}: {exc}{at}"


def make_law(maker: LawMaker | None, rig: Rig) -> CheckedLaw | None:
    """The law ``maker`` makes for ``rig``, checked (None: the rig's own divided force)."""
    if maker is None:
        return None
    name = describe(maker)
    try:
        law = maker(rig)
    except BadInput:
        raise
    except Exception as exc:
        raise BadInput(f"guidance law {name}: making it for the rig failed: {_where(exc)}") \
            from None
    return CheckedLaw(law, name)


class CheckedLaw:
    """A law not hgtool's own, held to the loop's rules (see the module's docs)."""

    def __init__(self, law: GuidanceLaw, name: str) -> None:
        for method in ("reset", "step"):
            if not callable(getattr(law, method, None)):
                raise BadInput(f"guidance law {name}: what it made has no {method}() "
                               "(a guidance law has reset(rest) and step(target, joy, dt, "
                               "enabled))")
        self.law, self.name = law, name

    def reset(self, rest: tuple[float, float] = (0.0, 0.0)) -> None:
        try:
            self.law.reset(rest)
        except Exception as exc:
            raise RunFault(f"guidance law {self.name}: reset failed: {_where(exc)}") from None

    def step(self, target: Target, joy: tuple[float, float], dt: float,
             enabled: bool = True) -> GuidanceForce:
        try:
            force = self.law.step(target, joy, dt, enabled)
        except Exception as exc:
            raise RunFault(f"guidance law {self.name}: step failed: {_where(exc)}") from None
        if not isinstance(force, GuidanceForce):
            raise RunFault(f"guidance law {self.name}: step gave a {type(force).__name__}, "
                           "not a GuidanceForce")
        try:  # a numpy scalar is a number too; the log and the device take plain floats
            fx, fy = float(force.fx), float(force.fy)
        except (TypeError, ValueError):
            fx = fy = math.nan
        if not (math.isfinite(fx) and math.isfinite(fy) and abs(fx) <= 1.0 and abs(fy) <= 1.0):
            raise RunFault(f"guidance law {self.name}: a force of ({force.fx!r}, {force.fy!r}); "
                           "each axis must be a number within -1..1")
        if force.category not in CATEGORIES:
            raise RunFault(f"guidance law {self.name}: category {force.category!r}; expected "
                           f"one of {', '.join(CATEGORIES)}")
        if not enabled and (fx or fy):  # off means off, whatever the law says
            return replace(force, enabled=False, fx=0.0, fy=0.0)
        if type(force.fx) is not float or type(force.fy) is not float:
            return replace(force, fx=fx, fy=fy)
        return force
