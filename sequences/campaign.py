"""Campaign files: the current x frequency test matrix as data.

A campaign is a TOML file (keys carry their units)::

    name = "identification"
    amplitude_mm = 25.4
    currents_A = [0.0, 0.2, 0.4]
    frequencies_Hz = [1.0, 2.0, 3.0]
    settle_cycles = 3
    record_cycles = 5
    order = "as_listed"            # or "random" (needs seed) or "reference"
    cooling_pause_s = 10.0

    [[current_steps]]              # optional current-step tests, run after the matrix
    from_A = 0.0
    to_A = 1.0
    frequency_Hz = 2.0
    duration_s = 2.0

:func:`load_campaign` validates it into a :class:`Campaign` (unknown keys are refused) and
:meth:`Campaign.tests` expands it into the run order as frozen :class:`TestSpec` s.

Order
    ``as_listed``: currents outer, frequencies inner, each as written.
    ``random``: the same tests shuffled by ``random.Random(seed)``; the same seed gives the same
    order on every machine and Python version.
    ``reference``: the matrix as listed, with a reference test (``reference_current_A``,
    ``reference_frequency_Hz``) run first, after every ``reference_every`` matrix tests, and
    last, so drift of the damper over the campaign can be tracked.
Current steps run after the matrix tests. A step test settles ``settle_cycles`` at ``from_A``,
then the current is switched to ``to_A`` at the first recorded sample and ``duration_s`` of
motion is recorded.

Displacement programs (:mod:`sequences.programs`) run last, each at every one of its
currents, in the order listed::

    [[programs]]
    kind = "triangle"              # or "chirp", "random", "file"
    velocities_m_s = [0.01, 0.05, 0.1]
    stroke_mm = 10.0
    currents_A = [0.0, 0.5, 1.0]

A campaign may hold programs only (then ``amplitude_mm``, ``currents_A`` and
``frequencies_Hz`` may be left out). A ``file`` program's recording is read when the campaign
is loaded: a file that cannot be read, or whose displacement does not move, is refused then.
"""

from __future__ import annotations

import math
import random
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal, TypeVar

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)

from rig.core.errors import ConfigError, LimitError
from sequences.programs import Chirp, FileHistory, Program, Random, Triangle, render

TestKind = Literal["matrix", "reference", "current_step", "program"]

M = TypeVar("M", bound=BaseModel)


@dataclass(frozen=True)
class TestSpec:
    """One test of a campaign in run order, SI units.

    ``test_id`` is stable across runs of the same campaign file (it depends only on the test's
    setpoints and, for repeats, on which repeat it is), so a resumed campaign can match tests.
    For a current-step test ``current_a`` is the current after the step, ``step_from_a`` the
    current before it and ``duration_s`` the recorded time; ``record_cycles`` is then the number
    of whole or part cycles that time spans. A program test carries its ``program``;
    ``frequency_hz`` is then a nominal frequency (see :func:`nominal_frequency_hz`),
    ``amplitude_m`` the program's peak displacement and ``duration_s`` its length, at the 1 kHz
    the campaign is checked at.
    """

    __test__ = False  # not a pytest test class

    test_id: str
    index: int
    current_a: float
    frequency_hz: float
    amplitude_m: float
    settle_cycles: int
    record_cycles: int
    kind: TestKind = "matrix"
    step_from_a: float | None = None
    duration_s: float | None = None
    program: Program | None = None

    @property
    def record_s(self) -> float:
        """Recorded time of the test [s]."""
        if self.duration_s is not None:
            return self.duration_s
        return self.record_cycles / self.frequency_hz


class CurrentStep(BaseModel):
    """A current-step test: settle at ``from_A``, step to ``to_A``, record ``duration_s``."""

    model_config = ConfigDict(extra="forbid", strict=True)
    from_A: float = Field(allow_inf_nan=False)
    to_A: float = Field(allow_inf_nan=False)
    frequency_Hz: float = Field(gt=0, allow_inf_nan=False)
    duration_s: float = Field(gt=0, allow_inf_nan=False)
    amplitude_mm: float | None = Field(default=None, gt=0, allow_inf_nan=False)


