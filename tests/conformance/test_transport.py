"""The worker's wire format (conformance/runner/transport.py): what the judge accepts."""

from __future__ import annotations

import json
import os
import re
import threading
import time

import numpy as np
import pytest

from conformance.runner import transport as t
from oracle.scene import Frame


def _pipe_with(data: bytes) -> int:
    r, w = os.pipe()
    threading.Thread(target=lambda: (os.write(w, data) if data else None, os.close(w)), daemon=True).start()
    return r


def _doc(d: dict) -> bytes:
    b = json.dumps(d).encode()
    return t.LENGTH.pack(len(b)) + b


def _frame_bytes(frame: Frame, h: int, w: int) -> bytes:
    decl, arrays = t._frame_arrays(frame, h, w)
    return _doc({"kind": "frame", "arrays": decl, "passes": ["raster"], "work": {"samples": 3}}) + b"".join(
        a.tobytes() for a in arrays)


def test_a_frame_round_trips_bit_exactly():
    rng = np.random.default_rng(1)
    color = rng.random((4, 5, 3), dtype=np.float32)
    depth = np.where(rng.random((4, 5)) < 0.5, np.inf, 2.5).astype(np.float32)
    face = rng.integers(-1, 9, (4, 5)).astype(np.int32)
    f = Frame(color=color, depth=depth, aovs={"mask": np.ones((4, 5), np.float32), "face_id": face})
    fd = _pipe_with(_frame_bytes(f, 4, 5))
    doc = t.read_message(fd, time.monotonic() + 5)
    g = t.frame_from(doc, fd, time.monotonic() + 5, 4, 5)
    assert g.color.tobytes() == color.tobytes() and g.depth.tobytes() == depth.tobytes()
    assert np.array_equal(g.aovs["face_id"], face) and g.aovs["face_id"].dtype == np.int32
    assert g.passes == ["raster"] and g.work == {"samples": 3}


@pytest.mark.parametrize("doc, why", [
    ({"kind": "frame", "arrays": [{"name": "color", "dtype": "|O", "shape": [4, 5, 3]}]}, "dtype '|O'"),
    ({"kind": "frame", "arrays": [{"name": "color", "dtype": "<f4", "shape": [4, 6, 3]}]}, "expected (4, 5, 3)"),
    ({"kind": "frame", "arrays": [{"name": "color", "dtype": ">f4", "shape": [4, 5, 3]}]}, "dtype '>f4'"),
    ({"kind": "frame", "arrays": [{"name": "color", "dtype": "<f4", "shape": [4, 5, 3]},
                                  *({"name": f"aov:a{i}", "dtype": "<f8", "shape": [4, 5, 16]} for i in range(4))]},
     "more than 512 per pixel"),
    ({"kind": "frame", "arrays": [{"name": "../x", "dtype": "<f4", "shape": [4, 5]}]}, "array name"),
])
def test_bad_declarations_are_refused_before_any_byte_is_read(doc, why):
    fd = _pipe_with(_doc(doc))  # no array bytes follow: reading them would block
    d = t.read_message(fd, time.monotonic() + 5)
    with pytest.raises(t.ProtocolError, match=re.escape(why)):
        t.frame_from(d, fd, time.monotonic() + 0.5, 4, 5)


def test_nan_color_is_refused_after_reading():
    c = np.zeros((4, 5, 3), np.float32)
    c[1, 2, 0] = np.nan
    fd = _pipe_with(_frame_bytes(Frame(color=c), 4, 5))
    with pytest.raises(t.BadFrame, match="1 non-finite"):
        t.frame_from(t.read_message(fd, time.monotonic() + 5), fd, time.monotonic() + 5, 4, 5)


def test_oversized_deep_or_non_json_messages_are_protocol_errors():
    with pytest.raises(t.ProtocolError, match="at most"):
        t.read_message(_pipe_with(t.LENGTH.pack(t.MAX_DOCUMENT + 1)), time.monotonic() + 5)
    deep = b"[" * 200000 + b"]" * 200000
    with pytest.raises(t.ProtocolError, match="not JSON"):
        t.read_message(_pipe_with(t.LENGTH.pack(len(deep)) + deep), time.monotonic() + 5)
    with pytest.raises(t.ProtocolError, match="not JSON"):
        t.read_message(_pipe_with(t.LENGTH.pack(4) + b"\x80\x04K."), time.monotonic() + 5)  # a pickle


def test_reads_stop_at_their_deadline():
    r, w = os.pipe()
    try:
        t0 = time.monotonic()
        with pytest.raises(t.Deadline):
            t.read_message(r, time.monotonic() + 0.3)
        assert time.monotonic() - t0 < 2
    finally:
        os.close(r)
        os.close(w)
