"""Quantised trajectory payloads: fixed-point fields with declared ranges and bit counts.

A compact negotiation payload (the ``quantised`` encoding of
:mod:`links.negotiation.codec`) carries M of the K knots of a trajectory, as
Yang, Wang, Manzie & Pu (2020) and Wengle & Varagnolo (2024) quantise DMPC
exchanges under data-rate limits:

- an *anchor*, the sender's first planned pose ``eta[0]`` (N, E, psi), as three
  float32 (12 bytes): it comes back bit for bit as float32;
- every other value *relative to the anchor*: ``eta`` at the sent knots after
  the first, ``theta`` at every sent knot; positions (N, E) with the
  ``position`` field, headings with the ``heading`` field.

A field is ``[-range, +range]`` cut into ``2**bits - 1`` equal steps (the
*quantum* ``2 * range / (2**bits - 1)``); a value is sent as the index of the
nearest level, so it comes back within half a quantum. A value outside the
range is an error (:class:`~links.errors.EncodingRangeError`): it is never clipped into
a plausible but wrong plan. The indices are packed back to back, little
endian, into ``ceil(bits_total / 8)`` bytes.

Defaults (``quantised:M``): positions within +-20.475 m in 12 bits (a quantum
of exactly 1 cm), headings within +-pi in 12 bits (0.088 deg).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from links.errors import EncodingRangeError, LinkConfigError

MAX_FIELD_BITS = 32
ANCHOR_BYTES = 12


@dataclass(frozen=True)
class QuantisedField:
    """One fixed-point field: values in ``[-range, range]`` in ``bits`` bits.

    Attributes
    ----------
    range
        Largest magnitude the field holds (m for positions, rad for headings).
    bits
        Bits per value, 2..32.
    """

    range: float
    bits: int

    @classmethod
    def parse(cls, data: Any, path: str, resolution_unit: str) -> "QuantisedField":
        """``{range, bits[, resolution]}``: a declared ``resolution`` the quantum must not exceed.

        Raises
        ------
        links.errors.LinkConfigError
            A non-positive or non-finite range, a bit count outside 2..32, a
            field that cannot hold the declared resolution, or unknown keys.
        """
        if isinstance(data, QuantisedField):
            return data
        if not isinstance(data, Mapping):
            raise LinkConfigError(f"{path}: expected a mapping with range and bits, got {data!r}")
        unknown = sorted(set(data) - {"range", "bits", "resolution"})
        if unknown:
            raise LinkConfigError(f"{path}: unknown keys {unknown}; a quantised field has range, bits and resolution")
        value_range, bits = data.get("range"), data.get("bits")
        if isinstance(value_range, bool) or not isinstance(value_range, (int, float)) or not math.isfinite(value_range) \
                or value_range <= 0:
            raise LinkConfigError(f"{path}.range: expected a positive finite number ({resolution_unit}), got {value_range!r}")
        if isinstance(bits, bool) or not isinstance(bits, int) or not 2 <= bits <= MAX_FIELD_BITS:
            raise LinkConfigError(f"{path}.bits: expected an integer 2..{MAX_FIELD_BITS}, got {bits!r}")
        field = cls(float(value_range), bits)
        resolution = data.get("resolution")
        if resolution is not None:
            if isinstance(resolution, bool) or not isinstance(resolution, (int, float)) or not resolution > 0:
                raise LinkConfigError(f"{path}.resolution: expected a positive number ({resolution_unit}), got {resolution!r}")
            if field.quantum > resolution * (1 + 1e-12):
                needed = math.ceil(math.log2(2 * value_range / resolution + 1))
                raise LinkConfigError(
                    f"{path}: {bits} bits over +-{value_range:g} {resolution_unit} give a quantum of "
                    f"{field.quantum:.4g} {resolution_unit}, coarser than the declared resolution {resolution:g}; "
                    f"it needs at least {needed} bits (or a smaller range)")
        return field

    @property
    def levels(self) -> int:
        """Number of representable values."""
        return 2**self.bits

    @property
    def quantum(self) -> float:
        """Distance between two neighbouring levels; the round-trip error is at most half of it."""
        return 2.0 * self.range / (self.levels - 1)

    def to_indices(self, values: np.ndarray, what: str) -> np.ndarray:
        """Level indices of ``values``; a value outside the range raises :class:`EncodingRangeError` naming ``what``."""
        values = np.asarray(values, dtype=np.float64)
        bad = ~np.isfinite(values) | (np.abs(values) > self.range)
        if bad.any():
            worst = values[bad].flat[0]
            raise EncodingRangeError(f"quantised encoding: {what} {float(worst)!r} is outside the declared range "
                                     f"+-{self.range:g}")
        return np.rint((values + self.range) / self.quantum).astype(np.int64)

    def from_indices(self, indices: np.ndarray) -> np.ndarray:
        """Values of level ``indices``."""
        return np.asarray(indices, dtype=np.float64) * self.quantum - self.range

    def describe(self) -> dict:
        return {"range": self.range, "bits": self.bits}


DEFAULT_POSITION = QuantisedField(20.475, 12)  # quantum 1 cm
DEFAULT_HEADING = QuantisedField(math.pi, 12)  # quantum 0.088 deg


@dataclass(frozen=True)
class QuantisedLayout:
    """Which knots are sent and how each value is quantised."""

    sent_knots: int
    position: QuantisedField = DEFAULT_POSITION
    heading: QuantisedField = DEFAULT_HEADING

    def knot_bits(self) -> int:
        """Bits of one knot's relative pose (N, E, psi)."""
        return 2 * self.position.bits + self.heading.bits

    def payload_bytes(self, knots_sent: int) -> int:
        """Anchor + ``knots_sent - 1`` relative eta knots + ``knots_sent`` theta knots."""
        return ANCHOR_BYTES + math.ceil((2 * knots_sent - 1) * self.knot_bits() / 8)

    def encode(self, eta: np.ndarray, theta: np.ndarray) -> bytes:
        """The payload of the sent knots ``eta``, ``theta`` (each (M, 3)); raises on a range violation.

        The fields go back to back, row by row (N, E, psi), least significant bit first. The
        values are Python floats (float64, the same operations as
        :meth:`QuantisedField.to_indices` in numpy, and ``round`` rounds half to even as
        ``numpy.rint`` does): for a few dozen values that is three times faster than numpy. A
        value out of range is named by :meth:`_out_of_range`.
        """
        anchor = np.asarray(eta[0], dtype=np.float32)
        reference = anchor.astype(np.float64)
        rows = np.asarray(eta[1:], dtype=np.float64).tolist() + np.asarray(theta, dtype=np.float64).tolist()
        position, heading = self.position, self.heading
        p_range, p_quantum, p_bits = position.range, position.quantum, position.bits
        h_range, h_quantum = heading.range, heading.quantum
        knot_bits = self.knot_bits()
        north0, east0, psi0 = reference.tolist()
        packed, offset = 0, 0
        for north, east, psi in rows:
            n, e, h = north - north0, east - east0, psi - psi0
            if not (-p_range <= n <= p_range and -p_range <= e <= p_range and -h_range <= h <= h_range):  # (NaN: False)
                relative = np.concatenate([np.asarray(eta[1:], dtype=np.float64) - reference,
                                           np.asarray(theta, dtype=np.float64) - reference])
                raise self._out_of_range(relative)
            packed |= (round((n + p_range) / p_quantum) | round((e + p_range) / p_quantum) << p_bits
                       | round((h + h_range) / h_quantum) << (2 * p_bits)) << offset
            offset += knot_bits
        return anchor.astype("<f4").tobytes() + packed.to_bytes(math.ceil(offset / 8), "little")

    def _out_of_range(self, relative: np.ndarray) -> EncodingRangeError:
        """The error naming the first value of ``relative`` (the knots less the anchor) out of its field's range."""
        try:
            self.position.to_indices(relative[:, :2], "a position relative to the sender's pose [m]")
            self.heading.to_indices(relative[:, 2], "a heading relative to the sender's [rad]")
        except EncodingRangeError as error:
            return error
        return EncodingRangeError("a relative pose is outside the quantised ranges")  # (the checks agree: not reached)

    def decode(self, payload: bytes, knots_sent: int) -> tuple[np.ndarray, np.ndarray]:
        """The sent knots (eta, theta), float64 (M, 3).

        Raises
        ------
        links.errors.EncodingRangeError
            A payload this layout cannot have produced: the wrong size, or
            padding bits set after the last field. (A NaN, infinite or
            out-of-range value, the anchor's included, is the codec's check of
            every decoded plan: ``links.negotiation.codec.MAX_PLAN_MAGNITUDE``.)
            The receiver drops such a frame; it never reaches an agent.
        """
        sent = self.decode_knots(payload, knots_sent)
        return sent[0], sent[1]

    def decode_knots(self, payload: bytes, knots_sent: int) -> np.ndarray:
        """:meth:`decode` as one (2, M, 3) float64 array: eta's sent knots, then theta's."""
        if len(payload) != self.payload_bytes(knots_sent):
            raise EncodingRangeError(f"quantised payload: {len(payload)} bytes, the layout needs "
                                     f"{self.payload_bytes(knots_sent)} for {knots_sent} knots")
        anchor = np.frombuffer(payload[:ANCHOR_BYTES], dtype="<f4").astype(np.float64).tolist()
        packed = int.from_bytes(payload[ANCHOR_BYTES:], "little")
        rows = 2 * knots_sent - 1
        knot_bits = self.knot_bits()
        if packed >> (rows * knot_bits):
            raise EncodingRangeError("quantised payload: padding bits after the last field are set")
        # (QuantisedField.from_indices plus the anchor, in Python floats: the same float64 operations)
        position, heading = self.position, self.heading
        p_quantum, p_range, p_bits, p_mask = position.quantum, position.range, position.bits, position.levels - 1
        h_quantum, h_range, h_mask = heading.quantum, heading.range, heading.levels - 1
        north0, east0, psi0 = anchor
        knots, knot_mask = [anchor], (1 << knot_bits) - 1
        for _ in range(rows):
            knot, packed = packed & knot_mask, packed >> knot_bits
            knots.append((float(knot & p_mask) * p_quantum - p_range + north0,
                          float((knot >> p_bits) & p_mask) * p_quantum - p_range + east0,
                          float(knot >> (2 * p_bits) & h_mask) * h_quantum - h_range + psi0))
        return np.array(knots).reshape(2, knots_sent, 3)
