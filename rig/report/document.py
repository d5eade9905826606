"""The report document (Markdown and HTML from one model) and its number formatting."""

from __future__ import annotations

import html
import math
import re
import statistics
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from rig.analysis.models import MODELS


@dataclass
class Block:
    """One element of the report: heading, paragraph, table, figure, preformatted or missing."""

    kind: str
    text: str = ""
    level: int = 2
    header: tuple[str, ...] = ()
    rows: tuple[tuple[str, ...], ...] = ()
    image: str = ""


@dataclass(frozen=True)
class NotDrawn:
    """A figure or table that the data do not allow, and why."""

    section: str
    what: str
    reason: str


class Document:
    """The report as blocks, rendered to Markdown and to HTML from the same content."""

    def __init__(self, title: str) -> None:
        self.title = title
        self.blocks: list[Block] = []
        self.not_drawn: list[NotDrawn] = []
        self.figures: list[tuple[str, str]] = []  # (file, caption)
        self._section = ""

    def section(self, title: str) -> None:
        """Start one of :data:`SECTIONS`."""
        self._section = title
        self.blocks.append(Block("heading", title, 2))

    def heading(self, text: str, level: int = 3) -> None:
        """A sub-heading."""
        self.blocks.append(Block("heading", text, level))

    def para(self, text: str) -> None:
        """A paragraph (``code`` and **bold** are the only inline markup)."""
        self.blocks.append(Block("para", text))

    def table(
        self, header: Sequence[str], rows: Sequence[Sequence[str]], caption: str = ""
    ) -> None:
        """A table of already formatted cells."""
        if caption:
            self.blocks.append(Block("para", f"**{caption}**"))
        self.blocks.append(Block("table", header=tuple(header),
                                 rows=tuple(tuple(r) for r in rows)))

    def figure(self, image: str, caption: str) -> None:
        """A figure file in the report folder."""
        self.figures.append((image, caption))
        self.blocks.append(Block("figure", caption, image=image))

    def pre(self, text: str) -> None:
        """Preformatted text (configuration files)."""
        self.blocks.append(Block("pre", text))

    def missing(self, what: str, reason: str) -> None:
        """A figure or table that is not drawn, with the reason, here and under "Not drawn"."""
        self.not_drawn.append(NotDrawn(self._section, what, reason))
        self.blocks.append(Block("missing", f"{what}: {reason}"))

    # -- rendering

    def markdown(self) -> str:
        """The report as Markdown."""
        out = [f"# {self.title}", ""]
        for b in self.blocks:
            if b.kind == "heading":
                out += ["#" * b.level + " " + b.text, ""]
            elif b.kind == "para":
                out += [b.text, ""]
            elif b.kind == "missing":
                out += [f"> **Not drawn:** {b.text}", ""]
            elif b.kind == "figure":
                out += [f"![{_md_cell(b.text)}]({b.image})", "", f"*{b.text}*", ""]
            elif b.kind == "pre":
                out += ["```", b.text.rstrip("\n"), "```", ""]
            elif b.kind == "table":
                out.append("| " + " | ".join(_md_cell(h) for h in b.header) + " |")
                out.append("|" + "---|" * len(b.header))
                out += ["| " + " | ".join(_md_cell(c) for c in r) + " |" for r in b.rows]
                out.append("")
        return "\n".join(out).rstrip("\n") + "\n"

    def html(self) -> str:
        """The report as a self-contained HTML page (the figures are linked PNGs beside it)."""
        body: list[str] = [f"<h1>{html.escape(self.title)}</h1>"]
        for b in self.blocks:
            if b.kind == "heading":
                anchor = re.sub(r"[^a-z0-9]+", "-", b.text.lower()).strip("-")
                body.append(f'<h{b.level} id="{anchor}">{html.escape(b.text)}</h{b.level}>')
            elif b.kind == "para":
                body.append(f"<p>{_inline_html(b.text)}</p>")
            elif b.kind == "missing":
                body.append(f'<p class="missing"><strong>Not drawn:</strong> '
                            f"{_inline_html(b.text)}</p>")
            elif b.kind == "figure":
                body.append(f'<figure><img src="{html.escape(b.image)}" alt="'
                            f'{html.escape(b.text)}"><figcaption>{_inline_html(b.text)}'
                            "</figcaption></figure>")
            elif b.kind == "pre":
                body.append(f"<pre>{html.escape(b.text)}</pre>")
            elif b.kind == "table":
                head = "".join(f"<th>{html.escape(h)}</th>" for h in b.header)
                rows = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r)
                               + "</tr>" for r in b.rows)
                body.append(f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>")
        return (
            "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{html.escape(self.title)}</title><style>{_CSS}</style></head><body>\n"
            + "\n".join(body) + "\n</body></html>\n"
        )


_CSS = (
    "body{font-family:sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;color:#222}"
    "table{border-collapse:collapse;margin:0.5em 0 1.5em;font-size:0.85em}"
    "th,td{border:1px solid #bbb;padding:2px 6px;text-align:right}"
    "th{background:#eee}td:first-child{text-align:left}"
    "figure{margin:1em 0}img{max-width:100%}figcaption{font-style:italic;color:#444}"
    "pre{background:#f4f4f4;padding:0.6em;overflow-x:auto;font-size:0.85em}"
    ".missing{background:#fff3cd;border-left:4px solid #e0a800;padding:0.4em 0.8em}"
)


def _md_cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _inline_html(text: str) -> str:
    s = html.escape(text)
    s = re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", s)
    return re.sub(r"`(.+?)`", r"<code>\1</code>", s)




def num(x: float | None, sig: int = 6) -> str:
    """A number to ``sig`` significant digits; '-' for None or nan."""
    if x is None or not math.isfinite(x):
        return "-"
    return f"{x:.{sig}g}"


def setpoint_decimals(values: Sequence[Any], lo: int = 2, hi: int = 4) -> int:
    """Decimals that write every nominal setpoint in ``values`` exactly (``lo``..``hi``).

    ``[0.0, 0.2, 1.0]`` gives 2 (``lo``), ``[1.0, 1.25, 1.125]`` gives 3; values that are not
    finite numbers are passed over, and none at all gives ``hi``.
    """
    vals = [float(v) for v in values
            if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)]
    if not vals:
        return hi
    for dec in range(lo, hi + 1):
        if all(abs(v - round(v, dec)) <= 1e-9 * max(1.0, abs(v)) for v in vals):
            return dec
    return hi


