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

import functools
import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from links.errors import EncodingRangeError, LinkConfigError
from links.negotiation.native import wire as _wire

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

    @functools.cached_property
    def _wire_layout(self) -> tuple:
        """The fields as the C layer takes them: (range, quantum, bits) of positions, then of headings."""
        p, h = self.position, self.heading
        return (p.range, p.quantum, p.bits, h.range, h.quantum, h.bits)

    def encode(self, eta: np.ndarray, theta: np.ndarray, knots: np.ndarray | None = None) -> bytes:
        """The payload of the sent knots ``eta[knots]``, ``theta[knots]``; raises on a range violation.

        ``knots`` (row indices, default every row) are the knots sent, ``knots[0]`` the
        anchor's. The fields go back to back, row by row (N, E, psi), least significant bit
        first, each value the float64 operations of :meth:`QuantisedField.to_indices` (rounded
        half to even, as ``numpy.rint``), packed by the C layer :mod:`links.negotiation._wire`.
        A value out of range is named by :meth:`_out_of_range`.
        """
        eta = np.ascontiguousarray(eta, dtype=np.float64)
        theta = np.ascontiguousarray(theta, dtype=np.float64)
        knots = np.arange(len(eta), dtype=np.int64) if knots is None else np.ascontiguousarray(knots, dtype=np.int64)
        payload = _wire.pack_quantised(eta, theta, knots, self._wire_layout)
        if payload is None:
            reference = eta[knots[0]].astype(np.float32).astype(np.float64)
            raise self._out_of_range(np.concatenate([eta[knots[1:]] - reference, theta[knots] - reference]))
        return payload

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
        sent = np.empty((2, knots_sent, 3))
        if _wire.unpack_quantised(payload, knots_sent, self._wire_layout, sent):
            raise EncodingRangeError("quantised payload: padding bits after the last field are set")
        return sent
