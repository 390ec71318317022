"""Negotiation messages as signed MAVLink 2 frames of the project dialect.

A negotiation message is (sender id, control step, round, eta trajectory (K, 3),
theta consensus sequence (K, 3)). It is serialized to an application payload
by an *encoding*, the payload is cut into ``DMPC_TRAJECTORY_FRAGMENT`` frames
(``links/negotiation/dmpc.xml``) that fit a given frame size (the link's
``fragment_capacity_bytes``), and every frame is signed (MAVLink 2 signing,
SHA-256 of a 32-byte key).

Encodings (payload layout: eta row-major, then theta row-major, little endian)
----------------------------------------------------------------------------
``paper``
    float32 eta and theta at all K knots: ``K * 6 * 4`` bytes (K = 30: 720 bytes =
    5760 bits, the paper's 1.728 Mbit/s at 15 rounds per 50 ms). Decoding gives
    the float32 values back bit for bit.
``float64``
    double precision at all K knots: ``K * 6 * 8`` bytes. Lossless for the
    controllers' float64 trajectories: with the ``ideal`` preset the closed loop
    is then the in-process link's to the last bit (a test checks it).
``float16``
    IEEE half precision at all K knots: ``K * 6 * 2`` bytes. Relative error
    <= 2**-11; magnitudes above 65504 become inf.
``knots:M``
    float32 at M of the K knots (2 <= M <= 255), indices
    ``(i * (K - 1)) // (M - 1)`` for ``i = 0..M-1`` (first and last knot always
    included, exact integer arithmetic); ``min(M, K) * 6 * 4`` bytes. The receiver
    interpolates linearly (in float64, stored as float32) back to K knots; the sent
    knots come back bit for bit.
``quantised:M`` (or a mapping ``{kind: quantised, knots: M, position: {range, bits},
heading: {range, bits}}``)
    The same M knots as fixed-point values relative to the sender's first
    planned pose, with declared ranges and bit counts
    (:mod:`links.negotiation.quantise`): with the defaults (1 cm, 0.088 deg)
    ``12 + ceil((2M - 1) * 36 / 8)`` bytes, 62 for M = 6. Each value comes back
    within half a quantum; a value outside its range is rejected by the encoder.
    Interpolated back to K knots like ``knots:M``. A decoder accepts it only with
    the same layout configured (``NegotiationDecoder(..., encoding=...)``).

Decoded arrays are float32 (shape (K, 3)), float64 for ``float64`` and ``quantised``.

Frames and signing
------------------
Frame = 10 header + payload (15 fixed bytes + up to 240 data bytes, MAVLink 2
trailing-zero truncation applies) + 2 CRC + 13 signature bytes, so 41 to 280
bytes. The MAVLink system id is the sender's vehicle id. Signing timestamps
(10 us units since 2015-01-01) come from the virtual clock:
``timestamp_base + t_ns // 10_000``, never less than the previous one plus one,
so runs are reproducible to the bit and timestamps strictly increase per sender.

The decoder never raises on input bytes. It rejects, and counts by reason in
:attr:`NegotiationDecoder.rejected`: ``malformed`` (not a MAVLink 2 frame,
trailing bytes), ``truncated``, ``unknown_message``, ``crc``, ``unsigned``,
``bad_signature`` (wrong key, forged or corrupted signature), ``replay``
(signing timestamp not newer than the last accepted one on the same
(link id, system, component) stream), ``unexpected_message`` (validly signed
but not a DMPC fragment) and ``invalid_content`` (validly signed but
inconsistent fragment fields or payload size). It checks the signature itself
before pymavlink sees the frame, because pymavlink's ``check_signature``
records a stream's timestamp *before* it verifies the signature (a forged frame
with a future timestamp would then make genuine frames look like replays).
"""

from __future__ import annotations

import functools
import hashlib
import hmac
import struct
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Literal, NamedTuple, Optional, Union

import numpy as np

from links.errors import LinkConfigError, LinkError
from links.negotiation.dialect import load_dialect
from links.negotiation.native import wire as _wire
from links.negotiation.quantise import (
    DEFAULT_HEADING,
    DEFAULT_POSITION,
    QuantisedField,
    QuantisedLayout,
)

HEADER_BYTES = 10
CRC_BYTES = 2
SIGNATURE_BYTES = 13
FRAME_OVERHEAD_BYTES = HEADER_BYTES + CRC_BYTES + SIGNATURE_BYTES
FRAGMENT_FIELDS_BYTES = 15  # step u32, message_seq u16, horizon_knots u16, 7 x u8
MAX_DATA_BYTES = 240
MAX_FRAME_BYTES = FRAME_OVERHEAD_BYTES + FRAGMENT_FIELDS_BYTES + MAX_DATA_BYTES  # 280
MIN_FRAME_BYTES = FRAME_OVERHEAD_BYTES + FRAGMENT_FIELDS_BYTES + 1  # 41
MAX_FRAGMENTS = 255

MAVLINK2_MAGIC = 0xFD
SIGNED_FLAG = 0x01
COMPONENT_ID = 191  # MAV_COMP_ID_ONBOARD_COMPUTER

