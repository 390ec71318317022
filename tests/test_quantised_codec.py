"""The quantised encoding: round trips within half a quantum, range violations rejected, signed frames."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import links.negotiation.codec as codec
from links.errors import EncodingRangeError, LinkConfigError, LinkError
from links.negotiation.codec import (
    Encoding,
    NegotiationDecoder,
    NegotiationEncoder,
    WireMessage,
    decode_payload,
    encode_payload,
    frame_sizes,
    knot_indices,
)
from links.negotiation.quantise import QuantisedField

KEY = "scenario-key"
# (float64 arithmetic on top of the quantiser: a value exactly between two levels may land a few ulps past q/2)
SLACK = 1e-9


@st.composite
def layouts_and_messages(draw):
    """A quantised layout and a message whose every relative value lies inside its ranges."""
    knots = draw(st.integers(2, 40))
    sent = draw(st.integers(2, 12))
    position = QuantisedField(draw(st.floats(0.05, 200.0)), draw(st.integers(2, 24)))
    heading = QuantisedField(draw(st.floats(0.05, 2 * math.pi)), draw(st.integers(2, 24)))
    anchor = np.array([draw(st.floats(-500, 500)), draw(st.floats(-500, 500)), draw(st.floats(-10, 10))])
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    spans = np.array([position.range, position.range, heading.range])
    # relative to the anchor as float32 (what the receiver adds back), strictly inside the ranges
    reference = anchor.astype(np.float32).astype(np.float64)
    eta = reference + rng.uniform(-0.999, 0.999, (knots, 3)) * spans
    eta[0] = anchor
    theta = reference + rng.uniform(-0.999, 0.999, (knots, 3)) * spans
    encoding = Encoding.parse({"kind": "quantised", "knots": sent,
                               "position": {"range": position.range, "bits": position.bits},
                               "heading": {"range": heading.range, "bits": heading.bits}})
    return encoding, WireMessage(4, 17, 2, eta, theta)


@settings(max_examples=400, deadline=None, derandomize=True)
@given(layouts_and_messages())
def test_round_trip_of_the_sent_knots_is_within_half_a_quantum(case):
    encoding, message = case
    layout = encoding.layout
    eta, theta = decode_payload(encode_payload(message, encoding), encoding, message.horizon_knots)
    sent = knot_indices(message.horizon_knots, encoding.knots)
    bound = np.array([layout.position.quantum, layout.position.quantum, layout.heading.quantum]) / 2 * (1 + SLACK)
    assert np.all(np.abs(theta[sent] - message.theta[sent]) <= bound + 1e-9 * np.abs(message.theta[sent]))
    assert np.all(np.abs(eta[sent[1:]] - message.eta[sent[1:]]) <= bound + 1e-9 * np.abs(message.eta[sent[1:]]))
    # the anchor comes back as float32, bit for bit
    assert np.array_equal(eta[0].astype(np.float32), message.eta[0].astype(np.float32))
    assert len(encode_payload(message, encoding)) == encoding.payload_bytes(message.horizon_knots)


@settings(max_examples=200, deadline=None, derandomize=True)
@given(layouts_and_messages(), st.sampled_from(["eta N", "eta psi", "theta E", "theta psi"]), st.floats(1.0001, 50.0),
       st.booleans())
def test_a_value_outside_its_declared_range_is_rejected(case, where, factor, negative):
    encoding, message = case
    layout = encoding.layout
    which, column = where.split()
    column = {"N": 0, "E": 1, "psi": 2}[column]
    field = layout.heading if column == 2 else layout.position
    eta, theta = message.eta.copy(), message.theta.copy()
    target = theta if which == "theta" else eta
    knot = knot_indices(message.horizon_knots, encoding.knots)[-1]  # a sent knot after the anchor
    target[knot, column] = eta[0, column].astype(np.float32) + (-1 if negative else 1) * field.range * factor
    with pytest.raises(EncodingRangeError, match="outside the declared range"):
        encode_payload(WireMessage(4, 17, 2, eta, theta), encoding)


def test_quantised_frames_are_signed_mavlink2_and_need_the_same_layout_to_decode():
    encoding = Encoding.parse("quantised:6")
    rng = np.random.default_rng(2)
    eta = np.cumsum(rng.normal(0, 0.02, (30, 3)), axis=0) + [4.0, 3.0, -0.2]
    message = WireMessage(1, 5, 0, eta, eta + rng.normal(0, 1.0, (30, 3)))
    encoded = NegotiationEncoder(1, KEY, encoding=encoding).encode(message, 0, max_frame_bytes=1008)
    assert [len(frame) for frame in encoded.frames] == frame_sizes(encoding, 30, 1008) == [102]
    assert encoded.frames[0][0] == 0xFD and encoded.frames[0][2] & 0x01  # MAVLink 2, signed
    assert encoded.payload_bits == 8 * 62
    (decoded,) = NegotiationDecoder(KEY, encoding=encoding).decode(encoded.frames[0])
    assert np.abs(decoded.eta - message.eta)[knot_indices(30, 6)].max() <= encoding.layout.position.quantum
    other_layout = NegotiationDecoder(KEY, encoding="quantised:7")
    assert other_layout.decode(encoded.frames[0]) == [] and other_layout.rejected["invalid_content"] == 1
    no_layout = NegotiationDecoder(KEY)
    assert no_layout.decode(encoded.frames[0]) == [] and no_layout.rejected["invalid_content"] == 1
    forged = NegotiationDecoder("another key", encoding=encoding)
    assert forged.decode(encoded.frames[0]) == [] and forged.rejected["bad_signature"] == 1


def test_default_layout_is_a_centimetre_and_a_tenth_of_a_degree():
    layout = Encoding.parse("quantised:6").layout
    assert layout.position.quantum == pytest.approx(0.01, rel=1e-12)
    assert math.degrees(layout.heading.quantum) < 0.09
    assert Encoding.parse("quantised:6").payload_bytes(30) == 12 + math.ceil(11 * 36 / 8)


@pytest.mark.parametrize(
    "spec, field",
    [
        ({"kind": "quantised", "knots": 6, "position": {"range": 20, "bits": 40}}, "position.bits"),
        ({"kind": "quantised", "knots": 6, "position": {"range": 20, "bits": 1}}, "position.bits"),
        ({"kind": "quantised", "knots": 6, "heading": {"range": -1, "bits": 12}}, "heading.range"),
        ({"kind": "quantised", "knots": 6, "heading": {"range": math.inf, "bits": 12}}, "heading.range"),
        ({"kind": "quantised", "knots": 6, "position": {"range": 20, "bits": 8, "resolution": 0.01}}, "needs at least 12 bits"),
        ({"kind": "quantised", "knots": 1}, "knots"),
        ({"kind": "quantised", "knots": 6, "position": {"range": 20, "bits": 12, "step": 1}}, "unknown keys"),
        ({"kind": "zip", "knots": 6}, "kind: quantised"),
    ],
)
def test_a_quantised_layout_that_cannot_hold_its_field_is_a_config_error(spec, field):
    with pytest.raises(LinkConfigError, match=field.replace(".", r"\.")):
        Encoding.parse(spec, "network.encoding")


def _anchor_replaced(value: float):
    def tamper(payload: bytes) -> bytes:
        return np.array([value, 3.0, -0.2], dtype="<f4").tobytes() + payload[12:]
    return tamper


def _padding_set(payload: bytes) -> bytes:
    return payload[:-1] + bytes([payload[-1] | 0x80])


@pytest.mark.parametrize("tamper", [_anchor_replaced(math.nan), _anchor_replaced(math.inf),
                                    _anchor_replaced(-3.0e38), _padding_set],
                         ids=["nan", "inf", "out_of_range", "padding"])
def test_a_signed_frame_whose_quantised_fields_are_not_a_plan_is_dropped_never_decoded(monkeypatch, tamper):
    # A sender holding the key but putting bytes no encoder of this layout makes (a faulty node):
    # the signature is good, the content is not, and the decoder drops the frame as invalid_content.
    encoding = Encoding.parse("quantised:6")
    eta = np.tile([4.0, 3.0, -0.2], (30, 1))
    honest = codec.encode_payload
    monkeypatch.setattr(codec, "encode_payload", lambda message, enc: tamper(honest(message, enc)))
    encoded = NegotiationEncoder(1, KEY, encoding=encoding).encode(WireMessage(1, 5, 0, eta, eta), 0)
    decoder = NegotiationDecoder(KEY, encoding=encoding)
    assert decoder.decode(encoded.frames[0]) == []
    assert decoder.rejected["invalid_content"] == 1 and decoder.messages_decoded == 0
    with pytest.raises(LinkError):
        decode_payload(tamper(honest(WireMessage(1, 5, 0, eta, eta), encoding)), encoding, 30)

