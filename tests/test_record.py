"""The decision record: Arrow batches while flying (readable after a crash), Parquet on close."""

import numpy as np
import pyarrow as pa
import pytest
import pyarrow.parquet as pq

from copilot.conventions import SUBSKILLS
from copilot.skills.decision import Decision
from copilot.skills.record import DecisionRecorder, read_decisions, recover


def decision(t, assisted):
    u_h = np.array([0.1, 0.0, 0.2, 14.0])
    return Decision(t=t, u=u_h * 0.9 if assisted else None, x=np.arange(12.0), u_h=u_h,
                    u_a=u_h * 0.5 if assisted else None, alpha=0.5 if assisted else 1.0, subskill="turn",
                    confidence=0.8, scores=(0.4, None, 0.6, None, None), score=0.4, mode="md-sc",
                    k=int(t * 50) if assisted else None, fallback=None if assisted else "stale_telemetry")


def test_rows_are_readable_per_batch_while_flying_and_as_parquet_after_close(tmp_path):
    recorder = DecisionRecorder(tmp_path, flush_every=0.5)
    for i in range(120):
        recorder.write(decision(i * 0.02, assisted=i % 2 == 0))
    with pa.memory_map(str(recorder.path.with_suffix(".arrow"))) as source:  # as a crash would leave it
        assert pa.ipc.open_stream(source).read_all().num_rows == 104  # four half-second batches of 26
    recorder.close()
    table = pq.read_table(recorder.path)
    assert table.num_rows == 120 and not recorder.path.with_suffix(".arrow").exists()
    rows = table.to_pylist()
    assert rows[0]["alpha"] == 0.5 and rows[0]["u_thrust"] == 14.0 * 0.9 and rows[0]["subskill"] == "turn"
    assert rows[1]["u_thrust"] is None and rows[1]["fallback"] == "stale_telemetry" and rows[1]["k"] is None
    assert rows[0]["r"] == 11.0 and rows[0]["h_yaw_rate"] == 0.2 and rows[0]["a_thrust"] == 7.0
    assert [rows[0][f"score_{s}"] for s in SUBSKILLS] == [0.4, None, 0.6, None, None]


def test_the_next_recorder_recovers_what_a_crash_left_up_to_a_torn_batch(tmp_path):
    recorder = DecisionRecorder(tmp_path)
    for i in range(120):
        recorder.write(decision(i * 0.02, assisted=True))
    stream = recorder.path.with_suffix(".arrow")
    assert recover(tmp_path) == [] and stream.exists()  # a live recorder's stream is left alone
    crashed = stream.read_bytes()
    recorder.close()
    torn = tmp_path / "decisions-20200101T000000Z.arrow"  # a crash in the middle of the last batch
    torn.write_bytes(crashed[:-3])
    (tmp_path / "decisions-20200101T000001Z.arrow").write_bytes(crashed[:5])  # ... or before the schema
    later = DecisionRecorder(tmp_path)
    assert [p.name for p in later.recovered] == ["decisions-20200101T000000Z.parquet",
                                                  "decisions-20200101T000001Z.parquet"]
    assert pq.read_table(later.recovered[0]).num_rows == 78 and pq.read_table(later.recovered[1]).num_rows == 0
    assert not list(tmp_path.glob("decisions-2020*.arrow"))
    again = DecisionRecorder(tmp_path)  # same second as ``later``: a name of its own
    assert again.path != later.path
    later.close()
    again.close()
    assert len(list(tmp_path.glob("*.parquet"))) == 5


def test_pandas_reads_the_record_and_what_a_crash_left(tmp_path):
    pytest.importorskip("pandas")  # not a dependency: the records are Arrow and Parquet
    recorder = DecisionRecorder(tmp_path)
    for i in range(60):
        recorder.write(decision(i * 0.02, assisted=True))
    crashed = read_decisions(recorder.path.with_suffix(".arrow"))
    recorder.close()
    assert len(crashed) == 52 and len(read_decisions(recorder.path)) == 60
    assert crashed["alpha"].iloc[0] == 0.5 and crashed["subskill"].iloc[-1] == "turn"