SIGNING_UNITS_PER_S = 100_000  # 10 us
NS_PER_SIGNING_UNIT = 10_000
SIGNING_EPOCH_UNIX_S = 1_420_070_400  # 2015-01-01T00:00:00Z
DEFAULT_TIMESTAMP_BASE = (1_767_225_600 - SIGNING_EPOCH_UNIX_S) * SIGNING_UNITS_PER_S  # 2026-01-01
"""Signing timestamp at virtual time 0: a fixed date, so runs are reproducible."""

ENCODING_IDS = MappingProxyType({"paper": 0, "float16": 1, "knots": 2, "float64": 3, "quantised": 4})
#: Encodings that send M of the K knots (``encoding_param`` = M on the wire).
_KNOT_SUBSET_ENCODINGS = ("knots", "quantised")
ENCODING_NAMES = MappingProxyType({value: name for name, value in ENCODING_IDS.items()})
REJECT_REASONS = (
    "malformed",
    "truncated",
    "unknown_message",
    "crc",
    "unsigned",
    "bad_signature",
    "replay",
    "unexpected_message",
    "invalid_content",
)


def signing_key(key: Union[str, bytes]) -> bytes:
    """The 32-byte MAVLink 2 secret key for a scenario key string: ``sha256(key)``.

    Parameters
    ----------
    key
        A key string (UTF-8) or bytes; a 32-byte ``bytes`` is still hashed, so
        the same string always gives the same key.
    """
    raw = key.encode("utf-8") if isinstance(key, str) else bytes(key)
    return hashlib.sha256(raw).digest()


# --------------------------------------------------------------------------- encodings


#: Encodings that send every knot, and their wire dtype.
_WHOLE_TRAJECTORY_DTYPES = {"paper": "<f4", "float64": "<f8", "float16": "<f2"}


@dataclass(frozen=True)
class Encoding:
    """A payload encoding: ``paper``, ``float64``, ``float16``, ``knots`` or ``quantised`` (with ``knots`` = M)."""

    name: Literal["paper", "float64", "float16", "knots", "quantised"]
    knots: int = 0
    layout: Optional[QuantisedLayout] = None

    @classmethod
    def parse(cls, spec: Union[str, Mapping, Encoding], path: str = "encoding") -> Encoding:
        """``"paper"``, ``"float64"``, ``"float16"``, ``"knots:M"``, ``"quantised:M"`` or a quantised mapping.

        Raises
        ------
        links.errors.LinkConfigError
            Naming ``path`` (and the field) and the known encodings.
        """
        if isinstance(spec, Encoding):
            return spec
        if isinstance(spec, Mapping):
            return cls._parse_quantised(spec, path)
        text = str(spec).strip()
        if text in _WHOLE_TRAJECTORY_DTYPES:
            return cls(text)
        name, colon, count_text = text.partition(":")
        if colon and name in _KNOT_SUBSET_ENCODINGS:
            count = _knot_count(count_text)
            if count is None:
                raise LinkConfigError(f"{path}: {name}:M needs an integer 2 <= M <= 255, got {spec!r}")
            if name == "knots":
                return cls("knots", count)
            return cls("quantised", count, QuantisedLayout(count))
        raise LinkConfigError(
            f"{path}: unknown encoding {spec!r}; known: paper, float64, float16, knots:M, quantised:M "
            "(or a mapping {kind: quantised, knots: M, position: {range, bits}, heading: {range, bits}})")

    @classmethod
    def _parse_quantised(cls, spec: Mapping, path: str) -> Encoding:
        unknown = sorted(set(spec) - {"kind", "knots", "position", "heading"})
        if spec.get("kind") != "quantised" or unknown:
            raise LinkConfigError(f"{path}: a mapping encoding is {{kind: quantised, knots, position, heading}}, got {dict(spec)!r}")
        count = _knot_count(spec.get("knots"))
        if count is None:
            raise LinkConfigError(f"{path}.knots: expected an integer 2 <= M <= 255, got {spec.get('knots')!r}")
        position = QuantisedField.parse(spec.get("position", DEFAULT_POSITION.describe()), f"{path}.position", "m")
        heading = QuantisedField.parse(spec.get("heading", DEFAULT_HEADING.describe()), f"{path}.heading", "rad")
        return cls("quantised", count, QuantisedLayout(count, position, heading))

    def __str__(self) -> str:
        if self.name == "quantised":
            layout = self.layout
            return (f"quantised:{self.knots} (positions +-{layout.position.range:g} m in {layout.position.bits} bits, "
                    f"headings +-{layout.heading.range:g} rad in {layout.heading.bits} bits)")
        return f"knots:{self.knots}" if self.name == "knots" else self.name

    def payload_bytes(self, horizon_knots: int) -> int:
        """Payload size for a trajectory of ``horizon_knots`` knots."""
        if self.name == "knots":
            return min(self.knots, horizon_knots) * 24
        if self.name == "quantised":
            return self.layout.payload_bytes(len(self.sent_knots(horizon_knots)))
        return horizon_knots * 6 * np.dtype(_WHOLE_TRAJECTORY_DTYPES[self.name]).itemsize

    def sent_knots(self, horizon_knots: int) -> np.ndarray:
        """:func:`knot_indices` of this encoding's M for a horizon of ``horizon_knots`` (read-only)."""
        return _knot_tables(horizon_knots, self.knots)[0]

    def _tables(self, horizon_knots: int) -> tuple[np.ndarray, _Interpolation]:
        return _knot_tables(horizon_knots, self.knots)