class _ProgramTest(BaseModel):
    # a file program's path resolved against the campaign file's folder (the path field keeps
    # what the file says, so a campaign read back from a log compares equal)
    _resolved_path: str | None = PrivateAttr(default=None)
    currents_A: list[Annotated[float, Field(allow_inf_nan=False)]] = Field(min_length=1)

    @field_validator("currents_A")
    @classmethod
    def _currents(cls, v: list[float]) -> list[float]:
        return _no_duplicates(v, "A")

    @model_validator(mode="after")
    def _renders(self, info: ValidationInfo) -> _ProgramTest:
        base = (info.context or {}).get("base_dir") if isinstance(info.context, dict) else None
        path = getattr(self, "path", None)
        if isinstance(path, str) and base is not None and not Path(path).is_absolute():
            self._resolved_path = str(Path(base) / path)
        try:
            _t, x = render(bare_program(self), CHECK_RATE_HZ)  # type: ignore[arg-type]
        except LimitError as err:
            raise ValueError(str(err)) from None
        span = float(x.max() - x.min()) if len(x) else 0.0
        if span < 1e-6:
            where = f"program file {self.path}: " if isinstance(self, FileHistory) else ""
            raise ValueError(f"{where}the program's displacement does not move (peak-to-peak "
                             f"{span * 1e3:.3g} mm): a record with no motion")
        return self


class TriangleTest(Triangle, _ProgramTest):
    """A triangle program at each of ``currents_A``."""


class ChirpTest(Chirp, _ProgramTest):
    """A chirp at each of ``currents_A``."""


class RandomTest(Random, _ProgramTest):
    """Band-limited random displacement at each of ``currents_A``."""


class FileTest(FileHistory, _ProgramTest):
    """A recorded displacement history at each of ``currents_A``."""



ProgramTest = Annotated[TriangleTest | ChirpTest | RandomTest | FileTest,
                        Field(discriminator="kind")]

#: the rate a campaign's programs are rendered at to check them (the drive's own rate is used
#: again before a program is sent)
CHECK_RATE_HZ = 1000.0


def bare_program(entry: TriangleTest | ChirpTest | RandomTest | FileTest) -> Program:
    """The program of a campaign entry, without its ``currents_A``."""
    data = entry.model_dump(exclude={"currents_A"})
    if entry._resolved_path is not None:
        data["path"] = entry._resolved_path
    kinds: dict[str, type[Triangle] | type[Chirp] | type[Random] | type[FileHistory]] = {
        "triangle": Triangle, "chirp": Chirp, "random": Random, "file": FileHistory}
    return kinds[entry.kind].model_validate(data)


def nominal_frequency_hz(program: Program) -> float:
    """A frequency to label a program test with.

    The period of its slowest stroke (triangle), the sweep's middle (chirp), half the band
    (random), 1 Hz (a file).
    """
    if isinstance(program, Triangle):
        return min(program.velocities_m_s) / (4.0 * program.stroke_mm * 1e-3)
    if isinstance(program, Chirp):
        return max(0.5 * (program.f0_hz + program.f1_hz), 0.1)
    if isinstance(program, Random):
        return 0.5 * program.band_hz
    return 1.0


def _fmt(value: float) -> str:
    """Setpoint for a test id: at least two decimals, more only when needed (1.125 -> 1.125)."""
    s = f"{value:.4f}".rstrip("0")
    whole, _, frac = s.partition(".")
    return f"{whole}.{frac.ljust(2, '0')}"


def matrix_id(current_a: float, frequency_hz: float) -> str:
    """The id of a matrix test, e.g. ``I0.40A_f2.00Hz``."""
    return f"I{_fmt(current_a)}A_f{_fmt(frequency_hz)}Hz"


