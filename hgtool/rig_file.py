"""Reading a rig file: bounded, BOM-tolerant, TOML, validated; every problem one line
naming the file, the key and what was expected."""

from __future__ import annotations

import sys
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pydantic import BaseModel, ValidationError

from hgtool.errors import BadInput

if TYPE_CHECKING:
    from hgtool.rig import Rig

# hgtool.rig re-exports load_rig and parse_rig from here: this module takes Rig from it
# only when called, so that either may be imported first

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on 3.10 only
    import tomli as tomllib

MAX_BYTES = 1 << 20  # a rig file is a few kB; anything near this is not one
RIGS = Path(__file__).parent / "rigs"  # the rig files hgtool ships: --config so101, say
# --task grasp without a rig file: the Pioneer Arm (the default) rolls its forearm, not its
# jaws, so it cannot square them to the object looking down (docs/grasp.md); this one can
GRASP_RIG = "so101"


def _key(loc: tuple[int | str, ...]) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def _allowed_keys(loc: tuple[int | str, ...]) -> list[str]:
    from hgtool.rig import Rig

    model: Any = Rig
    for part in loc[:-1]:
        if isinstance(part, int):
            continue
        field = model.model_fields.get(part)
        if field is None:
            return []
        ann = field.annotation
        args = getattr(ann, "__args__", ())
        model = next((a for a in (ann, *args) if isinstance(a, type) and issubclass(a, BaseModel)), None)
        if model is None:
            return []
    return sorted(model.model_fields)


def describe_error(error: Mapping[str, Any]) -> str:
    """One validation error as 'key: what was expected, got what'."""
    loc = tuple(error["loc"])
    kind = error["type"]
    if kind == "extra_forbidden":
        allowed = _allowed_keys(loc)
        return f"{_key(loc)}: unknown key (expected one of: {', '.join(allowed)})"
    if kind == "missing":
        return f"{_key(loc)}: required key is missing"
    msg = error["msg"].replace("Input should be", "expected").replace("Value error, ", "")
    where = _key(loc)
    if kind == "value_error" or not where:  # our own checks already say what they got
        return f"{where}: {msg}" if where else msg
    if kind == "finite_number":
        msg = "expected a finite number"
    return f"{where}: {msg}, got {error['input']!r}"


def parse_rig(data: dict[str, Any], source: str) -> Rig:
    from hgtool.rig import Rig

    try:
        return Rig.model_validate(data)
    except ValidationError as exc:
        raise BadInput(f"{source}: {describe_error(exc.errors()[0])}") from None


def rig_in_metadata(metadata: Mapping[str, Mapping[str, str]], source: str) -> Rig | None:
    """The rig a recording was made on, from its ``hgtool`` metadata (None if it says none)."""
    config = metadata.get("hgtool", {}).get("config")
    if config is None:
        return None
    try:
        data = tomllib.loads(config)
    except (tomllib.TOMLDecodeError, RecursionError):
        raise BadInput(f"{source}: metadata hgtool.config: not a TOML rig file") from None
    return parse_rig(data, f"{source} (its rig)")


MAX_EXTENDS = 4  # how deep rig files may build on one another


def merged(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """``over`` on top of ``base``: tables merge key by key, anything else replaces."""
    out = dict(base)
    for key, value in over.items():
        out[key] = merged(out[key], value) if isinstance(value, dict) and \
            isinstance(out.get(key), dict) else value
    return out


def shipped_rigs() -> list[str]:
    """The names of the rig files hgtool ships (``hgtool/rigs/``)."""
    return sorted(p.stem for p in RIGS.glob("*.toml"))


def rig_path(name: Path | str, folder: Path = Path()) -> Path:
    """Where the rig file ``name`` is: ``folder / name`` if that exists or ``name`` is a
    path; else, for a bare name (``so101`` or ``so101.toml``), the shipped rig of that name
    when there is one."""
    given = folder / name
    if given.exists() or Path(name).parent != Path():
        return given
    shipped = RIGS / Path(name).with_suffix(".toml").name
    return shipped if shipped.is_file() else given


def default_rig_name(task: str = "center") -> str | None:
    """The shipped rig a task runs on when no rig file is given (None: the built-in
    defaults, the simulated Pioneer Arm)."""
    return GRASP_RIG if task == "grasp" else None


def load_rig(path: Path | str | None, task: str = "center") -> Rig:
    """The rig described by ``path``: a file, or the name of a shipped one (``so101``);
    ``None``: the simulated rig's defaults, or for ``task`` "grasp" the shipped SO-101 (see
    :data:`GRASP_RIG`). A rig file may build on another: ``extends = "other.toml"``
    (relative to it, or a shipped rig's name) reads that one first and lays this one's
    tables over it."""
    from hgtool.rig import Rig

    if path is None:
        path = default_rig_name(task)
        if path is None:
            return Rig()
    return parse_rig(rig_data(rig_path(path)), str(path))


def rig_data(path: Path, depth: int = 0) -> dict[str, Any]:
    """A rig file's TOML tables, with what it ``extends`` laid under them."""
    data = _read_toml(path)
    base = data.pop("extends", None)
    if base is None:
        return data
    if not isinstance(base, str) or not base:
        raise BadInput(f"{path}: extends: expected the path of another rig file, got {base!r}")
    if depth >= MAX_EXTENDS:
        raise BadInput(f"{path}: extends: more than {MAX_EXTENDS} rig files deep (a loop?)")
    return merged(rig_data(rig_path(base, path.parent), depth + 1), data)


def _read_toml(path: Path) -> dict[str, Any]:
    if path.is_dir():
        raise BadInput(f"{path}: cannot read the rig file: it is a directory")
    try:
        with path.open("rb") as f:  # bounded: a device or a pipe may never end
            raw = f.read(MAX_BYTES + 1)
        text = raw.decode("utf-8-sig")  # an editor's byte-order mark is not an error
    except (OSError, UnicodeDecodeError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        if isinstance(exc, FileNotFoundError) and path.parent == Path():
            reason += f" (nor is it a shipped rig: {', '.join(shipped_rigs())})"
        raise BadInput(f"{path}: cannot read the rig file: {reason}") from None
    if len(raw) > MAX_BYTES:
        raise BadInput(f"{path}: not a rig file: larger than {MAX_BYTES // 1024} KiB")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise BadInput(f"{path}: TOML syntax error: {exc}") from None
    except RecursionError:
        raise BadInput(f"{path}: TOML nested too deeply to be a rig file") from None
    return data
