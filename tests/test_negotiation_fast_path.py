"""The negotiation path's fast forms give exactly what their plain forms give (issue 22 section 3).

Each fast form (quantised packing, unpacking and interpolation in the C layer
``links.negotiation._wire``, frames built without pymavlink's message objects, air times in integer
arithmetic) is checked against an independent plain form on random inputs, to
the bit: the closed loops over a modem must not move.
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest

from links.errors import EncodingRangeError
from links.modem.airtime import propagation_ns, serialization_ns
from links.negotiation.codec import (
    COMPONENT_ID,
    DEFAULT_TIMESTAMP_BASE,
    ENCODING_IDS,
    MAX_DATA_BYTES,
    NS_PER_SIGNING_UNIT,
    Encoding,
    NegotiationDecoder,
    NegotiationEncoder,
    WireMessage,
    _interpolated,
    _Interpolation,
    encode_payload,
    fragment_data_bytes,
    knot_indices,
    signing_key,
)
from links.negotiation.dialect import load_dialect
from links.negotiation.quantise import ANCHOR_BYTES, QuantisedField, QuantisedLayout
from native_helpers import assert_stale_build_refused


def plain_encode(layout: QuantisedLayout, eta: np.ndarray, theta: np.ndarray) -> bytes:
    """The quantised payload as the module docstring states it: one field at a time, in numpy."""
    anchor = np.asarray(eta[0], dtype=np.float32)
    reference = anchor.astype(np.float64)
    relative = np.concatenate([np.asarray(eta[1:], dtype=np.float64) - reference,
                               np.asarray(theta, dtype=np.float64) - reference])
    position = layout.position.to_indices(relative[:, :2], "a position relative to the sender's pose [m]")
    heading = layout.heading.to_indices(relative[:, 2], "a heading relative to the sender's [rad]")
    packed, offset = 0, 0
    for row in range(relative.shape[0]):
        for value, bits in ((position[row, 0], layout.position.bits), (position[row, 1], layout.position.bits),
                            (heading[row], layout.heading.bits)):
            packed |= int(value) << offset
            offset += bits
    return anchor.astype("<f4").tobytes() + packed.to_bytes(math.ceil(offset / 8), "little")


def plain_decode(layout: QuantisedLayout, payload: bytes, knots_sent: int) -> tuple[np.ndarray, np.ndarray]:
    anchor = np.frombuffer(payload[:ANCHOR_BYTES], dtype="<f4").astype(np.float64)
    packed = int.from_bytes(payload[ANCHOR_BYTES:], "little")
    rows = 2 * knots_sent - 1
    values = np.empty((rows, 3))
    offset = 0
    for row in range(rows):
        for column, field in ((0, layout.position), (1, layout.position), (2, layout.heading)):
            values[row, column] = field.from_indices((packed >> offset) & (field.levels - 1))
            offset += field.bits
    absolute = values + anchor
    return np.vstack([anchor, absolute[: knots_sent - 1]]), absolute[knots_sent - 1:]


def outcome(encode, *args):
    try:
        return encode(*args), None
    except EncodingRangeError as error:
        return None, str(error)


def test_quantised_packing_is_the_plain_form_to_the_bit():
    rng = np.random.default_rng(7)
    raised = 0
    for trial in range(600):
        position = QuantisedField(float(rng.uniform(0.1, 50.0)), int(rng.integers(2, 33)))
        heading = QuantisedField(float(rng.uniform(0.1, 4.0)), int(rng.integers(2, 33)))
        knots = int(rng.integers(2, 12))
        layout = QuantisedLayout(knots, position, heading)
        base = rng.uniform(-100.0, 100.0, 3).astype(np.float32)
        scale = np.array([position.range, position.range, heading.range]) * rng.uniform(0.1, 1.2)
        eta = base + rng.uniform(-1.0, 1.0, (knots, 3)) * scale
        theta = base + rng.uniform(-1.0, 1.0, (knots, 3)) * scale
        if trial % 5 == 0:  # a value exactly on the range's edge
            eta[1, 0] = float(base[0]) + position.range
        if trial % 11 == 0:
            theta[-1, 2] = np.nan
        fast, plain = outcome(layout.encode, eta, theta), outcome(plain_encode, layout, eta, theta)
        assert fast == plain, trial
        raised += plain[1] is not None
        if plain[0] is not None:
            for got, want in zip(layout.decode(plain[0], knots), plain_decode(layout, plain[0], knots)):
                assert got.dtype == want.dtype and np.array_equal(got, want), trial
    assert 0 < raised < 600  # both branches ran


def test_interpolation_on_whole_arrays_is_numpy_interp_to_the_bit():
    rng = np.random.default_rng(3)
    for trial in range(1500):
        horizon, sent_knots = int(rng.integers(2, 80)), int(rng.integers(2, 40))
        indices = knot_indices(horizon, sent_knots)
        dtype = np.float32 if trial % 2 else np.float64
        sent = (rng.normal(size=(2, len(indices), 3)) * 10.0 ** rng.integers(-6, 30)).astype(dtype)
        if trial % 13 == 0:
            sent[0, -1, 1] = np.inf  # (non-finite: numpy's own NaN fallbacks)
        fast = _Interpolation.between(indices, horizon).full(sent, dtype)
        for got, want in zip(fast, _interpolated(sent, indices, horizon, dtype)):
            assert got.dtype == want.dtype and np.array_equal(got, want, equal_nan=True), trial


def pymavlink_frames(sender: int, key: str, link_id: int, timestamp: int, seq: int, fields: dict, pieces: list[bytes]):
    """The frames pymavlink's own message objects pack (the encoder's reference)."""
    dialect = load_dialect()
    mav = dialect.MAVLink(None, srcSystem=sender, srcComponent=COMPONENT_ID)
    mav.signing.secret_key = signing_key(key)
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link_id
    mav.signing.timestamp = timestamp
    mav.seq = seq
    frames = []
    for index, piece in enumerate(pieces):
        message = dialect.MAVLink_dmpc_trajectory_fragment_message(
            fragment_index=index, fragment_count=len(pieces), data_len=len(piece),
            data=list(piece) + [0] * (MAX_DATA_BYTES - len(piece)), **fields)
        frames.append(bytes(message.pack(mav)))
        mav.seq = (mav.seq + 1) % 256
    return frames


@pytest.mark.parametrize("encoding", ["quantised:6", "paper", "knots:4", "float16"])
def test_frames_are_pymavlinks_byte_for_byte(encoding):
    rng = np.random.default_rng(11)
    encoder = NegotiationEncoder(3, "secret", encoding=encoding, link_id=5)
    decoder = NegotiationDecoder("secret", encoding=encoding)
    chosen = Encoding.parse(encoding)
    t_ns = 0
    for trial in range(40):
        horizon = int(rng.integers(2, 40))
        eta = np.cumsum(rng.normal(0, 0.05, (horizon, 3)), axis=0) + rng.uniform(-5, 5, 3) * [1, 1, 0.2]
        theta = eta + rng.normal(0, 0.01, (horizon, 3))
        if trial % 4 == 0:  # trailing zero bytes: MAVLink 2 truncation (all of the data field, for float payloads)
            eta, theta = np.zeros_like(eta), np.zeros_like(theta)
        if trial % 7 == 0:
            eta[:] = theta[:] = eta[0]
        message = WireMessage(3, int(rng.integers(0, 2**32)), int(rng.integers(0, 256)), eta, theta)
        t_ns += int(rng.integers(0, 10**8))
        max_frame = [None, 60, 100, 280][trial % 4]
        if trial % 5 == 1:  # (the sequence number wraps within a message's frames)
            encoder._mav.seq = 254
        timestamp, seq = encoder._mav.signing.timestamp, encoder._mav.seq
        encoded = encoder.encode(message, t_ns, max_frame_bytes=max_frame)
        payload = encode_payload(message, chosen)
        chunk = fragment_data_bytes(max_frame, len(payload))
        pieces = [payload[i:i + chunk] for i in range(0, len(payload), chunk)] or [b""]
        fields = {"step": message.step, "message_seq": encoded.message_id, "horizon_knots": horizon, "vehicle_id": 3,
                  "negotiation_round": message.round, "encoding": ENCODING_IDS[chosen.name],
                  "encoding_param": chosen.knots}
        start = max(timestamp, DEFAULT_TIMESTAMP_BASE + t_ns // NS_PER_SIGNING_UNIT)
        assert list(encoded.frames) == pymavlink_frames(3, "secret", 5, start, seq, fields, pieces), trial
        decoded = [m for frame in encoded.frames for m in decoder.decode(frame)]
        assert len(decoded) == 1 and decoded[0].step == message.step
    assert decoder.frames_rejected == 0


def test_air_times_in_integers_are_the_rational_ones():
    rng = np.random.default_rng(5)
    for _ in range(20000):
        size = int(rng.integers(0, 5000))
        bitrate = float(rng.choice([rng.uniform(1.0, 1e7), float(rng.integers(1, 10**6)), 13_900.0, 3.0]))
        want = 0 if size == 0 else math.ceil(Fraction(size * 8 * 10**9) / Fraction(bitrate))
        assert serialization_ns(size, bitrate) == want
        distance = float(rng.choice([rng.uniform(0.0, 5000.0), 1.5 * int(rng.integers(0, 5000)), 1.0]))
        speed = float(rng.choice([1500.0, rng.uniform(1.0, 3e8), 2.25e8, 3.0]))
        want = 0 if distance == 0 else round(Fraction(distance) * 10**9 / Fraction(speed))
        assert propagation_ns(distance, speed) == want
    for k in range(1, 2000):  # exact half-nanosecond ties go to even, as round(Fraction) does
        assert propagation_ns(k / 2, 1e9) == round(Fraction(k, 2))
    assert serialization_ns(10, math.inf) == 0 and propagation_ns(1e3, math.inf) == 0


class PymavlinkDecoder(NegotiationDecoder):
    """The decoder with every checked frame handed to pymavlink's ``decode`` (the fast path's reference)."""

    def _accept_frame(self, frame, payload_length, signed):
        import hashlib
        import hmac
        import struct

        message_type_id = frame[7] | (frame[8] << 8) | (frame[9] << 16)
        message_type = self._dialect.mavlink_map.get(message_type_id)
        if message_type is None:
            self._reject("unknown_message")
            return None
        crc = self._dialect.x25crc(bytearray(frame[1: 10 + payload_length]))
        crc.accumulate(struct.pack("B", message_type.crc_extra))
        if crc.crc != int.from_bytes(frame[10 + payload_length: 12 + payload_length], "little"):
            self._reject("crc")
            return None
        if not signed:
            self._reject("unsigned")
            return None
        if not hmac.compare_digest(hashlib.sha256(self._key + frame[:-6]).digest()[:6], frame[-6:]):
            self._reject("bad_signature")
            return None
        stream = (frame[-13], frame[5], frame[6])
        timestamp = int.from_bytes(frame[-12:-6], "little")
        last = self._stream_timestamps.get(stream)
        if last is not None and timestamp <= last:
            self._reject("replay")
            return None
        try:
            decoded = self._mav.decode(bytearray(frame))
        except self._dialect.MAVError as error:
            self._reject("replay" if "signature" in str(error) else "malformed")
            return None
        self._stream_timestamps[stream] = timestamp
        if not getattr(decoded, "_signed", False):
            self._reject("unsigned")
            return None
        if message_type_id != self._fragment_msgid or not isinstance(decoded, self._dialect.MAVLink_dmpc_trajectory_fragment_message):
            self._reject("unexpected_message")
            return None
        return self._reassemble(decoded, frame[5])


def test_decoder_without_pymavlink_objects_accepts_and_rejects_as_pymavlink_does():
    rng = np.random.default_rng(13)
    encoders = [NegotiationEncoder(s, "secret", encoding="quantised:6", link_id=s % 2) for s in (1, 2)]
    frames = []
    t_ns = 0
    for k in range(120):
        t_ns += int(rng.integers(0, 3 * 10**9))
        sender = int(rng.integers(0, 2))
        eta = np.cumsum(rng.normal(0, 0.05, (30, 3)), axis=0)
        message = WireMessage(sender + 1, k, 0, eta, eta + 0.01)
        frames.extend(encoders[sender].encode(message, t_ns, max_frame_bytes=[None, 60][k % 2]).frames)
    stream = []
    for frame in frames:  # genuine frames, replays, late frames of a new stream, corrupted and truncated ones
        roll = rng.random()
        stream.append(frame)
        if roll < 0.1:
            stream.append(frame)
        elif roll < 0.15:
            stream.append(frame[:-1] + bytes([frame[-1] ^ 1]))
        elif roll < 0.2:
            stream.append(frame[: int(rng.integers(1, len(frame)))])
        elif roll < 0.25 and len(stream) > 20:
            stream.append(stream[int(rng.integers(0, len(stream) - 10))])
    late = NegotiationEncoder(3, "secret", encoding="quantised:6")  # a new stream over a minute behind
    stream.append(late.encode(WireMessage(3, 0, 0, np.zeros((30, 3)), np.zeros((30, 3))), 0).frames[0])
    fast, reference = NegotiationDecoder("secret", encoding="quantised:6"), PymavlinkDecoder("secret", encoding="quantised:6")
    for frame in stream:
        got, want = fast.decode(frame), reference.decode(frame)
        assert [(m.sender_id, m.step) for m in got] == [(m.sender_id, m.step) for m in want]
        for a, b in zip(got, want):
            assert np.array_equal(a.eta, b.eta) and np.array_equal(a.theta, b.theta)
    assert dict(fast.rejected) == dict(reference.rejected) and fast.messages_decoded == reference.messages_decoded
    assert fast.rejected["replay"] > 0 and fast.messages_decoded > 50
    signing, reference_signing = fast._mav.signing, reference._mav.signing
    for counter in ("timestamp", "stream_timestamps", "sig_count", "goodsig_count", "badsig_count"):
        assert getattr(signing, counter) == getattr(reference_signing, counter), counter


def test_the_c_layer_refuses_sizes_and_places_outside_its_arrays():
    """The raw layer (links.negotiation._wire) checks every size and table place before it reads or writes."""
    from links.negotiation.native import wire

    layout = QuantisedLayout(4)._wire_layout
    eta = np.zeros((5, 3))
    with pytest.raises(IndexError):
        wire.pack_quantised(eta, eta, np.array([0, 5], dtype=np.int64), layout)
    with pytest.raises(ValueError):
        wire.pack_quantised(eta, np.zeros((4, 3)), np.array([0, 1], dtype=np.int64), layout)
    with pytest.raises(ValueError):
        wire.pack_quantised(eta, eta, np.array([0, 1], dtype=np.int64), (1.0, 0.1, 40, 1.0, 0.1, 12))
    payload = wire.pack_quantised(eta, eta, np.arange(4, dtype=np.int64), layout)
    with pytest.raises(ValueError):
        wire.unpack_quantised(payload[:-1], 4, layout, np.empty((2, 4, 3)))
    with pytest.raises(ValueError):
        wire.unpack_quantised(payload, 4, layout, np.empty((2, 3, 3)))
    with pytest.raises(ValueError):  # (a knot count whose bit total would overflow)
        wire.unpack_quantised(payload, 2**61, layout, np.empty(6))
    interpolation = _Interpolation.between(knot_indices(9, 4), 9)
    sent = np.zeros((2, 4, 3))
    hostile = interpolation.places.copy()
    hostile[0, 0] = 10**6
    with pytest.raises(IndexError):
        wire.interpolate_plan(sent, hostile, interpolation.weights, interpolation.sent_places, np.empty((2, 9, 3)), 1.0)
    with pytest.raises(ValueError):
        wire.interpolate_plan(sent, interpolation.places, interpolation.weights, interpolation.sent_places,
                              np.empty((2, 8, 3)), 1.0)
    assert wire.interpolate_plan(sent, interpolation.places, interpolation.weights, interpolation.sent_places,
                                 np.empty((2, 9, 3)), 1.0) == 0


def test_the_c_layer_refuses_frames_it_cannot_build():
    """A piece size or a field outside its MAVLink 2 width is a one-line ValueError, never a wrapped byte."""
    from links.negotiation.native import wire

    fields, header, signing = (1, 2, 31, 3, 0, 4, 6), (0, 3, 191, 50000, 77), (0, 10**9)
    assert len(wire.unsigned_frames(b"x" * 100, 40, fields, header, signing)) == 3
    for bad_chunk in (0, 241):
        with pytest.raises(ValueError, match="fragments"):
            wire.unsigned_frames(b"x" * 100, bad_chunk, fields, header, signing)
    with pytest.raises(ValueError, match="fragments"):  # (256 fragments)
        wire.unsigned_frames(b"x" * 256, 1, fields, header, signing)
    with pytest.raises(ValueError, match="step"):
        wire.unsigned_frames(b"x", 40, (2**32, *fields[1:]), header, signing)
    with pytest.raises(ValueError, match="message id"):
        wire.unsigned_frames(b"x", 40, fields, (0, 3, 191, 2**24, 77), signing)
    with pytest.raises(ValueError, match="link id"):
        wire.unsigned_frames(b"x", 40, fields, header, (256, 0))


def test_a_plan_beyond_the_declared_range_is_refused_as_before():
    """The C layer's magnitude check gives the LinkError the numpy check gave (float64 and float32 plans)."""
    from links.errors import LinkError
    from links.negotiation.codec import decode_payload

    for name in ("quantised:6", "knots:6"):
        encoding = Encoding.parse(name)
        eta = np.zeros((31, 3))
        eta[:, 0] = 2.0e7  # (beyond MAX_PLAN_MAGNITUDE; the quantised anchor carries it as float32)
        payload = encode_payload(WireMessage(1, 0, 0, eta, eta), encoding)
        with pytest.raises(LinkError, match="is not a plan"):
            decode_payload(payload, encoding, 31)


def test_a_c_layer_built_from_another_source_is_refused_in_one_line(monkeypatch):
    """A checkout updated without `make setup` keeps an old extension: the import says so and what to run."""
    assert_stale_build_refused(monkeypatch, "links.negotiation._wire", "links.negotiation.native", "WIRE_VERSION")