class Campaign(BaseModel):
    """A characterisation campaign: a current x frequency matrix and how to run it."""

    model_config = ConfigDict(extra="forbid", strict=True)

    name: str = Field(min_length=1)
    description: str = ""
    amplitude_mm: float | None = Field(default=None, gt=0, allow_inf_nan=False)
    currents_A: list[float] = Field(default_factory=list)
    frequencies_Hz: list[float] = Field(default_factory=list)
    settle_cycles: int = Field(default=3, ge=0)
    record_cycles: int = Field(default=5, ge=1)
    order: Literal["as_listed", "random", "reference"] = "as_listed"
    seed: int | None = None
    reference_every: int | None = Field(default=None, ge=1)
    reference_current_A: float | None = Field(default=None, allow_inf_nan=False)
    reference_frequency_Hz: float | None = Field(default=None, gt=0, allow_inf_nan=False)
    cooling_pause_s: float = Field(default=0.0, ge=0, allow_inf_nan=False)
    current_steps: list[CurrentStep] = Field(default_factory=list)
    programs: list[ProgramTest] = Field(default_factory=list)

    @field_validator("currents_A")
    @classmethod
    def _currents(cls, v: list[float]) -> list[float]:
        for x in v:
            if not math.isfinite(x):
                raise ValueError(f"every current must be a finite number of amperes, got {x}")
        return _no_duplicates(v, "A")

    @field_validator("frequencies_Hz")
    @classmethod
    def _frequencies(cls, v: list[float]) -> list[float]:
        for x in v:
            if not (math.isfinite(x) and x > 0):
                raise ValueError(f"every frequency must be a positive number of hertz, got {x}")
        return _no_duplicates(v, "Hz")

    @model_validator(mode="after")
    def _matrix_or_programs(self) -> Campaign:
        if not self.programs or self.currents_A or self.frequencies_Hz or self.current_steps:
            for key in ("currents_A", "frequencies_Hz"):
                if not getattr(self, key):
                    raise ValueError(f"field '{key}': required field is missing (a list of "
                                     "at least one value; only a campaign of programs alone "
                                     "may leave it out)")
            if self.amplitude_mm is None:
                raise ValueError("field 'amplitude_mm': required field is missing")
        return self

    @model_validator(mode="after")
    def _order_fields(self) -> Campaign:
        if self.order == "random" and self.seed is None:
            raise ValueError("field 'seed': required when order = \"random\" (an integer), "
                             "so the order is reproducible and a campaign can be resumed")
        if self.order == "reference":
            for key in ("reference_every", "reference_current_A", "reference_frequency_Hz"):
                if getattr(self, key) is None:
                    raise ValueError(f"field '{key}': required when order = \"reference\"")
        else:
            for key in ("reference_every", "reference_current_A", "reference_frequency_Hz"):
                if getattr(self, key) is not None:
                    raise ValueError(f"field '{key}': only allowed when order = \"reference\" "
                                     f"(order is \"{self.order}\")")
        return self

    @property
    def amplitude_m(self) -> float:
        """Displacement amplitude [m] of the sine tests (0 in a campaign of programs alone)."""
        return (self.amplitude_mm or 0.0) * 1e-3

    def tests(self) -> list[TestSpec]:
        """Every test in run order, indexed from 0."""
        matrix = [(i, f) for i in self.currents_A for f in self.frequencies_Hz]
        if self.order == "random":
            random.Random(self.seed).shuffle(matrix)
        plan: list[tuple[TestKind, float, float]] = [("matrix", i, f) for i, f in matrix]
        if self.order == "reference":
            assert self.reference_every is not None
            assert self.reference_current_A is not None
            assert self.reference_frequency_Hz is not None
            ref: tuple[TestKind, float, float] = (
                "reference", self.reference_current_A, self.reference_frequency_Hz
            )
            with_refs: list[tuple[TestKind, float, float]] = [ref]
            for k, item in enumerate(plan, start=1):
                with_refs.append(item)
                if k % self.reference_every == 0 or k == len(plan):
                    with_refs.append(ref)
            plan = with_refs
        out: list[TestSpec] = []
        seen: dict[str, int] = {}
        for kind, cur, freq in plan:
            base = matrix_id(cur, freq)
            if kind == "reference":
                n = seen.get(base + "_ref", 0) + 1
                seen[base + "_ref"] = n
                tid = f"{base}_ref{n}"
            else:
                tid = base
            out.append(TestSpec(
                test_id=tid, index=len(out), current_a=float(cur), frequency_hz=float(freq),
                amplitude_m=self.amplitude_m, settle_cycles=self.settle_cycles,
                record_cycles=self.record_cycles, kind=kind,
            ))
        step_seen: dict[str, int] = {}
        for st in self.current_steps:
            base = f"step_I{_fmt(st.from_A)}A-{_fmt(st.to_A)}A_f{_fmt(st.frequency_Hz)}Hz"
            n = step_seen.get(base, 0) + 1
            step_seen[base] = n
            amp = st.amplitude_mm * 1e-3 if st.amplitude_mm is not None else self.amplitude_m
            out.append(TestSpec(
                test_id=base if n == 1 else f"{base}_{n}", index=len(out),
                current_a=st.to_A, frequency_hz=st.frequency_Hz, amplitude_m=amp,
                settle_cycles=self.settle_cycles,
                record_cycles=max(1, math.ceil(st.duration_s * st.frequency_Hz - 1e-9)),
                kind="current_step", step_from_a=st.from_A, duration_s=st.duration_s,
            ))
        kinds_seen: dict[str, int] = {}
        for entry in self.programs:
            n = kinds_seen.get(entry.kind, 0) + 1
            kinds_seen[entry.kind] = n
            prog = bare_program(entry)
            t, x = render(prog, CHECK_RATE_HZ)
            for cur in entry.currents_A:
                out.append(TestSpec(
                    test_id=f"{entry.kind}{n}_I{_fmt(cur)}A", index=len(out),
                    current_a=float(cur), frequency_hz=nominal_frequency_hz(prog),
                    amplitude_m=float(abs(x).max()), settle_cycles=0, record_cycles=1,
                    kind="program", duration_s=float(t[-1]), program=prog,
                ))
        return out


