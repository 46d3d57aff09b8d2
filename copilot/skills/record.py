"""The decision record: one Parquet row per decision-core tick (``--record DIR``).

Columns: ``t`` (proxy clock, s), ``k`` (session tick or null), the state ``pn .. r``, the
pilot's ``h_*``, the assist's ``a_*`` and the sent ``u_*`` commands (roll, pitch, yaw rate,
thrust N; null where there was none), ``alpha``, ``subskill``, ``confidence``, ``score``,
``score_<sub-skill>`` for each of the five, ``mode``, ``fallback``, ``input`` (what the pilot
flies: ``attitude`` or ``sticks``) and ``vehicle_mode`` (the PX4 main mode, e.g. ``stabilized``).

Parquet has its index at the end of the file, so a file cut off by a crash is unreadable.
While flying, rows go to an Arrow IPC stream, ``<name>.arrow``, in a batch whenever the oldest
row waiting is ``flush_every`` (0.5 s) old: a process killed mid-flight (``kill -9``) loses at
most the last half second, and ``read_decisions`` (or ``pyarrow.ipc.open_stream``) reads what
was written. ``close()`` turns the stream into ``<name>.parquet``. After a crash, the next
recorder started on the folder (``copilot demo|proxy --record DIR``) does it for every stream
that no running recorder holds (each holds an ``flock`` on its own), keeping the rows up to
a batch the crash cut in half.
"""

from __future__ import annotations

import fcntl
import logging
import os
import time
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from copilot.conventions import SUBSKILLS

__all__ = ["DecisionRecorder", "read_decisions", "recover"]

log = logging.getLogger(__name__)

STATE = ("pn", "pe", "pd", "vn", "ve", "vd", "roll", "pitch", "yaw", "p", "q", "r")
CONTROL = ("roll", "pitch", "yaw_rate", "thrust")
_VECTORS = {"h": "u_h", "a": "u_a", "u": "u"}


def _schema() -> pa.Schema:
    floats = ["t", *STATE, *(f"{p}_{c}" for p in _VECTORS for c in CONTROL), "alpha", "confidence", "score",
              *(f"score_{s}" for s in SUBSKILLS)]
    fields = [pa.field("k", pa.int64())] + [pa.field(name, pa.float64()) for name in floats]
    return pa.schema(fields + [pa.field(name, pa.string()) for name in ("subskill", "mode", "fallback", "input",
                                                                           "vehicle_mode")])


def _stream_batches(path: Path) -> pa.Table:
    """Every whole batch of a decision stream, also of one a crash cut off (even before its schema)."""
    batches = []
    with pa.memory_map(str(path)) as source:
        try:
            reader = pa.ipc.open_stream(source)
            while True:
                batches.append(reader.read_next_batch())
        except StopIteration:
            pass
        except (pa.ArrowInvalid, OSError):  # the torn tail: keep what came before it
            pass
    return pa.Table.from_batches(batches, _schema())


def read_decisions(path: str | Path):
    """A decision record as a pandas DataFrame: the ``.parquet``, or the ``.arrow`` a crash left."""
    path = Path(path)
    table = _stream_batches(path) if path.suffix == ".arrow" else pq.read_table(path)
    return table.to_pandas()


def _to_parquet(stream: Path) -> Path:
    """Write ``stream``'s rows to the ``.parquet`` beside it (atomically: a crash leaves the stream) and delete it."""
    path, part = stream.with_suffix(".parquet"), stream.with_suffix(".parquet.part")
    pq.write_table(_stream_batches(stream), part)
    os.replace(part, path)
    stream.unlink()
    return path


def recover(folder: str | Path) -> list[Path]:
    """Turn the ``decisions-*.arrow`` streams a crash left in ``folder`` into ``.parquet``; skip live ones."""
    done = []
    for stream in sorted(Path(folder).glob("decisions-*.arrow")):
        try:
            f = open(stream, "rb")
        except FileNotFoundError:  # its recorder just closed
            continue
        with f:
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:  # a running recorder's
                continue
            if not stream.exists():  # closed while we waited for the lock
                continue
            done.append(_to_parquet(stream))
            log.info("recovered %s, left by a crash, into %s", stream.name, done[-1].name)
    return done


def _fresh_path(folder: Path) -> Path:
    """``decisions-<UTC time>.parquet``, numbered when that name (or its stream) is taken."""
    stem = time.strftime("decisions-%Y%m%dT%H%M%SZ", time.gmtime())
    path, n = folder / f"{stem}.parquet", 1
    while path.exists() or path.with_suffix(".arrow").exists():
        path, n = folder / f"{stem}-{n}.parquet", n + 1
    return path


class DecisionRecorder:
    """Appends decisions to ``folder/decisions-<UTC time>.arrow``; ``close()`` makes the ``.parquet``.

    Starting, it first recovers the streams earlier crashes left in ``folder``.
    """

    def __init__(self, folder: Path, flush_every: float = 0.5):
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        self.recovered = recover(folder)
        self.path = _fresh_path(folder)
        self.schema = _schema()
        self._stream_path = self.path.with_suffix(".arrow")
        self._file = open(self._stream_path, "wb", buffering=0)  # unbuffered: each batch goes to the OS at once
        fcntl.flock(self._file, fcntl.LOCK_EX)  # live: no other recorder's recover() touches it
        self._writer = pa.ipc.new_stream(self._file, self.schema)
        pa.RecordBatch.from_pylist([], schema=self.schema)  # its first call imports pandas (~0.5 s): not mid-flight
        self._rows: list[dict] = []
        self.flush_every = flush_every  # s of the rows' t

    def write(self, d) -> None:
        row = {"t": d.t, "k": d.k, "alpha": d.alpha, "confidence": d.confidence, "score": d.score,
               "subskill": d.subskill, "mode": d.mode, "fallback": d.fallback, "input": d.input,
               "vehicle_mode": d.vehicle_mode}
        row.update(zip(STATE, [None] * len(STATE) if d.x is None else d.x.tolist()))
        for prefix, attr in _VECTORS.items():
            value = getattr(d, attr)
            row.update(zip((f"{prefix}_{c}" for c in CONTROL), [None] * 4 if value is None else value.tolist()))
        row.update((f"score_{s}", v) for s, v in zip(SUBSKILLS, d.scores))
        self._rows.append(row)
        if d.t - self._rows[0]["t"] >= self.flush_every:
            self.flush()

    def flush(self) -> None:
        if self._rows:
            self._writer.write_batch(pa.RecordBatch.from_pylist(self._rows, schema=self.schema))
            self._rows = []

    def close(self) -> None:
        self.flush()
        self._writer.close()
        _to_parquet(self._stream_path)
        self._file.close()  # after the Parquet is written: until then the stream stays locked
