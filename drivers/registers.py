"""Modbus register codec: SI values to 16-bit words and back, as the register map says.

Pure functions over :class:`rig.core.config.RegisterField` (address, words, signed, scale); no I/O.
Multi-word values are high word first (at the lower address) unless the field says
``word_order = "low_first"``, as many drives do.
A value that cannot be represented in its register is refused with :class:`LimitError` before
anything is sent.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from rig.core.config import RegisterField, StatusBits, WaveformTable
from rig.core.errors import LimitError

__all__ = [
    "ReadSpan",
    "counts_to_words",
    "decode",
    "encode",
    "read_spans",
    "status_flags",
    "table_blocks",
    "words_to_counts",
]


def counts_to_words(field: RegisterField, counts: int) -> list[int]:
    """Raw integer ``counts`` as the field's 16-bit words, in the field's word order."""
    if not field.min_count <= counts <= field.max_count:
        raise ValueError(f"{counts} does not fit {field.words} "
                         f"{'signed' if field.signed else 'unsigned'} word(s)")
    u = counts & ((1 << (16 * field.words)) - 1)
    words = [(u >> (16 * (field.words - 1 - i))) & 0xFFFF for i in range(field.words)]
    return words[::-1] if field.word_order == "low_first" else words


def words_to_counts(field: RegisterField, words: Sequence[int]) -> int:
    """The raw integer in the field's words (in the field's word order)."""
    if len(words) != field.words:
        raise ValueError(f"expected {field.words} word(s), got {len(words)}")
    u = 0
    for w in (list(words)[::-1] if field.word_order == "low_first" else words):
        if not 0 <= int(w) <= 0xFFFF:
            raise ValueError(f"register value {w} is not a 16-bit word")
        u = (u << 16) | int(w)
    bits = 16 * field.words
    if field.signed and u >= 1 << (bits - 1):
        u -= 1 << bits
    return u


def encode(field: RegisterField, value: float, *, name: str = "register") -> list[int]:
    """The words for SI ``value`` (counts = round(value / scale)).

    :class:`LimitError` if the value is not finite or out of the register's range.
    """
    if not math.isfinite(value):
        raise LimitError(f"{name}: value {value} is not finite")
    counts = round(value / field.scale)
    if not field.min_count <= counts <= field.max_count:
        lo = field.min_count * field.scale
        hi = field.max_count * field.scale
        raise LimitError(f"{name}: {value:g} is outside what register {field.address} can "
                         f"hold ({lo:g} .. {hi:g})")
    return counts_to_words(field, counts)


def decode(field: RegisterField, words: Sequence[int]) -> float:
    """The SI value in the field's words."""
    return words_to_counts(field, words) * field.scale


def status_flags(word: int, bits: StatusBits) -> dict[str, bool]:
    """The named flags of a status word."""
    return {name: bool((word >> getattr(bits, name)) & 1)
            for name in ("ready", "running", "fault", "at_limit")}


@dataclass(frozen=True)
class ReadSpan:
    """One read request covering contiguous fields of one table."""

    table: str
    address: int
    count: int
    fields: tuple[str, ...]

    def slice(self, field: RegisterField, registers: Sequence[int]) -> list[int]:
        """The words of ``field`` within the registers this span returned."""
        i = field.address - self.address
        return list(registers[i:i + field.words])


def read_spans(fields: Mapping[str, RegisterField]) -> list[ReadSpan]:
    """Group fields into as few reads as possible without reading unmapped registers."""
    spans: list[ReadSpan] = []
    ordered = sorted(fields.items(), key=lambda kv: (kv[1].table, kv[1].address))
    cur: list[tuple[str, RegisterField]] = []
    for name, fld in ordered:
        if cur:
            last = cur[-1][1]
            if fld.table == last.table and fld.address == last.address + last.words:
                cur.append((name, fld))
                continue
            spans.append(_span(cur))
        cur = [(name, fld)]
    if cur:
        spans.append(_span(cur))
    return spans


def _span(items: list[tuple[str, RegisterField]]) -> ReadSpan:
    first = items[0][1]
    last = items[-1][1]
    return ReadSpan(first.table, first.address, last.address + last.words - first.address,
                    tuple(n for n, _ in items))


def table_blocks(table: WaveformTable, x_m: Sequence[float], *,
                 name: str = "waveform table") -> list[tuple[int, list[int]]]:
    """A displacement history as FC16 blocks ``(register address, words)`` of a waveform table.

    Point k is ``round(x_k / scale)`` as an int16 word at ``table.address + k``; blocks hold at
    most ``table.block`` registers. :class:`LimitError` (nothing built) for a history longer
    than the table, or a point that is not finite or does not fit int16.
    """
    n = len(x_m)
    if n < 2:
        raise LimitError(f"{name}: a program needs at least 2 points, got {n}")
    if n > table.capacity:
        raise LimitError(f"{name}: {n} points exceed the drive's buffer of {table.capacity} "
                         f"points (register {table.address}..{table.address + table.capacity - 1}"
                         "); shorten the program or lower [actuator.program] rate_hz")
    words: list[int] = []
    for k, x in enumerate(x_m):
        if not math.isfinite(x):
            raise LimitError(f"{name}: point {k} is not finite ({x})")
        c = round(x / table.scale)
        if not -32768 <= c <= 32767:
            raise LimitError(f"{name}: point {k} = {x:g} m does not fit the table's int16 x "
                             f"{table.scale:g} m ({-32768 * table.scale:g} .. "
                             f"{32767 * table.scale:g} m)")
        words.append(c & 0xFFFF)
    b = table.block
    return [(table.address + k, words[k:k + b]) for k in range(0, n, b)]