def _no_duplicates(values: list[float], unit: str) -> list[float]:
    ids: dict[str, float] = {}
    for x in values:
        key = _fmt(x)
        if key in ids:
            raise ValueError(f"duplicate value {x} {unit} (same test id as {ids[key]} {unit}); "
                             "each setpoint may appear once")
        ids[key] = x
    return values


# ----------------------------------------------------------------------------- loading TOML


def _loc(loc: tuple[int | str, ...]) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out


def validation_message(source: str, err: ValidationError) -> str:
    """One line naming the file, the first offending field, what was expected and what was got."""
    problems = []
    # an unknown key first: a misspelt key is usually why a required one is "missing"
    errors = sorted(err.errors(), key=lambda e: e["type"] != "extra_forbidden")
    for e in errors:
        loc = _loc(tuple(e["loc"]))
        msg = e["msg"]
        if e["type"] == "value_error":
            msg = str(e.get("ctx", {}).get("error", msg))
        elif e["type"] == "extra_forbidden":
            msg = "unknown field"
        elif e["type"] == "missing":
            msg = "required field is missing"
        got = e.get("input")
        show_got = e["type"] not in ("missing", "value_error") and not isinstance(
            got, Mapping | list
        )
        text = f"field '{loc}': {msg}" if loc else msg
        if show_got:
            text += f" (got {got!r})"
        problems.append(text)
    more = f"; and {len(problems) - 3} more" if len(problems) > 3 else ""
    return f"{source}: {'; '.join(problems[:3])}{more}"


def _read_text(path: str | Path) -> str:
    """The text of a TOML file; a missing or unreadable file is a :class:`ConfigError`."""
    try:
        return Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"{path}: cannot be read ({err})") from err


def load_toml_model(path: str | Path, model: type[M]) -> M:
    """Read a TOML file into a pydantic model; every problem is a :class:`ConfigError`."""
    return parse_toml_model(str(path), _read_text(path), model)


def parse_toml_model(source: str, text: str, model: type[M]) -> M:
    """Validate TOML text into a pydantic model; ``source`` names it in errors."""
    try:
        data: dict[str, Any] = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{source}: not valid TOML ({err})") from None
    try:
        return model.model_validate(data)
    except ValidationError as err:
        raise ConfigError(validation_message(source, err)) from None


def load_campaign(path: str | Path) -> Campaign:
    """Load and validate a campaign file; raises :class:`ConfigError` naming file and field.

    The ``path`` of a ``file`` program is relative to the campaign file's folder.
    """
    source = str(path)
    text = _read_text(path)
    try:
        data: dict[str, Any] = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{source}: not valid TOML ({err})") from None
    try:
        return Campaign.model_validate(data, context={"base_dir": Path(path).resolve().parent})
    except ValidationError as err:
        raise ConfigError(validation_message(source, err)) from None