@functools.lru_cache(maxsize=256)
def _knot_tables(horizon_knots: int, sent_knots: int) -> tuple[np.ndarray, _Interpolation]:
    """The sent knots of M = ``sent_knots`` in a horizon of K and their :class:`_Interpolation`, built once per (K, M):
    a decoder makes a new :class:`Encoding` for each ``knots:M`` message, so a cache per instance would be empty."""
    indices = knot_indices(horizon_knots, sent_knots)
    indices.setflags(write=False)
    return indices, _Interpolation.between(indices, horizon_knots)


def _knot_count(value: object) -> Optional[int]:
    """M of ``knots:M`` / ``quantised:M`` if it is an integer 2..255, else None."""
    if isinstance(value, bool):
        return None
    try:
        count = int(value)
    except (TypeError, ValueError):
        return None
    return count if 2 <= count <= 255 and str(value).strip().lstrip("+").isdigit() else None


def knot_indices(horizon_knots: int, sent_knots: int) -> np.ndarray:
    """Indices of the knots ``knots:M`` transmits (first and last always)."""
    count = min(sent_knots, horizon_knots)
    if count <= 1:
        return np.zeros(1, dtype=np.int64)
    return np.array([(i * (horizon_knots - 1)) // (count - 1) for i in range(count)], dtype=np.int64)


@dataclass(frozen=True, eq=False)
class WireMessage:
    """What one agent tells its neighbours in one negotiation round.

    Attributes
    ----------
    sender_id
        Vehicle id, 0..255 (also the MAVLink system id).
    step
        Control step, 0..2**32-1.
    round
        Negotiation round within the step, 0..255.
    eta
        Predicted trajectory, shape (K, 3) (K = 1..65535).
    theta
        Consensus sequence, shape (K, 3).
    """

    sender_id: int
    step: int
    round: int
    eta: np.ndarray
    theta: np.ndarray

    def __post_init__(self) -> None:
        sender_id, step, negotiation_round, eta, theta = self.sender_id, self.step, self.round, self.eta, self.theta
        # (the usual message -- Python ints in range, float64 arrays (K, 3) alike -- passes one test; anything
        # else takes the checks below, which name what is wrong: a message is made for every send)
        if (type(sender_id) is int and type(step) is int and type(negotiation_round) is int
                and 0 <= sender_id <= 255 and 0 <= step <= 0xFFFFFFFF and 0 <= negotiation_round <= 255
                and type(eta) is np.ndarray and type(theta) is np.ndarray and eta.dtype == theta.dtype == np.float64
                and eta.ndim == 2 and eta.shape == theta.shape and eta.shape[1] == 3 and 1 <= eta.shape[0] <= 65535):
            return
        _check_int("sender_id", self.sender_id, 0, 255)
        _check_int("step", self.step, 0, 2**32 - 1)
        _check_int("round", self.round, 0, 255)
        eta = np.asarray(self.eta)
        theta = np.asarray(self.theta)
        for name, array in (("eta", eta), ("theta", theta)):
            if array.ndim != 2 or array.shape[1] != 3 or not 1 <= array.shape[0] <= 65535:
                raise LinkError(f"negotiation message {name}: expected shape (K, 3), 1 <= K <= 65535, got {array.shape}")
            if array.dtype.kind not in "fium":  # (np.floating or np.integer, timedelta64 included, as np.issubdtype)
                raise LinkError(f"negotiation message {name}: expected numbers, got dtype {array.dtype}")
        if eta.shape != theta.shape:
            raise LinkError(f"negotiation message: eta {eta.shape} and theta {theta.shape} differ in shape")
        object.__setattr__(self, "eta", eta)
        object.__setattr__(self, "theta", theta)

    @property
    def horizon_knots(self) -> int:
        """K."""
        return int(self.eta.shape[0])

    def same_content(self, other: WireMessage) -> bool:
        """Exactly equal ids, shapes, dtypes and array bytes."""
        return (
            (self.sender_id, self.step, self.round) == (other.sender_id, other.step, other.round)
            and self.eta.dtype == other.eta.dtype
            and self.theta.dtype == other.theta.dtype
            and self.eta.shape == other.eta.shape
            and self.eta.tobytes() == other.eta.tobytes()
            and self.theta.tobytes() == other.theta.tobytes()
        )


def _check_int(name: str, value: object, low: int, high: int) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not low <= value <= high:
        raise LinkError(f"negotiation message {name}: expected an integer in [{low}, {high}], got {value!r}")


def encode_payload(message: WireMessage, encoding: Union[str, Encoding] = "paper") -> bytes:
    """The application payload of ``message`` (what :func:`payload_bits` counts)."""
    chosen = Encoding.parse(encoding)
    if chosen.name == "quantised":
        indices = chosen.sent_knots(message.horizon_knots)
        return chosen.layout.encode(message.eta, message.theta, indices)
    if chosen.name in _WHOLE_TRAJECTORY_DTYPES:
        parts = (message.eta, message.theta)
        dtype = _WHOLE_TRAJECTORY_DTYPES[chosen.name]
    else:
        indices = chosen.sent_knots(message.horizon_knots)
        parts = (message.eta[indices], message.theta[indices])
        dtype = "<f4"
    with np.errstate(over="ignore"):
        return b"".join(np.ascontiguousarray(part, dtype=dtype).tobytes() for part in parts)


def decode_payload(payload: bytes, encoding: Encoding, horizon_knots: int) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`encode_payload`: float32 (K, 3) eta and theta.

    Raises
    ------
    links.errors.LinkError
        If the payload size does not match the encoding and K, or the payload
        is not a plan: a NaN or infinite value, or one beyond the declared
        range of every field, :data:`MAX_PLAN_MAGNITUDE` (in any encoding), a
        quantised payload its layout cannot produce (padding bits set:
        :meth:`~links.negotiation.quantise.QuantisedLayout.decode`). Such a
        payload comes only from a faulty key holder and must never reach an agent.
    """
    expected = encoding.payload_bytes(horizon_knots)
    if len(payload) != expected:
        raise LinkError(f"payload has {len(payload)} bytes, {encoding} with K={horizon_knots} needs {expected}")
    if encoding.name in _WHOLE_TRAJECTORY_DTYPES:
        dtype = _WHOLE_TRAJECTORY_DTYPES[encoding.name]
        out_dtype = np.float64 if encoding.name == "float64" else np.float32
        values = np.frombuffer(payload, dtype=dtype).reshape(2, horizon_knots, 3).astype(out_dtype)
        return _plan(values[0].copy(), values[1].copy(), encoding)
    indices, interpolation = encoding._tables(horizon_knots)
    if encoding.name == "quantised":
        return interpolation.plan(encoding.layout.decode_knots(payload, len(indices)), np.float64, encoding)
    return interpolation.plan(np.frombuffer(payload, dtype="<f4").reshape(2, len(indices), 3), np.float32, encoding)


MAX_PLAN_MAGNITUDE = 1.0e7
"""Declared range of every field of a received plan (N, E in m, psi in rad): beyond it float32 cannot hold a centimetre."""


def _plan(eta: np.ndarray, theta: np.ndarray, encoding: Encoding) -> tuple[np.ndarray, np.ndarray]:
    """``eta``, ``theta`` if every value is finite and within :data:`MAX_PLAN_MAGNITUDE`, else LinkError."""
    with np.errstate(invalid="ignore"):
        if (np.abs(eta) <= MAX_PLAN_MAGNITUDE).all() and (np.abs(theta) <= MAX_PLAN_MAGNITUDE).all():  # (NaN: False)
            return eta, theta
        bad = ~(np.abs(eta) <= MAX_PLAN_MAGNITUDE) | ~(np.abs(theta) <= MAX_PLAN_MAGNITUDE)
    raise LinkError(f"{encoding} payload is not a plan: {int(bad.sum())} value(s) NaN, infinite or beyond "
                    f"+-{MAX_PLAN_MAGNITUDE:g}")


class _Interpolation(NamedTuple):
    """Linear interpolation from the sent knots to all K, as :func:`numpy.interp` computes it, every column at once.

    For a knot ``x`` between sent knots ``xp[j] < x < xp[j + 1]``, ``numpy.interp`` gives
    ``(fp[j+1] - fp[j]) / (xp[j+1] - xp[j]) * (x - xp[j]) + fp[j]`` in float64 (and ``fp[j]`` at a
    sent knot); the C layer (``links.negotiation._wire.interpolate_plan``) does the same
    operations in the same order, so :meth:`full` is :func:`_interpolated` to the bit for finite
    values (a test checks it). A non-finite value goes through :func:`_interpolated` (numpy's own
    NaN fallbacks).

    The tables index the flattened arrays (eta then theta, row by row, N E psi).
    """

    indices: np.ndarray  # the sent knots
    horizon_knots: int
    places: np.ndarray  # int64 (3, n), per value at a knot not sent: the flat places of fp[j] and fp[j + 1]
    # in the sent values, and its own in the full (2, K, 3) values
    weights: np.ndarray  # float64 (2, n): its x - xp[j] and xp[j+1] - xp[j]
    sent_places: np.ndarray  # int64: flat places of the sent values in the full (2, K, 3) values

    @classmethod
    def between(cls, indices: np.ndarray, horizon_knots: int) -> _Interpolation:
        gaps = np.setdiff1d(np.arange(horizon_knots), indices)
        below = np.searchsorted(indices, gaps, side="right") - 1 if gaps.size else np.zeros(0, dtype=np.intp)
        points = indices.astype(np.float64)
        offset = gaps.astype(np.float64) - points[below] if gaps.size else np.zeros(0)
        span = points[below + 1] - points[below] if gaps.size else np.zeros(0)
        m, column = len(indices), np.arange(3)

        def places(knots: np.ndarray, per_part: int) -> np.ndarray:  # (2, len(knots), 3) flattened
            return (np.arange(2)[:, None, None] * per_part * 3 + knots[None, :, None] * 3 + column).ravel()

        def per_value(values: np.ndarray) -> np.ndarray:
            return np.broadcast_to(values[None, :, None], (2, len(values), 3)).ravel()

        table = np.stack([places(below, m), places(below + 1, m), places(gaps, horizon_knots)]).astype(np.int64)
        weights = np.stack([per_value(offset), per_value(span)]).astype(np.float64)
        return cls(indices, horizon_knots, table, weights, places(indices, horizon_knots).astype(np.int64))

    def full(self, sent: np.ndarray, dtype) -> tuple[np.ndarray, np.ndarray]:
        """eta and theta at all K knots from their values ``sent`` (2, M, 3) at the sent knots."""
        eta, theta, _ = self._full(sent, dtype)
        return eta, theta

    def plan(self, sent: np.ndarray, dtype, encoding: Encoding) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`full`, checked as :func:`_plan` checks a received plan (LinkError if it is not one)."""
        eta, theta, checked = self._full(sent, dtype)
        return (eta, theta) if checked else _plan(eta, theta, encoding)

    def _full(self, sent: np.ndarray, dtype) -> tuple[np.ndarray, np.ndarray, bool]:
        """:meth:`full`, and whether the C layer found every value within :data:`MAX_PLAN_MAGNITUDE`
        (float64 only: a float32 plan is checked as float32, by :func:`_plan`)."""
        values = np.ascontiguousarray(sent, dtype=np.float64)
        full = np.empty((2, self.horizon_knots, 3))
        wide = np.dtype(dtype) == np.float64
        status = _wire.interpolate_plan(values, self.places, self.weights, self.sent_places, full,
                                        MAX_PLAN_MAGNITUDE if wide else np.inf)
        if status == 1:  # a value not finite
            eta, theta = _interpolated(sent, self.indices, self.horizon_knots, dtype)
            return eta, theta, False
        if not wide:
            full = full.astype(dtype)
        return full[0], full[1], status == 0 and wide


def _interpolated(sent: np.ndarray, indices: np.ndarray, horizon_knots: int, dtype) -> tuple[np.ndarray, np.ndarray]:
    """eta and theta at all K knots from their values ``sent`` (2, M, 3) at knots ``indices``, linearly."""
    if len(indices) == horizon_knots:
        return sent[0].astype(dtype), sent[1].astype(dtype)
    grid = np.arange(horizon_knots, dtype=np.float64)
    full = np.empty((2, horizon_knots, 3), dtype=dtype)
    for which in range(2):
        for column in range(3):
            full[which, :, column] = np.interp(grid, indices, sent[which, :, column].astype(np.float64))
        full[which, indices, :] = sent[which]  # sent knots exactly
    return full[0], full[1]


def payload_bits(message: WireMessage, encoding: Union[str, Encoding] = "paper") -> int:
    """Application payload bits of ``message`` in ``encoding`` (no MAVLink framing).

    ``paper`` with K = 30 gives ``30 * 6 * 32 = 5760``.
    """
    return 8 * Encoding.parse(encoding).payload_bytes(message.horizon_knots)


# --------------------------------------------------------------------------- encoder


@dataclass(frozen=True)
class EncodedMessage:
    """The frames of one negotiation message.

    Attributes
    ----------
    message_id
        The per-sender sequence number in the frames (0..65535, wraps).
    frames
        Signed MAVLink 2 frames, in fragment order; offer them to the network as
        the fragment list.
    payload_bits
        Application payload bits (see :func:`payload_bits`).
    encoding
        The encoding used.
    """

    message_id: int
    frames: tuple[bytes, ...]
    payload_bits: int
    encoding: Encoding

    @property
    def frame_bits(self) -> int:
        """Bits of all frames (payload + MAVLink header, CRC and signature)."""
        return 8 * sum(len(frame) for frame in self.frames)


def frame_sizes(encoding: Union[str, Mapping, Encoding], horizon_knots: int,
                max_frame_bytes: Optional[int] = None) -> list[int]:
    """Bytes of each frame of one message, at most (MAVLink 2 may truncate trailing zero bytes).

    What a TDMA slot must carry (:func:`links.modem.mac.tdma_schedule`): the
    same split into frames as :meth:`NegotiationEncoder.encode` makes.
    """
    payload = Encoding.parse(encoding).payload_bytes(horizon_knots)
    chunk = fragment_data_bytes(max_frame_bytes, payload)
    pieces = [min(chunk, payload - start) for start in range(0, payload, chunk)] or [0]
    return [FRAME_OVERHEAD_BYTES + FRAGMENT_FIELDS_BYTES + piece for piece in pieces]


def fragment_data_bytes(max_frame_bytes: Optional[int], payload_bytes: int) -> int:
    """Payload bytes per fragment when frames may have at most ``max_frame_bytes`` (None: the MAVLink limit).

    Raises
    ------
    links.errors.LinkError
        If the limit is below the smallest signed DMPC frame, or a payload of
        ``payload_bytes`` would need more than :data:`MAX_FRAGMENTS` frames.
    """
    frame_limit = MAX_FRAME_BYTES if max_frame_bytes is None else min(int(max_frame_bytes), MAX_FRAME_BYTES)
    if frame_limit < MIN_FRAME_BYTES:
        raise LinkError(f"max_frame_bytes {max_frame_bytes} is below the smallest signed DMPC frame ({MIN_FRAME_BYTES} bytes)")
    chunk = frame_limit - FRAME_OVERHEAD_BYTES - FRAGMENT_FIELDS_BYTES
    needed = -(-payload_bytes // chunk)
    if needed > MAX_FRAGMENTS:
        raise LinkError(f"a message of {payload_bytes} bytes needs {needed} frames of at most {frame_limit} bytes; "
                        f"a message may have {MAX_FRAGMENTS}")
    return chunk


class NegotiationEncoder:
    """Turns one sender's negotiation messages into signed, fragmented frames.

    Parameters
    ----------
    sender_id
        Vehicle id (0..255), used as the MAVLink system id.
    key
        Scenario key string (or bytes); the secret is :func:`signing_key` of it.
    encoding
        ``"paper"``, ``"float16"`` or ``"knots:M"``.
    link_id
        MAVLink 2 signing link id (0..255).
    timestamp_base
        Signing timestamp at virtual time 0 (10 us units since 2015-01-01).
    """

    def __init__(
        self,
        sender_id: int,
        key: Union[str, bytes],
        *,
        encoding: Union[str, Encoding] = "paper",
        link_id: int = 0,
        timestamp_base: int = DEFAULT_TIMESTAMP_BASE,
    ) -> None:
        _check_int("sender_id", sender_id, 0, 255)
        _check_int("link_id", link_id, 0, 255)
        if not 0 <= timestamp_base < 2**47:
            raise LinkError(f"timestamp_base must be in [0, 2**47), got {timestamp_base}")
        self._dialect = load_dialect()
        self._sender_id = int(sender_id)
        self._encoding = Encoding.parse(encoding)
        self._timestamp_base = int(timestamp_base)
        self._mav = self._dialect.MAVLink(None, srcSystem=self._sender_id, srcComponent=COMPONENT_ID)
        self._mav.signing.secret_key = signing_key(key)
        self._mav.signing.sign_outgoing = True
        self._mav.signing.link_id = int(link_id)
        self._mav.signing.timestamp = 0
        self._next_message_id = 0
        self._fragment_msgid = self._dialect.MAVLINK_MSG_ID_DMPC_TRAJECTORY_FRAGMENT
        # (the frames' header past the sequence number: system, component, message id, CRC extra)
        self._frame_header = (self._sender_id, COMPONENT_ID, self._fragment_msgid,
                              self._dialect.MAVLink_dmpc_trajectory_fragment_message.crc_extra)
        self._encoding_fields = (ENCODING_IDS[self._encoding.name], self._encoding.knots)
        fixed = self._dialect.MAVLink_dmpc_trajectory_fragment_message.unpacker.size - MAX_DATA_BYTES
        if fixed != _FRAGMENT_FIELDS.size:
            raise LinkError(f"dialect DMPC_TRAJECTORY_FRAGMENT has {fixed} bytes of fixed fields, the encoder packs "
                            f"{_FRAGMENT_FIELDS.size}: regenerate links/negotiation/_generated")

    @property
    def encoding(self) -> Encoding:
        """The encoding this encoder uses."""
        return self._encoding

    def encode(self, message: WireMessage, t_ns: int, max_frame_bytes: Optional[int] = None) -> EncodedMessage:
        """Frames of ``message`` sent at virtual time ``t_ns``, each at most ``max_frame_bytes``.

        Parameters
        ----------
        message
            Its ``sender_id`` must be this encoder's.
        t_ns
            Virtual time (sets the signing timestamp; non-decreasing per encoder).
        max_frame_bytes
            Largest frame allowed (a link's ``fragment_capacity_bytes``); ``None``
            or anything above 280 means full 280-byte frames.

        Raises
        ------
        links.errors.LinkError
            Wrong sender, frame size below 41 bytes, or more than 255 fragments needed.

        The frames are byte for byte what pymavlink's ``MAVLink_message.pack`` makes (a test
        checks it): the C layer builds each up to its signature (MAVLink 2 truncation of
        trailing zero bytes, header, CRC-16/MCRF4XX with the message's CRC extra, link id
        and signing timestamp), then the first 6 bytes of ``sha256(key + frame)`` are
        appended. The signing timestamp and the sequence number count up by one a frame.
        """
        if message.sender_id != self._sender_id:
            raise LinkError(f"encoder of vehicle {self._sender_id} got a message from {message.sender_id}")
        payload = encode_payload(message, self._encoding)
        chunk = fragment_data_bytes(max_frame_bytes, len(payload))
        mav = self._mav
        signing = mav.signing
        signing.timestamp = max(signing.timestamp, self._timestamp_base + int(t_ns) // NS_PER_SIGNING_UNIT)
        message_id = self._next_message_id
        self._next_message_id = (message_id + 1) % 65536
        fields = (message.step, message_id, message.horizon_knots, self._sender_id, message.round, *self._encoding_fields)
        bodies = _wire.unsigned_frames(payload, chunk, fields, (mav.seq, *self._frame_header),
                                       (signing.link_id, signing.timestamp))
        frames = tuple([body + hashlib.sha256(signing.secret_key + body).digest()[:6] for body in bodies])
        signing.timestamp += len(frames)
        mav.seq = (mav.seq + len(frames)) % 256
        return EncodedMessage(message_id=message_id, frames=frames, payload_bits=8 * len(payload), encoding=self._encoding)


#: The fixed fields of ``DMPC_TRAJECTORY_FRAGMENT`` (``dmpc.xml``, wire order), before its 240-byte data field.
_FRAGMENT_FIELDS = struct.Struct("<IHHBBBBBBB")


class _FragmentFields(NamedTuple):
    """A received ``DMPC_TRAJECTORY_FRAGMENT``'s fields (what the decoder reads of pymavlink's message)."""

    step: int
    message_seq: int
    horizon_knots: int
    vehicle_id: int
    negotiation_round: int
    fragment_index: int
    fragment_count: int
    encoding: int
    encoding_param: int
    data_len: int
    data: bytes


def _fragment_fields(frame: bytes, payload_length: int) -> _FragmentFields:
    """The fields of a checked frame's payload, zero-padded to its full size as pymavlink's ``decode`` does."""
    size = _FRAGMENT_FIELDS.size + MAX_DATA_BYTES
    payload = frame[HEADER_BYTES:HEADER_BYTES + payload_length][:size].ljust(size, b"\0")
    return _FragmentFields(*_FRAGMENT_FIELDS.unpack_from(payload), payload[_FRAGMENT_FIELDS.size:])


# --------------------------------------------------------------------------- decoder


@dataclass
class _Reassembly:
    header: tuple  # (step, round, horizon_knots, encoding, encoding_param, fragment_count)
    pieces: dict


class NegotiationDecoder:
    """Verifies, reassembles and decodes negotiation frames for one receiver.

    Parameters
    ----------
    key
        Scenario key string (or bytes), as given to the encoders.
    max_pending
        Incomplete messages kept for reassembly; the oldest is dropped beyond
        this (counted in :attr:`incomplete_evicted`).
    encoding
        The scenario's encoding. Frames in a self-describing encoding (paper,
        float64, float16, knots) decode whatever it is; a ``quantised`` frame
        decodes only with a quantised ``encoding`` of the same M here (its
        ranges and bits are not on the wire), else it is ``invalid_content``.
    """

    def __init__(self, key: Union[str, bytes], *, max_pending: int = 64,
                 encoding: Union[str, Mapping, Encoding, None] = None) -> None:
        if max_pending < 1:
            raise LinkError(f"max_pending must be >= 1, got {max_pending}")
        configured = None if encoding is None else Encoding.parse(encoding)
        self._quantised = configured if configured is not None and configured.name == "quantised" else None
        self._dialect = load_dialect()
        self._key = signing_key(key)
        self._mav = self._dialect.MAVLink(None)
        self._mav.signing.secret_key = self._key
        self._mav.signing.allow_unsigned_callback = None
        self._fragment_msgid = self._dialect.MAVLINK_MSG_ID_DMPC_TRAJECTORY_FRAGMENT
        self._max_pending = max_pending
        self._stream_timestamps: dict[tuple[int, int, int], int] = {}
        self._pending: dict[tuple[int, int], _Reassembly] = {}
        self._rejected = dict.fromkeys(REJECT_REASONS, 0)
        self.frames_accepted = 0
        self.messages_decoded = 0
        self.incomplete_evicted = 0

    @property
    def rejected(self) -> Mapping[str, int]:
        """Rejected frames by reason (all of :data:`REJECT_REASONS` present)."""
        return MappingProxyType(dict(self._rejected))

    @property
    def frames_rejected(self) -> int:
        """Total rejected frames."""
        return sum(self._rejected.values())

    def decode(self, frame_bytes: bytes) -> list[WireMessage]:
        """Feed one delivered fragment (one or more concatenated frames).

        ``decoder.decode(delivery.payload)`` (all fragments of a network delivery
        joined) works as well as feeding ``delivery.fragments`` one by one.

        Parameters
        ----------
        frame_bytes
            Bytes as delivered by the network.

        Returns
        -------
        list of WireMessage
            Messages completed by these frames (usually zero or one). Never raises
            for bad bytes: rejections are counted in :attr:`rejected`.

        Raises
        ------
        TypeError
            If ``frame_bytes`` is not bytes-like (``bytes(5)`` would be five zero bytes).
        """
        if not isinstance(frame_bytes, (bytes, bytearray, memoryview)):
            raise TypeError(f"decode() takes the bytes the network delivered, got {type(frame_bytes).__name__}")
        buffer = bytes(frame_bytes)
        completed: list[WireMessage] = []
        position = 0
        while position < len(buffer):
            if buffer[position] != MAVLINK2_MAGIC:
                self._rejected["malformed"] += 1
                break
            if len(buffer) - position < HEADER_BYTES:
                self._rejected["truncated"] += 1
                break
            payload_length = buffer[position + 1]
            incompat_flags = buffer[position + 2]
            if incompat_flags & ~SIGNED_FLAG:
                self._rejected["malformed"] += 1
                break
            signed = bool(incompat_flags & SIGNED_FLAG)
            total = HEADER_BYTES + payload_length + CRC_BYTES + (SIGNATURE_BYTES if signed else 0)
            if len(buffer) - position < total:
                self._rejected["truncated"] += 1
                break
            frame = buffer[position : position + total]
            position += total
            try:
                message = self._accept_frame(frame, payload_length, signed)
            except Exception:  # the decoder must never raise on bytes; count and go on
                self._rejected["malformed"] += 1
                continue
            if message is not None:
                completed.append(message)
        return completed

    def _reject(self, reason: str) -> None:
        self._rejected[reason] += 1

    def _accept_frame(self, frame: bytes, payload_length: int, signed: bool) -> Optional[WireMessage]:
        message_type_id = frame[7] | (frame[8] << 8) | (frame[9] << 16)
        message_type = self._dialect.mavlink_map.get(message_type_id)
        if message_type is None:
            self._reject("unknown_message")
            return None
        crc = self._dialect.x25crc(bytearray(frame[1 : HEADER_BYTES + payload_length]))
        crc.accumulate(struct.pack("B", message_type.crc_extra))
        sent_crc = int.from_bytes(frame[HEADER_BYTES + payload_length : HEADER_BYTES + payload_length + 2], "little")
        if crc.crc != sent_crc:
            self._reject("crc")
            return None
        if not signed:
            self._reject("unsigned")
            return None
        expected_signature = hashlib.sha256(self._key + frame[:-6]).digest()[:6]
        if not hmac.compare_digest(expected_signature, frame[-6:]):
            self._reject("bad_signature")
            return None
        source_system, source_component = frame[5], frame[6]
        stream = (frame[-13], source_system, source_component)
        timestamp = int.from_bytes(frame[-12:-6], "little")
        last = self._stream_timestamps.get(stream)
        if last is not None and timestamp <= last:
            self._reject("replay")
            return None
        if message_type_id == self._fragment_msgid:  # (what pymavlink's decode would say, without its objects)
            if not self._signing_accepts(stream, timestamp):
                self._reject("replay")
                return None
            self._stream_timestamps[stream] = timestamp
            return self._reassemble(_fragment_fields(frame, payload_length), source_system)
        try:
            decoded = self._mav.decode(bytearray(frame))
        except self._dialect.MAVError as error:
            self._reject("replay" if "signature" in str(error) else "malformed")
            return None
        self._stream_timestamps[stream] = timestamp
        if not getattr(decoded, "_signed", False):
            self._reject("unsigned")
            return None
        self._reject("unexpected_message")
        return None

    def _signing_accepts(self, stream: tuple[int, int, int], timestamp: int) -> bool:
        """pymavlink's signing state after its ``decode`` of a frame whose signature is good (checked already).

        ``MAVLink.check_signature``'s rules and counters, on the same state: a known stream's
        timestamp must grow; a new stream's may be at most one minute behind the newest
        timestamp seen. Rejected, it is pymavlink's ``Invalid signature`` (here: ``replay``).
        """
        signing = self._mav.signing
        signing.sig_count += 1
        streams = signing.stream_timestamps
        if stream in streams:
            accepted = timestamp > streams[stream]
        else:
            accepted = timestamp + 6000 * 1000 >= signing.timestamp
        if not accepted:
            signing.badsig_count += 1
            return False
        streams[stream] = timestamp
        signing.timestamp = max(signing.timestamp, timestamp)
        signing.goodsig_count += 1
        return True

    def _reassemble(self, fragment: object, source_system: int) -> Optional[WireMessage]:
        name = ENCODING_NAMES.get(fragment.encoding)
        valid = (
            fragment.vehicle_id == source_system
            and 1 <= fragment.fragment_count <= MAX_FRAGMENTS
            and fragment.fragment_index < fragment.fragment_count
            and fragment.data_len <= MAX_DATA_BYTES
            and fragment.horizon_knots >= 1
            and name is not None
            and ((name in _KNOT_SUBSET_ENCODINGS) == (fragment.encoding_param != 0))
            and (name not in _KNOT_SUBSET_ENCODINGS or 2 <= fragment.encoding_param <= 255)
            and (name != "quantised" or (self._quantised is not None and fragment.encoding_param == self._quantised.knots))
        )
        if not valid:
            self._reject("invalid_content")
            return None
        self.frames_accepted += 1
        if name == "quantised":
            encoding = self._quantised
        else:
            encoding = Encoding(name, fragment.encoding_param) if name == "knots" else Encoding(name)
        header = (
            fragment.step,
            fragment.negotiation_round,
            fragment.horizon_knots,
            encoding,
            fragment.fragment_count,
        )
        key = (source_system, fragment.message_seq)
        entry = self._pending.get(key)
        if entry is not None and entry.header != header:
            # a stale incomplete message with a wrapped sequence number: start over
            del self._pending[key]
            self.incomplete_evicted += 1
            entry = None
        if entry is None:
            entry = _Reassembly(header=header, pieces={})
            self._pending[key] = entry
            while len(self._pending) > self._max_pending:
                del self._pending[next(iter(self._pending))]
                self.incomplete_evicted += 1
        entry.pieces[fragment.fragment_index] = bytes(fragment.data[: fragment.data_len])
        if len(entry.pieces) < fragment.fragment_count:
            return None
        del self._pending[key]
        payload = b"".join(entry.pieces[index] for index in range(fragment.fragment_count))
        try:
            eta, theta = decode_payload(payload, encoding, fragment.horizon_knots)
        except LinkError:
            self._reject("invalid_content")
            return None
        self.messages_decoded += 1
        return WireMessage(
            sender_id=source_system,
            step=fragment.step,
            round=fragment.negotiation_round,
            eta=eta,
            theta=theta,
        )
