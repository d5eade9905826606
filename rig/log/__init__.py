"""The campaign log: one HDF5 file per campaign that survives a SIGKILL or a power cut at any point.

What the user sees
------------------
``LOG`` (for example ``run1.h5``) is an ordinary HDF5 file, readable with h5py, MATLAB or HDFView::

    /                       attrs: format="rig-campaign-log", format_version, created_utc,
    │                              rig_version, campaign_config (+_format), rig_config (+_format),
    │                              meta_json, writer_open
    ├── sessions            JSON text per writer session (create / resume), one row each
    ├── events              campaign-level events (JSON text per EventRecord)
    ├── tests/<test_id>     one group per test; attrs test_id, attempt, seq, status, complete,
    │   │                   current_A, frequency_Hz, amplitude_m, spec_json, channels, ...
    │   ├── raw/t_s x_m F_N I_A T_C          the appended SampleBlock channels (float64, SI)
    │   ├── blocks/start seq0 lost_frames crc_errors   where each block starts in raw/
    │   ├── cycles/index start end t_start t_end frequency_Hz current_A
    │   │                   ``start:end`` (end exclusive) indexes raw/ for each recorded cycle
    │   ├── fits/cycle_index energy_J Ceq_Ns_m Kstorage_N_m Kloss_N_m latency_s json
    │   │   └── models/<model>   one row per fit, attr columns = ["params/k", ...,
    │   │                        "force_error", "damping_error", "converged", ...] (nan: absent)
    │   └── events          JSON text per EventRecord of this test
    └── attempts/<test_id>@<attempt>   tests that did not complete (tripped, faulted, or cut
                            short by a crash), same layout; kept, never deleted, never counted
                            as done

``/tests`` holds at most one group per test id, and a group there is ``complete`` only when the
engine ended it as completed (every cycle, fit and event of it committed first). A test that ends
incomplete, or that a crash interrupted, moves to ``/attempts``; a resumed campaign re-runs it from
scratch, so no test ever appears twice in ``/tests``.

Why a journal (the design)
--------------------------
Plain HDF5 is not journaled: appending to a dataset rewrites B-tree nodes, heaps and the superblock
in place, and a process killed in the middle of a metadata flush can leave the *whole* file
unreadable. The alternatives were weighed:

* SWMR mode keeps the file readable while written, but forbids creating groups/datasets (we need
  one group per test, created as the campaign goes) and its ordering guarantees are about readers
  of a live file, not about a writer killed half-way through a flush or a power cut.
* Pre-created resizable datasets still update metadata in place on every resize.
* One HDF5 per test plus an index still puts the test in progress at risk and gives the user a
  folder instead of the single file the issue asks for.

So the log is an HDF5 file **plus an append-only sidecar journal** ``LOG.journal``, the source of
truth. Every change is first encoded as a self-describing record (JSON header + raw little-endian
float64 arrays, so numbers are bit-exact), framed with its length and a CRC-32. A *commit* joins the
pending frames into one ``write()``, ``fdatasync``s it (``sync=True``, the default; ``sync=False``
keeps SIGKILL safety and gives up power-cut safety), then applies the same records to the HDF5 file
and flushes it. A commit happens on every cycle, fit, event, test start and test end, and whenever
``max_pending_samples`` block samples are waiting, so a crash loses at most the samples of the cycle
in progress.

Opening a log (:meth:`CampaignLog.resume`, :func:`open_log`) CRC-checks the whole journal. A torn
tail (a commit cut short) is copied aside to ``LOG.journal.torn-N`` and cut off; nothing is ever
deleted. Unless the journal ends with the ``close`` record of a clean shutdown and the HDF5 file
matches it, the HDF5 file is rebuilt from the journal by *the same code that writes it live*, into a
temporary file that atomically replaces ``LOG`` - so whatever state the HDF5 file was killed in is
irrelevant. The interrupted test (if any) is then moved to ``/attempts`` by an ``abort`` record.
The cost is disk space: the journal holds a second copy of every sample. So when a campaign
completes cleanly ``rig run`` deletes the journal (:func:`drop_journal`, only once the HDF5 file
has been checked against it: every count and every dataset checksum), unless ``--keep-journal``;
a campaign that stopped, tripped or was interrupted keeps its journal, which ``--resume`` needs.

Every numeric dataset of a test carries the CRC-32 of the bytes meant to be in it (attribute
``checksums`` of the test group, written when the test ends, by the same code live and in a
rebuild). Readers compare them: with the journal, a mismatch means the HDF5 view is rebuilt from
the journal's CRC'd copies; without it, :meth:`LogReader.check_intact` names the damaged tests
and export, report and diagnose refuse them.

Readers (:func:`open_log`: export, report, diagnose, ``rig run --dry-run``) never change a
file: a stale or damaged HDF5 file is rebuilt into a private temporary copy. A damaged frame
with intact frames after it is corruption, not a torn tail: it is reported (LogError naming the
byte offset) and nothing is cut, moved or rebuilt.

The journal itself appears atomically (written under a temporary name with the campaign record,
fsynced, then hard-linked into place), so a kill during creation leaves either no log or a
resumable one.

A writer holds an exclusive ``flock`` on the journal (released by the kernel when the process
dies), so two campaigns never write one log and a reader never reads a log being written.

API
---
* :meth:`CampaignLog.create` / :meth:`CampaignLog.resume` give a writer with ``start_test``,
  ``append_block``, ``add_cycle``, ``add_fit``, ``add_event``, ``end_test``, ``commit``, ``close``.
  ``resume`` reports :class:`ResumeInfo` (completed test ids, discarded attempts, whether the
  HDF5 file was rebuilt).
* :func:`open_log` gives a :class:`LogReader`: ``tests()``, ``attempts()``, ``events()``,
  ``config``; each :class:`TestView` has ``raw()``, ``cycles()``, ``cycle_data()``, ``fits()``,
  ``events()``, ``blocks()`` and its :class:`TestSetpoint`.

Every problem is a :class:`rig.core.errors.LogError` naming the file.

Modules
-------
:mod:`~rig.log.journal` the frame codec (pure; tested with literal bytes),
:mod:`~rig.log.types` setpoints and read-side records, :mod:`~rig.log.state` the record
sequence rules, :mod:`~rig.log.h5view` the HDF5 file as a view of the journal,
:mod:`~rig.log.recovery` scan, rebuild and torn tails, :mod:`~rig.log.writer` and
:mod:`~rig.log.reader`. Import the API from ``rig.log``.
"""

from rig.core.sink import SpecLike
from rig.log.h5view import damaged_datasets
from rig.log.journal import CHANNELS, FORMAT, FORMAT_VERSION, JOURNAL_SUFFIX
from rig.log.reader import LogReader, TestView, open_log
from rig.log.recovery import damaged_tests, drop_journal, journal_path
from rig.log.types import (
    BlockTable,
    ConfigSnapshot,
    CycleSpan,
    DiscardedAttempt,
    RawData,
    ResumeInfo,
    TestSetpoint,
)
from rig.log.writer import CampaignLog

__all__ = [
    "CHANNELS",
    "FORMAT",
    "FORMAT_VERSION",
    "JOURNAL_SUFFIX",
    "BlockTable",
    "CampaignLog",
    "ConfigSnapshot",
    "CycleSpan",
    "DiscardedAttempt",
    "LogReader",
    "RawData",
    "ResumeInfo",
    "SpecLike",
    "TestSetpoint",
    "TestView",
    "damaged_datasets",
    "damaged_tests",
    "drop_journal",
    "journal_path",
    "open_log",
]
