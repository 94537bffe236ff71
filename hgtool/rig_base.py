"""The rig file's building blocks: the section base (strict, typo-proof, finite) and the
value types its keys share."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field

Byte = Annotated[int, Field(ge=0, le=255)]
Hue = Annotated[int, Field(ge=0, le=179)]  # OpenCV's 8-bit hue is 0..179
Sign = Annotated[float, Field(ge=-1.0, le=1.0)]
Metres = Annotated[float, Field(ge=-10.0, le=10.0)]
Degrees = Annotated[float, Field(ge=-360.0, le=360.0)]


class Section(BaseModel):
    # strict: a TOML string is never taken for a number; extra='forbid': typos are errors;
    # no NaN or infinity anywhere (TOML has both, and no rig value can be either).
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, allow_inf_nan=False)


def triple(values: Sequence[int]) -> tuple[int, int, int]:
    """A colour or HSV bound (of the rig file: validated to three values) as a 3-tuple of
    ints."""
    a, b, c = values
    return (int(a), int(b), int(c))
