"""What crosses the socket to the writer process: a builder the writer builds as its code
and arguments, and back as the same builder."""

from functools import partial

from hgtool.log.schemas import force_arrow, joint_states
from hgtool.log.wire import BUILT_THERE, unwired, wired


def test_a_builder_built_there_crosses_as_code_and_arguments_and_comes_back_the_same():
    for builder in BUILT_THERE:
        lazy = partial(builder, 1, (0.5,), [2.0])
        sent = wired(lazy)
        assert type(sent) is tuple and sent[1] == lazy.args  # plain tuples: quick to pickle
        back = unwired(sent)
        assert (back.func, back.args) == (builder, lazy.args)


def test_anything_else_is_not_wired_and_is_left_as_it_is():
    assert wired(partial(force_arrow, 1, 0.0, 0.0, frame="x")) is None  # keywords: as is
    assert wired(partial(dict, a=1)) is None
    assert wired(lambda: {}) is None
    message = {"fx": 0.0}
    assert unwired(message) is message
    assert wired(partial(joint_states, 1, ("j1",), [0.0])) == (BUILT_THERE.index(joint_states),
                                                              (1, ("j1",), [0.0]))
