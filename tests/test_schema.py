"""The fixed-layout codec equals the protobuf runtime, both ways."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from toolkit.telemetry import schema


@settings(max_examples=60, derandomize=True)
@given(st.sampled_from(schema.CHANNELS), st.integers(1, 20), st.integers(0, 2**32 - 1))
def test_encode_rows_equals_protobuf(ch: schema.ChannelSpec, n: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(n, len(ch.fields))) * 10.0 ** rng.integers(-12, 8)
    for j, f in enumerate(ch.fields):
        if f.kind == "bool":
            v[:, j] = rng.integers(0, 2, n)
    rows = schema.encode_rows(ch, v)
    for i in range(n):
        assert rows[i].tobytes() == schema.encode_one(ch, list(v[i]))
    out, ok = schema.decode_rows(ch, [r.tobytes() for r in rows])
    assert ok.all() and np.array_equal(out, v)


def test_decode_falls_back_for_foreign_field_order() -> None:
    ch = schema.HORIZON
    cls = schema.message_class(ch)
    # a valid message encoded with fields in a different order still decodes
    m1 = cls(pitch_rad=0.25)
    m2 = cls(roll_rad=-0.5)
    payload = m1.SerializeToString() + m2.SerializeToString()
    out, ok = schema.decode_rows(ch, [payload, b"\xff\xff", cls(roll_rad=1.0).SerializeToString()])
    assert ok.tolist() == [True, False, False]  # garbage and a missing field are not invented
    assert out[0].tolist() == [-0.5, 0.25]
    assert np.isnan(out[1]).all()


def test_every_channel_documented_with_unit_and_frame() -> None:
    for ch in schema.CHANNELS:
        for f in ch.fields:
            assert f.unit and f.frame and f.doc