def fixed(x: float | None, decimals: int) -> str:
    """A measured value rounded to a setpoint's resolution; '-' for None or nan.

    ``0.999999`` Hz -> ``1.00``, ``3.67e-06`` A -> ``0.00`` (never ``-0.00``).
    """
    if x is None or not math.isfinite(x):
        return "-"
    v = round(float(x), decimals)
    return f"{(v if v != 0 else 0.0):.{decimals}f}"


def pct(x: float | None, sig: int = 4) -> str:
    """A fraction as a percentage to ``sig`` significant digits (no % sign); '-' for None/nan."""
    if x is None or not math.isfinite(x):
        return "-"
    return f"{100.0 * x:.{sig}g}"


def short(model: str) -> str:
    """A model's name in tables and legends (:attr:`ModelSpec.short`)."""
    return MODELS[model].short if model in MODELS else model


def ms(seconds: float) -> str:
    """A time in milliseconds, three significant digits, never in exponent form."""
    x = 1e3 * seconds
    if not math.isfinite(x):
        return "-"
    if x >= 100:
        return f"{x:.0f}"
    return f"{x:.3g}" if x >= 0.001 else f"{x:.4f}"


def mean_sd(vals: Sequence[float]) -> tuple[float, float]:
    """Mean and sample standard deviation (0 for a single value) of the finite values."""
    v = [x for x in vals if math.isfinite(x)]
    if not v:
        return math.nan, math.nan
    return statistics.fmean(v), (statistics.stdev(v) if len(v) > 1 else 0.0)


