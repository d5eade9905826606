"""The log's state machine: which journal record may follow which, so a bad sequence is refused.

The writer advances it before a record is journaled, recovery replays the journal through it: one
set of rules for both (a test starts, gets blocks, cycles, fits and events, and ends; a test id is
completed once).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from rig.log.journal import Record


class _Invalid(Exception):
    """A record that the log's state does not allow (internal; turned into LogError)."""


@dataclass
class _TestState:
    test_id: str
    attempt: int
    seq: int
    n_samples: int = 0
    n_cycles: int = 0
    n_fits: int = 0
    status: str = "running"
    program: bool = False   # a displacement program: complete with samples and no cycle


class _State:
    """What the records so far say: the tests, the test in progress, a clean shutdown."""

    def __init__(self) -> None:
        self.campaign: dict[str, Any] | None = None
        self.tests: dict[str, _TestState] = {}  # groups in /tests
        self.aborted: list[_TestState] = []  # groups in /attempts
        self.attempts: dict[str, int] = {}
        self.current: str | None = None
        self.seq = 0
        self.clean = False
        self.n_records = 0

    def completed(self) -> tuple[str, ...]:
        done = [s for s in self.tests.values() if s.status == "complete"]
        return tuple(s.test_id for s in sorted(done, key=lambda s: s.seq))

    def _need_current(self, test_id: str, what: str) -> _TestState:
        if self.current is None:
            raise _Invalid(f"{what} for test {test_id!r} but no test is in progress")
        if test_id != self.current:
            raise _Invalid(f"{what} for test {test_id!r} but test {self.current!r} is in progress")
        return self.tests[test_id]

    def advance(self, rec: Record) -> None:
        """Check that ``rec`` may follow the records so far, then take it into account."""
        k, h = rec.kind, rec.head
        if self.campaign is None and k != "campaign":
            raise _Invalid(f"first record is {k!r}, expected the campaign record")
        if k == "campaign":
            if self.campaign is not None:
                raise _Invalid("second campaign record")
            self.campaign = h
        elif k == "session":
            if self.current is not None:
                raise _Invalid("session record while a test is in progress")
            self.clean = False
        elif k == "test_start":
            tid = h["test_id"]
            if self.current is not None:
                raise _Invalid(f"test {tid!r} started while test {self.current!r} is in progress")
            if tid in self.tests:
                raise _Invalid(
                    f"test {tid!r} is already complete in this log; a test is never run twice"
                )
            self.attempts[tid] = self.attempts.get(tid, 0) + 1
            if h["attempt"] != self.attempts[tid] or h["seq"] != self.seq + 1:
                raise _Invalid(f"test {tid!r} has inconsistent attempt/sequence numbers")
            self.seq += 1
            self.tests[tid] = _TestState(tid, self.attempts[tid], self.seq, program=(
                (h.get("spec") or {}).get("kind") == "program"))
            self.current = tid
        elif k == "block":
            st = self._need_current(h["test_id"], "sample block")
            st.n_samples += len(rec.arrays["t_s"])
        elif k == "cycle":
            self._need_current(h["test_id"], "cycle").n_cycles += 1
        elif k == "fit":
            self._need_current(h["fit"]["test_id"], "fit").n_fits += 1
        elif k == "event":
            if h["scope"] == "test":
                self._need_current(h["event"]["test_id"], "event")
        elif k in ("test_end", "abort"):
            st = self._need_current(h["test_id"], "end" if k == "test_end" else "abort")
            if k == "test_end" and h["completed"]:
                if st.n_cycles == 0 and not (st.program and st.n_samples > 0):
                    raise _Invalid(
                        f"test {st.test_id!r} has no recorded cycle and cannot be complete"
                    )
                st.status = "complete"
            else:
                st.status = "incomplete" if k == "test_end" else "aborted"
                del self.tests[st.test_id]
                self.aborted.append(st)
            self.current = None
        elif k == "close":
            if self.current is not None:
                raise _Invalid("close record while a test is in progress")
            self.clean = True
            self.n_records += 1
            return
        else:
            raise _Invalid(f"unknown record kind {k!r}")
        self.clean = False
        self.n_records += 1


