"""The decision record: one Parquet row per decision-core tick (``--record DIR``).

Columns: ``t`` (proxy clock, s), ``k`` (session tick or null), the state ``pn .. r``, the
pilot's ``h_*``, the assist's ``a_*`` and the sent ``u_*`` commands (roll, pitch, yaw rate,
thrust N; null where there was none), ``alpha``, ``subskill``, ``confidence``, ``score``,
``score_<sub-skill>`` for each of the five, ``mode`` and ``fallback``.

Parquet has its index at the end of the file, so a file cut off by a crash is unreadable.
While flying, rows go in batches of ``batch`` (50: one second) to an Arrow IPC stream,
``<name>.arrow``, flushed after each batch: a crash loses at most about a second and
``pyarrow.ipc.open_stream`` reads what was written. ``close()`` turns it into ``<name>.parquet``.
"""

from __future__ import annotations

import time
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from copilot.conventions import SUBSKILLS

__all__ = ["DecisionRecorder"]

STATE = ("pn", "pe", "pd", "vn", "ve", "vd", "roll", "pitch", "yaw", "p", "q", "r")
CONTROL = ("roll", "pitch", "yaw_rate", "thrust")
_VECTORS = {"h": "u_h", "a": "u_a", "u": "u"}


def _schema() -> pa.Schema:
    floats = ["t", *STATE, *(f"{p}_{c}" for p in _VECTORS for c in CONTROL), "alpha", "confidence", "score",
              *(f"score_{s}" for s in SUBSKILLS)]
    fields = [pa.field("k", pa.int64())] + [pa.field(name, pa.float64()) for name in floats]
    return pa.schema(fields + [pa.field(name, pa.string()) for name in ("subskill", "mode", "fallback")])


class DecisionRecorder:
    """Appends decisions to ``folder/decisions-<UTC time>.arrow``; ``close()`` makes the ``.parquet``."""

    def __init__(self, folder: Path, batch: int = 50):
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        self.path = folder / time.strftime("decisions-%Y%m%dT%H%M%SZ.parquet", time.gmtime())
        self.schema = _schema()
        self._stream_path = self.path.with_suffix(".arrow")
        self._file = pa.OSFile(str(self._stream_path), "wb")
        self._writer = pa.ipc.new_stream(self._file, self.schema)
        self._rows: list[dict] = []
        self.batch = batch

    def write(self, d) -> None:
        row = {"t": d.t, "k": d.k, "alpha": d.alpha, "confidence": d.confidence, "score": d.score,
               "subskill": d.subskill, "mode": d.mode, "fallback": d.fallback}
        row.update(zip(STATE, [None] * len(STATE) if d.x is None else d.x.tolist()))
        for prefix, attr in _VECTORS.items():
            value = getattr(d, attr)
            row.update(zip((f"{prefix}_{c}" for c in CONTROL), [None] * 4 if value is None else value.tolist()))
        row.update((f"score_{s}", v) for s, v in zip(SUBSKILLS, d.scores))
        self._rows.append(row)
        if len(self._rows) >= self.batch:
            self.flush()

    def flush(self) -> None:
        if self._rows:
            self._writer.write_batch(pa.RecordBatch.from_pylist(self._rows, schema=self.schema))
            self._file.flush()
            self._rows = []

    def close(self) -> None:
        self.flush()
        self._writer.close()
        self._file.close()
        with pa.memory_map(str(self._stream_path)) as source:
            pq.write_table(pa.ipc.open_stream(source).read_all(), self.path)
        self._stream_path.unlink()
