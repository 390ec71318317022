"""Classic CAN physical-layer frame timing: how many bit times a data frame occupies on the wire.

Used to model a bus on a virtual clock: a frame of :func:`can_frame_bits` bits
takes ``bits / bitrate`` seconds to serialize.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import can


def _crc15(bits: Sequence[int]) -> int:
    """The CAN CRC-15 (polynomial 0x4599) of ``bits``, most significant first."""
    crc = 0
    for bit in bits:
        nxt = bit ^ ((crc >> 14) & 1)
        crc = (crc << 1) & 0x7FFF
        if nxt:
            crc ^= 0x4599
    return crc


def can_frame_bits(message: can.Message) -> int:
    """Bits a classic CAN data frame occupies on the wire, with stuff bits and the 3-bit interframe space.

    Extended (29-bit) frame: SOF, 11-bit base id, SRR, IDE, 18-bit id, RTR, r1,
    r0, DLC, data, CRC-15 (stuffed region), then CRC delimiter, ACK slot and
    delimiter, 7-bit EOF, 3-bit IFS (not stuffed). An 8-byte DroneCAN frame takes
    131 bits plus 0..24 stuff bits.
    """
    data = bytes(message.data)
    dlc = len(data)
    ident = message.arbitration_id
    bits: list[int] = [0]  # SOF
    if message.is_extended_id:
        bits += [(ident >> (28 - k)) & 1 for k in range(11)]
        bits += [1, 1]  # SRR, IDE
        bits += [(ident >> (17 - k)) & 1 for k in range(18)]
        bits += [0, 0, 0]  # RTR, r1, r0
    else:
        bits += [(ident >> (10 - k)) & 1 for k in range(11)]
        bits += [0, 0, 0]  # RTR, IDE, r0
    bits += [(dlc >> (3 - k)) & 1 for k in range(4)]
    for byte in data:
        bits += [(byte >> (7 - k)) & 1 for k in range(8)]
    crc = _crc15(bits)
    bits += [(crc >> (14 - k)) & 1 for k in range(15)]
    stuffed = 0
    run_bit, run = bits[0], 1
    for bit in bits[1:]:
        if bit == run_bit:
            run += 1
            if run == 5:
                stuffed += 1
                run_bit, run = 1 - bit, 1  # the stuff bit starts a new run
        else:
            run_bit, run = bit, 1
    return len(bits) + stuffed + 1 + 2 + 7 + 3
