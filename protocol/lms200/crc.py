"""The LMS200's CRC-16, the one implementation the frame writer and both readers use.

The scanner's CRC (polynomial ``0x8005``, register and previous byte both starting at zero)
runs per byte ``b``: shift the register left one bit, XOR ``0x8005`` when bit 15 falls out,
then XOR in ``previous_byte << 8 | b``. The register is linear over GF(2), so what a byte
contributes depends only on its value and how many bytes follow it; a table of those
contributions turns a whole body into one vectorised lookup and XOR reduction. The table is
what keeps a line flooded with false frame starts cheap at the scanner's fastest line rate
(``bench/bench_lms200.py`` measures it beside a byte-by-byte loop).
"""

from __future__ import annotations

from typing import Final

import numpy as np
import numpy.typing as npt

CRC_POLYNOMIAL: Final = 0x8005
LONGEST_INPUT: Final = 816
"""The most bytes the CRC covers: a telegram's four header bytes and the largest LEN, 812."""


def _shift(register: npt.NDArray[np.int64]) -> npt.NDArray[np.int64]:
    shifted: npt.NDArray[np.int64] = register << 1
    carry = (shifted & 0x10000) != 0
    out: npt.NDArray[np.int64] = np.where(carry, shifted ^ CRC_POLYNOMIAL, shifted) & 0xFFFF
    return out


def _contributions(size: int) -> npt.NDArray[np.uint16]:
    """Row ``i``, column ``b``: what byte ``b`` adds to the CRC with ``size - 1 - i`` after it.

    Byte ``j`` of ``n`` enters twice: as the low byte, shifted ``n-1-j`` times, and as the
    next step's high byte, shifted ``n-2-j`` times.
    """
    low: npt.NDArray[np.int64] = np.arange(256, dtype=np.int64)
    high = low << 8
    rows = np.empty((size, 256), dtype=np.int64)
    rows[0] = low
    for k in range(1, size):
        low = _shift(low)
        high = _shift(high) if k > 1 else high
        rows[k] = low ^ high
    return rows[::-1].astype(np.uint16)


_TABLE: Final = _contributions(LONGEST_INPUT).ravel()
_ROW_STARTS: Final = np.arange(LONGEST_INPUT, dtype=np.intp) * 256


def crc16(data: bytes | bytearray | memoryview) -> int:
    """The LMS200 CRC-16 over ``data`` (every byte from STX through STATUS).

    ``02 00 02 00 30 01`` gives ``0x1831`` (sent as ``31 18``). ``data`` holds at most
    :data:`LONGEST_INPUT` bytes, as every telegram does.
    """
    size = len(data)
    if size > LONGEST_INPUT:
        raise ValueError(f"the LMS200 CRC covers at most {LONGEST_INPUT} bytes, got {size}")
    index = _ROW_STARTS[LONGEST_INPUT - size :] + np.frombuffer(data, dtype=np.uint8)
    return int(np.bitwise_xor.reduce(_TABLE[index]))
