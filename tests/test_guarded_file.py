"""The recording's file (``GuardedFile``): the MCAP writer's many small writes are gathered
and handed to the OS together, which must give the bytes that plain writes would, in any
order of writes and seeks, with everything on disk at each flush."""

import io
import os

from hypothesis import given, settings
from hypothesis import strategies as st

from hgtool.log import files
from hgtool.log.guarded_file import BUFFER_BYTES, GuardedFile

blob = st.integers(0, BUFFER_BYTES + 5000).map(lambda n: bytes([n % 251]) * n)
small = st.binary(max_size=600)
ops = st.lists(st.one_of(st.tuples(st.just("write"), small), st.tuples(st.just("write"), blob),
                         st.tuples(st.just("where")), st.tuples(st.just("seek"), st.floats(0, 1)),
                         st.tuples(st.just("end")), st.tuples(st.just("flush"))), max_size=40)


@settings(max_examples=60, deadline=None)
@given(ops)
def test_gathered_writes_give_the_bytes_of_plain_ones(tmp_path_factory, program):
    path = tmp_path_factory.mktemp("guarded") / "r.mcap"
    f, plain = GuardedFile(path), io.BytesIO()
    for op, *arg in program:
        if op == "write":
            assert f.write(arg[0]) == len(arg[0])
            plain.write(arg[0])
        elif op == "where":  # the MCAP writer's "where am I", after every record
            assert f.seek(0, os.SEEK_CUR) == f.tell() == plain.tell()
        elif op == "seek":  # back into what is written: a chunk's header filled in
            to = int(arg[0] * len(plain.getvalue()))
            assert f.seek(to) == plain.seek(to)
        elif op == "end":
            assert f.seek(0, os.SEEK_END) == plain.seek(0, os.SEEK_END)
        else:
            f.flush()
            assert path.read_bytes() == plain.getvalue()  # a crash now loses nothing
    f.close()
    assert path.read_bytes() == plain.getvalue()
    assert files.reserves_of(path) == []
