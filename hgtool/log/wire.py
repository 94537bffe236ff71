"""A tick's messages as they cross the socket to the writer process
(:mod:`hgtool.log.writer_process`), pickled.

A message the writer builds from its arguments crosses as ``(code, args)``, the code of its
builder in :data:`BUILT_THERE`; a frame placed in the ring as ``(SLOT, (slot, frame id,
basis))``; everything else as it is (a message's payload is never a tuple). Plain tuples
are pickle's quickest: a batch of six of the simulated rig's ticks took 56–65 µs to pickle
and 61–64 to unpickle with each builder a ``functools.partial`` (pickled by reduction,
its function by name), 31–36 and 42–46 this way; in the loop, where the batch is not in
the cache, 136–161 µs to pickle against 65–75.
"""

from __future__ import annotations

import pickle
from functools import partial
from typing import Any

from hgtool.log.schemas import force_arrow, joint_states, view_annotations
from hgtool.log.transforms import tf_message

# the lazily built messages the writer process builds (its McapLog, as it encodes them):
# their arguments cross for less than their messages, and need nothing the writer does
# not import. A tick's others are built in the loop (their arguments are the detector's
# and the guidance's dataclasses). Built there, the loop's tick is about 4 % lighter
# (docs/loop.md). A builder's code is its place here.
BUILT_THERE = (joint_states, force_arrow, tf_message, view_annotations)
CODES = {builder: code for code, builder in enumerate(BUILT_THERE)}
SLOT = -1  # the code of a frame in the ring


def pickled(message: Any) -> bytes:
    """``message`` as the socket carries it (``Connection.recv`` unpickles it)."""
    return pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)


def wired(payload: Any) -> Any:
    """``payload`` as it crosses if it is one of :data:`BUILT_THERE`'s builders (without
    keywords): ``(code, args)``; None for any other payload (its caller decides)."""
    if isinstance(payload, partial) and not payload.keywords:
        code = CODES.get(payload.func)
        if code is not None:
            return code, payload.args
    return None


def unwired(payload: Any) -> Any:
    """The builder :func:`wired` made ``payload`` of, or ``payload`` itself."""
    if type(payload) is tuple and payload[0] != SLOT:
        return partial(BUILT_THERE[payload[0]], *payload[1])
    return payload
