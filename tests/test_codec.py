"""Negotiation codec: encodings, fragmentation to the MTU, signing and rejections."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from sizes import examples

from links.errors import LinkConfigError, LinkError
from links.modem.network import Network, fully_connected
from links.modem.presets import get_preset
from links.negotiation.codec import (
    MAX_FRAME_BYTES,
    MAX_PLAN_MAGNITUDE,
    MIN_FRAME_BYTES,
    Encoding,
    NegotiationDecoder,
    NegotiationEncoder,
    WireMessage,
    knot_indices,
    payload_bits,
    signing_key,
)
from links.negotiation.dialect import load_dialect

KEY = "scenario-key"
MS = 1_000_000


def make_message(sender: int = 1, knots: int = 30, step: int = 7, round_: int = 3, seed: int = 0) -> WireMessage:
    rng = np.random.default_rng(seed)
    return WireMessage(
        sender_id=sender, step=step, round=round_,
        eta=rng.normal(scale=20.0, size=(knots, 3)), theta=rng.normal(scale=2.0, size=(knots, 3)),
    )


def decode_all(decoder: NegotiationDecoder, frames) -> list[WireMessage]:
    return [message for frame in frames for message in decoder.decode(frame)]


def as_float32_bits(array) -> np.ndarray:
    return np.ascontiguousarray(array, dtype=np.float32).view(np.uint32)


# ---------------------------------------------------------------- encodings


def test_paper_payload_bits_for_thirty_knots_is_5760():
    message = make_message(knots=30)
    assert payload_bits(message, "paper") == 5760
    assert payload_bits(message) == 5760
    encoded = NegotiationEncoder(1, KEY).encode(message, t_ns=0)
    assert encoded.payload_bits == 5760
    assert 5760 * 15 / 0.05 == pytest.approx(1.728e6)  # the paper's figure
    assert payload_bits(message, "float16") == 2880
    assert payload_bits(message, "knots:10") == 1920


def test_paper_round_trip_is_bit_exact_float32():
    message = make_message(knots=30)
    special = np.array([0.0, -0.0, 1e-45, -MAX_PLAN_MAGNITUDE, MAX_PLAN_MAGNITUDE, np.float32(np.pi), -1e-30, 12345.678])
    eta = message.eta.copy()
    eta.flat[: len(special)] = special
    message = WireMessage(1, 7, 3, eta, message.theta)
    (decoded,) = decode_all(NegotiationDecoder(KEY), NegotiationEncoder(1, KEY).encode(message, 0).frames)
    assert decoded.eta.dtype == np.float32 and decoded.eta.shape == (30, 3)
    assert np.array_equal(as_float32_bits(decoded.eta), as_float32_bits(message.eta))
    assert np.array_equal(as_float32_bits(decoded.theta), as_float32_bits(message.theta))
    assert (decoded.sender_id, decoded.step, decoded.round) == (1, 7, 3)


@pytest.mark.parametrize("encoding", ["paper", "float16", "float64", "knots:6"])
@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf, 2 * MAX_PLAN_MAGNITUDE], ids=["nan", "inf", "-inf", "beyond"])
def test_a_key_holders_plan_that_is_not_one_is_dropped_never_applied(encoding, value):
    """A faulty node holding the key signs a plan with a NaN, an infinity or a position 20,000 km away."""
    message = make_message(knots=30)
    eta = message.eta.copy()
    eta[0 if encoding.startswith("knots") else 17, 1] = value  # (knot 0 is always sent)
    frames = NegotiationEncoder(1, KEY, encoding=encoding).encode(WireMessage(1, 7, 3, eta, message.theta), 0).frames
    decoder = NegotiationDecoder(KEY)
    assert decode_all(decoder, frames) == []
    assert decoder.rejected["invalid_content"] == 1 and decoder.messages_decoded == 0


def test_decode_takes_bytes_only():
    with pytest.raises(TypeError, match="got int"):
        NegotiationDecoder(KEY).decode(5)  # bytes(5) would be five zero bytes


def test_float16_is_within_half_precision():
    message = make_message(knots=30)
    encoder = NegotiationEncoder(1, KEY, encoding="float16")
    (decoded,) = decode_all(NegotiationDecoder(KEY), encoder.encode(message, 0).frames)
    for original, received in ((message.eta, decoded.eta), (message.theta, decoded.theta)):
        tolerance = np.abs(original) * 2.0**-11 + 2.0**-24
        assert np.all(np.abs(received - original) <= tolerance)
        assert np.array_equal(received, original.astype(np.float16).astype(np.float32))


def test_knots_encoding_sends_fewer_knots_and_interpolates_linearly():
    assert knot_indices(30, 10).tolist() == [0, 3, 6, 9, 12, 16, 19, 22, 25, 29]
    line = np.linspace(0.0, 29.0, 30)
    eta = np.stack([line, 2 * line, -line], axis=1)
    message = WireMessage(2, 1, 0, eta, eta / 4)
    encoder = NegotiationEncoder(2, KEY, encoding="knots:10")
    encoded = encoder.encode(message, 0)
    assert encoded.payload_bits == 10 * 6 * 32
    (decoded,) = decode_all(NegotiationDecoder(KEY), encoded.frames)
    assert decoded.eta.shape == (30, 3)
    np.testing.assert_allclose(decoded.eta, eta, rtol=0, atol=1e-5)  # linear data: exact up to float32
    indices = knot_indices(30, 10)
    assert np.array_equal(as_float32_bits(decoded.theta[indices]), as_float32_bits(message.theta[indices]))


def test_encoding_specs_are_validated():
    assert str(Encoding.parse("knots:12")) == "knots:12"
    for bad in ("float8", "knots:1", "knots:x", "knots:300"):
        with pytest.raises(LinkConfigError, match="encoding"):
            Encoding.parse(bad)
    with pytest.raises(LinkError, match="shape"):
        WireMessage(1, 0, 0, np.zeros((5, 2)), np.zeros((5, 2)))
    with pytest.raises(LinkError, match="round"):
        WireMessage(1, 0, 256, np.zeros((5, 3)), np.zeros((5, 3)))


# ---------------------------------------------------------------- frames and the MTU


@pytest.mark.parametrize("limit", [MIN_FRAME_BYTES + 3, 64, 100, 200, MAX_FRAME_BYTES, None, 1500])
def test_frames_fit_the_frame_limit_and_reassemble(limit):
    message = make_message(knots=30)
    encoded = NegotiationEncoder(1, KEY).encode(message, 0, max_frame_bytes=limit)
    effective = MAX_FRAME_BYTES if limit is None else min(limit, MAX_FRAME_BYTES)
    assert all(len(frame) <= effective for frame in encoded.frames)
    data_per_frame = effective - MIN_FRAME_BYTES + 1
    assert len(encoded.frames) == -(-720 // data_per_frame)
    assert encoded.frame_bits > encoded.payload_bits
    (decoded,) = decode_all(NegotiationDecoder(KEY), encoded.frames)
    assert decoded.same_content(WireMessage(1, 7, 3, message.eta.astype(np.float32), message.theta.astype(np.float32)))


def test_frame_limit_below_the_smallest_frame_is_an_error():
    with pytest.raises(LinkError, match="smallest"):
        NegotiationEncoder(1, KEY).encode(make_message(), 0, max_frame_bytes=MIN_FRAME_BYTES - 1)
    with pytest.raises(LinkError, match="255"):
        NegotiationEncoder(1, KEY).encode(make_message(knots=3000), 0, max_frame_bytes=MIN_FRAME_BYTES)


def test_encoded_frames_cross_an_emulated_modem_and_decode():
    params = get_preset("acoustic_evologics_s2c_r")
    network = Network(fully_connected([1, 2], params), seed=0, position_of=lambda node, t: (100.0 * node, 0.0))
    encoder = NegotiationEncoder(1, KEY)
    message = make_message(sender=1)
    encoded = encoder.encode(message, 0, max_frame_bytes=params.fragment_capacity_bytes)
    network.offer(0, 1, 2, list(encoded.frames), message_id=encoded.message_id)
    (delivery,) = network.deliveries_until(10_000 * MS)
    decoder = NegotiationDecoder(KEY)
    (decoded,) = decode_all(decoder, delivery.fragments)
    assert np.array_equal(as_float32_bits(decoded.eta), as_float32_bits(message.eta))
    assert network.counters.payload_bits_delivered[2] == encoded.frame_bits
    (joined,) = NegotiationDecoder(KEY).decode(delivery.payload)
    assert joined.same_content(decoded)


def test_encoding_is_deterministic_and_timestamps_increase():
    message = make_message()
    first = NegotiationEncoder(1, KEY).encode(message, 5 * MS, 100).frames
    second = NegotiationEncoder(1, KEY).encode(message, 5 * MS, 100).frames
    assert first == second
    encoder = NegotiationEncoder(1, KEY)
    stamps = []
    for _ in range(3):
        for frame in encoder.encode(message, 0, 100).frames:  # same virtual time, still increasing
            stamps.append(int.from_bytes(frame[-12:-6], "little"))
    assert all(b > a for a, b in zip(stamps, stamps[1:]))


def test_frames_out_of_signing_order_count_as_replays():
    # MAVLink 2 signing needs strictly increasing timestamps per stream: a reordering
    # channel loses the late frames (the network keeps order unless reorder=True)
    frames = NegotiationEncoder(1, KEY).encode(make_message(), 0, 100).frames
    decoder = NegotiationDecoder(KEY)
    assert decode_all(decoder, frames[::-1]) == []
    assert decoder.rejected["replay"] == len(frames) - 1


def test_two_senders_interleaved_reassemble_separately():
    decoder = NegotiationDecoder(KEY)
    a = NegotiationEncoder(1, KEY).encode(make_message(sender=1, seed=1), 0, 100).frames
    b = NegotiationEncoder(2, KEY).encode(make_message(sender=2, seed=2), 0, 100).frames
    interleaved = [frame for pair in zip(a, b) for frame in pair]
    decoded = decode_all(decoder, interleaved)
    assert sorted(message.sender_id for message in decoded) == [1, 2]
    assert decoder.frames_rejected == 0


# ---------------------------------------------------------------- rejections


def unsigned_frame(message: WireMessage) -> bytes:
    dialect = load_dialect()
    mav = dialect.MAVLink(None, srcSystem=message.sender_id, srcComponent=191)
    data = list(np.asarray(message.eta[:2], dtype="<f4").tobytes()) + [0] * 216
    fragment = dialect.MAVLink_dmpc_trajectory_fragment_message(
        step=message.step, message_seq=0, horizon_knots=1, vehicle_id=message.sender_id,
        negotiation_round=message.round, fragment_index=0, fragment_count=1, encoding=0,
        encoding_param=0, data_len=24, data=data,
    )
    return bytes(fragment.pack(mav))


def test_unsigned_frames_are_rejected_and_counted():
    frame = unsigned_frame(make_message())
    assert load_dialect().MAVLink(None).parse_buffer(frame)  # a plain parser accepts it
    decoder = NegotiationDecoder(KEY)
    assert decoder.decode(frame) == []
    assert decoder.rejected["unsigned"] == 1


def test_wrong_key_is_rejected_and_counted():
    frames = NegotiationEncoder(1, "another-key").encode(make_message(), 0).frames
    decoder = NegotiationDecoder(KEY)
    assert decode_all(decoder, frames) == []
    assert decoder.rejected["bad_signature"] == len(frames)
    assert signing_key(KEY) != signing_key("another-key") and len(signing_key(KEY)) == 32


def test_replayed_frames_are_rejected_and_counted():
    encoder = NegotiationEncoder(1, KEY)
    old = encoder.encode(make_message(seed=1), 0).frames
    new = encoder.encode(make_message(seed=2), 50 * MS).frames
    decoder = NegotiationDecoder(KEY)
    assert len(decode_all(decoder, old)) == 1
    assert decode_all(decoder, old) == []  # the same frames again
    assert decoder.rejected["replay"] == len(old)
    assert len(decode_all(decoder, new)) == 1
    assert decode_all(decoder, old[:1]) == []  # an older frame after a newer one
    assert decoder.rejected["replay"] == len(old) + 1


def test_corrupted_frames_are_rejected_and_counted():
    (frame,) = NegotiationEncoder(1, KEY).encode(make_message(knots=2), 0).frames
    decoder = NegotiationDecoder(KEY)
    payload_flip = bytearray(frame)
    payload_flip[20] ^= 0x04
    assert decoder.decode(bytes(payload_flip)) == []
    assert decoder.rejected["crc"] == 1
    signature_flip = bytearray(frame)
    signature_flip[-1] ^= 0x80
    assert decoder.decode(bytes(signature_flip)) == []
    assert decoder.rejected["bad_signature"] == 1
    assert decoder.decode(frame[:-3]) == []
    assert decoder.rejected["truncated"] == 1
    assert len(decoder.decode(frame)) == 1  # the genuine frame still gets through


def test_signed_frames_of_other_messages_are_counted_as_unexpected():
    dialect = load_dialect()
    mav = dialect.MAVLink(None, srcSystem=1, srcComponent=191)
    mav.signing.secret_key = signing_key(KEY)
    mav.signing.sign_outgoing = True
    mav.signing.timestamp = 10**12
    heartbeat = dialect.MAVLink_heartbeat_message(12, 0, 0, 0, 0, 3).pack(mav)
    decoder = NegotiationDecoder(KEY)
    assert decoder.decode(heartbeat) == []
    assert decoder.rejected["unexpected_message"] == 1


# ---------------------------------------------------------------- property: nothing forged gets through


def _originals():
    first = make_message(sender=1, knots=2, seed=10)
    second = make_message(sender=2, knots=2, seed=11, step=99)
    frames = [
        NegotiationEncoder(1, KEY).encode(first, 0).frames[0],
        NegotiationEncoder(2, KEY).encode(second, 0).frames[0],
    ]
    multi = NegotiationEncoder(3, KEY).encode(make_message(sender=3, knots=30, seed=12), 0, 64).frames
    as_sent = [
        WireMessage(m.sender_id, m.step, m.round, m.eta.astype(np.float32), m.theta.astype(np.float32))
        for m in (first, second)
    ]
    return frames, list(multi), as_sent


ORIGINAL_FRAMES, MULTI_FRAGMENT_FRAMES, ORIGINAL_MESSAGES = _originals()
ALL_FRAMES = ORIGINAL_FRAMES + MULTI_FRAGMENT_FRAMES


@st.composite
def mutated_frames(draw) -> bytes:
    frame = bytearray(draw(st.sampled_from(ALL_FRAMES)))
    how = draw(st.sampled_from(["random", "flip", "forge", "truncate", "splice", "insert", "delete", "overwrite"]))
    if how == "random":
        prefix = draw(st.sampled_from([b"", b"\xfd", bytes(frame[:10])]))
        return prefix + draw(st.binary(max_size=300))
    if how == "flip":
        for position in draw(st.lists(st.integers(0, len(frame) * 8 - 1), min_size=1, max_size=4)):
            frame[position // 8] ^= 1 << (position % 8)
        return bytes(frame)
    if how == "forge":
        # change header/payload bytes and fix the CRC (anyone can): only the signature protects
        payload_end = 10 + frame[1]
        for position in draw(st.lists(st.integers(3, payload_end - 1), min_size=1, max_size=3)):
            frame[position] = draw(st.integers(0, 255))
        crc = load_dialect().x25crc(bytearray(frame[1:payload_end]))
        crc.accumulate(bytes([load_dialect().MAVLink_dmpc_trajectory_fragment_message.crc_extra]))
        frame[payload_end : payload_end + 2] = crc.crc.to_bytes(2, "little")
        return bytes(frame)
    if how == "truncate":
        return bytes(frame[: draw(st.integers(0, len(frame) - 1))])
    if how == "splice":
        other = draw(st.sampled_from(ALL_FRAMES))
        cut_here = draw(st.integers(0, len(frame)))
        cut_there = draw(st.integers(0, len(other)))
        return bytes(frame[:cut_here]) + other[cut_there:]
    position = draw(st.integers(0, len(frame) - 1))
    if how == "insert":
        return bytes(frame[:position]) + draw(st.binary(min_size=1, max_size=8)) + bytes(frame[position:])
    if how == "delete":
        return bytes(frame[:position]) + bytes(frame[position + draw(st.integers(1, 8)) :])
    frame[position] = draw(st.integers(0, 255))
    return bytes(frame)


# 10,000 mutated frames under ``make test-all`` (pytest --full), 1,000 in ``make test``.
@settings(max_examples=examples(full=10_000, default=1_000), deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(mutated_frames())
def test_decoder_never_raises_and_accepts_only_genuine_content(data):
    decoder = NegotiationDecoder(KEY)
    for message in decoder.decode(data):
        assert any(message.same_content(original) for original in ORIGINAL_MESSAGES)
    assert decoder.frames_rejected + decoder.frames_accepted >= 1 or data == b""


def test_dialect_generation_is_offline_and_regenerates_when_the_xml_is_newer(tmp_path):
    import os

    from links.negotiation.dialect import DIALECT_XML, generate, needs_generation

    module = tmp_path / "gen" / "dmpc.py"
    assert needs_generation(DIALECT_XML, module)
    generate(DIALECT_XML, module)
    assert "DMPC_TRAJECTORY_FRAGMENT" in module.read_text()
    assert not needs_generation(DIALECT_XML, module)
    older = DIALECT_XML.stat().st_mtime - 10
    os.utime(module, (older, older))
    assert needs_generation(DIALECT_XML, module)


def test_a_forged_frame_with_a_valid_crc_is_caught_by_the_signature():
    (frame,) = NegotiationEncoder(1, KEY).encode(make_message(knots=2), 0).frames
    forged = bytearray(frame)
    forged[10] ^= 0x01  # step field
    payload_end = 10 + forged[1]
    dialect = load_dialect()
    crc = dialect.x25crc(bytearray(forged[1:payload_end]))
    crc.accumulate(bytes([dialect.MAVLink_dmpc_trajectory_fragment_message.crc_extra]))
    forged[payload_end : payload_end + 2] = crc.crc.to_bytes(2, "little")
    decoder = NegotiationDecoder(KEY)
    assert decoder.decode(bytes(forged)) == []
    assert decoder.rejected["bad_signature"] == 1 and decoder.rejected["crc"] == 0
