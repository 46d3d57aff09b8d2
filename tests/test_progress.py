"""Trainee progress: the per-decision summary and its session boundaries (sans-IO), the store on a real
SQLite file (restart, migrations), its API over a real uvicorn server, a real flight through the service
storing its session, and `copilot progress` printing and plotting."""

import dataclasses
import os
import pwd
import shutil
import subprocess
import sys
import tempfile
import threading
from datetime import UTC, datetime, timedelta
from pathlib import Path

import httpx
import numpy as np
import pytest
import sqlalchemy as sa
from browsers import launch, needs_chromium
from test_api import ServerThread

from copilot.api import CopilotState
from copilot.conventions import DT, SUBSKILLS
from copilot.progress.recorder import ProgressRecorder
from copilot.progress.report import format_progress
from copilot.progress.schema import metadata
from copilot.progress.store import ProgressStore, ProgressStoreError, parse_url
from copilot.progress.summary import SessionSummary, SubskillSummary, SummaryAccumulator
from copilot.progress.tracker import REPLACED, SERVICE_STOPPED, STOPPED, SessionTracker
from copilot.skills.decision import Decision, DecisionConfig, DecisionCore
from copilot.skills.session import Sessions

T0 = datetime(2026, 12, 1, 9, 0, tzinfo=UTC)


def decision(k, x=None, alpha=1.0, subskill=None, score=None, mode="md-sc"):
    return Decision(t=0.0, u=None, x=x, u_h=np.zeros(4), u_a=None, alpha=alpha, subskill=subskill, confidence=None,
                    scores=(None,) * 5, score=score, mode=mode, k=k)


def test_the_accumulator_keeps_per_subskill_means_times_and_the_rmse_from_the_reference():
    rng = np.random.default_rng(0)
    reference = rng.normal(size=(40, 7))
    ticks = []  # (k, x, alpha, subskill, score)
    for k in range(30):
        x = rng.normal(size=12)
        subskill = None if k < 4 else SUBSKILLS[k % 2]  # no sub-skill before the classifier's first answer
        ticks.append((k, x, rng.choice([0.1, 0.5, 1.0]), subskill, None if k % 7 == 0 else rng.random()))
    ticks.append((45, None, 1.0, "hover", 0.5))  # no state this tick; k past the reference's end: its last row
    acc = SummaryAccumulator("ann", "A", T0, reference, bundle="b1")
    for k, x, alpha, subskill, score in ticks:
        acc.add(decision(k, x, alpha, subskill, score, mode="md-sc" if k < 20 else "nsc"))
    s = acc.summary("task complete")
    assert (s.trainee, s.task, s.started, s.ticks, s.bundle, s.modes) == ("ann", "A", T0, 31, "b1", ("md-sc", "nsc"))
    assert s.duration_s == pytest.approx(31 * DT) and s.task_fraction == 1.0  # k 45 of 40: capped
    assert s.mean_assistance == pytest.approx(np.mean([1 - t[2] for t in ticks]))
    errors = [np.linalg.norm(x[:3] - reference[k, :3]) for k, x, *_ in ticks if x is not None]
    assert s.tracking_rmse_m == pytest.approx(np.sqrt(np.mean(np.square(errors))))
    assert set(s.subskills) == {"hover", "turn"}
    for name in ("hover", "turn"):
        mine = [t for t in ticks if t[3] == name]
        part = s.subskills[name]
        assert part.seconds == pytest.approx(len(mine) * DT)
        assert part.mean_score == pytest.approx(np.mean([t[4] for t in mine if t[4] is not None]))
        assert part.mean_assistance == pytest.approx(np.mean([1 - t[2] for t in mine]))
        e = [np.linalg.norm(x[:3] - reference[k, :3]) for k, x, *_ in mine if x is not None]
        assert part.tracking_rmse_m == pytest.approx(np.sqrt(np.mean(np.square(e))))


def fly_ticks(sessions, tracker, n, flying=True):
    """``n`` ticks of a real ``Sessions`` clock with the tracker watching; the summaries it returned."""
    out = []
    for _ in range(n):
        x = np.zeros(12)
        s = sessions.tick(0.0, x, True if flying else False, 6 << 16 if flying else 0)
        d = decision(None if s is None else s.k, x, 0.5, "hover", 0.4)
        if (summary := tracker.observe(d, sessions.current)) is not None:
            out.append(summary)
    return out


def test_a_session_is_summarised_once_per_run_whichever_way_it_ends():
    path = np.zeros((80, 3))
    sessions = Sessions({"A": path, "B": path})
    tracker = SessionTracker({"A": path, "B": path}, bundle="b1", min_ticks=10,
                             clock=iter(T0 + timedelta(minutes=i) for i in range(10)).__next__)
    sessions.arm("A", "ann", immediate=True)
    done = fly_ticks(sessions, tracker, 100)  # the task's end: k reaches T
    assert [(s.trainee, s.ticks, s.end_reason, s.started, s.task_fraction) for s in done] == [
        ("ann", 80, "task complete", T0, 1.0)]
    sessions.arm("B", "bo", immediate=True)
    assert fly_ticks(sessions, tracker, 30) == []
    sessions.arm("A", "cy", immediate=True)  # armed over the running one
    [replaced] = fly_ticks(sessions, tracker, 20)
    assert (replaced.trainee, replaced.task, replaced.ticks, replaced.end_reason) == ("bo", "B", 30, REPLACED)
    sessions.clear()  # DELETE /session
    [stopped] = fly_ticks(sessions, tracker, 1)
    assert (stopped.trainee, stopped.ticks, stopped.end_reason, stopped.task_fraction) == ("cy", 20, STOPPED, 0.25)
    sessions.arm("A", "di", immediate=True)
    fly_ticks(sessions, tracker, 5)
    [landed] = fly_ticks(sessions, tracker, 1, flying=False) or [None]  # only 5 ticks: too short to keep
    assert landed is None and sessions.current.end_reason == "disarmed or left the piloted modes"
    sessions.arm("A", "ed", immediate=True)
    fly_ticks(sessions, tracker, 12)
    assert (tracker.close().end_reason, tracker.close()) == (SERVICE_STOPPED, None)


def summary(trainee="ann", minutes=0, score=0.4, task="A"):
    return SessionSummary(trainee, task, T0 + timedelta(minutes=minutes), 49.5, 2475, 0.99, 0.3, 0.8, ("md-sc",), "b1",
                          "task complete", {"hover": SubskillSummary(12.0, score, 0.2, 0.5),
                                            "turn": SubskillSummary(4.0, None, 0.6, None)})


def check_round_trip(url):
    """Write through one store, read back through a fresh one (a restart); migrations idempotent and complete."""
    from alembic.autogenerate import compare_metadata
    from alembic.runtime.migration import MigrationContext

    first = ProgressStore(url)
    ids = [first.add(summary("ann", 0, 0.3)), first.add(summary("bo", 1)), first.add(summary("ann", 2, 0.6, "B"))]
    first.close()
    again = ProgressStore(url)  # the restart: migrations run again and change nothing
    try:
        assert again.revision == first.revision == "0002"
        with again.engine.connect() as c:
            assert compare_metadata(MigrationContext.configure(c), metadata) == []  # migrations build schema.py
        listed = again.trainees()
        assert [(t["name"], t["sessions"]) for t in listed] == [("ann", 2), ("bo", 1)]
        assert listed[0]["first"] == "2026-12-01T09:00:00Z" and listed[0]["last"] == "2026-12-01T09:02:00Z"
        progress = again.progress(listed[0]["id"])
        assert [s["id"] for s in progress["sessions"]] == [ids[0], ids[2]]
        first_session = progress["sessions"][0]
        assert first_session["subskills"] == {
            "hover": {"seconds": 12.0, "mean_score": 0.3, "mean_assistance": 0.2, "tracking_rmse_m": 0.5},
            "turn": {"seconds": 4.0, "mean_score": None, "mean_assistance": 0.6, "tracking_rmse_m": None}}
        assert (first_session["task"], first_session["modes"], first_session["started"], first_session["task_fraction"]
                ) == ("A", ["md-sc"], "2026-12-01T09:00:00Z", 0.99)
        assert progress["sessions"][1]["task"] == "B" and again.progress(999) is None
        assert again.find("bo")["id"] == again.find(str(again.find("bo")["id"]))["id"] and again.find("zed") is None
    finally:
        again.close()


def test_the_sqlite_store_survives_a_restart_and_its_migrations_run_from_empty_and_again(tmp_path):
    db = tmp_path / "school" / "progress.db"  # the folder is made
    check_round_trip(str(db))
    assert parse_url(str(db)).database == str(db)
    with sa.create_engine(f"sqlite:///{db}").connect() as c:
        assert c.execute(sa.text("select version_num from alembic_version")).scalar() == "0002"


PG_BIN = Path("/usr/lib/postgresql/15/bin")


@pytest.fixture
def postgres_url():
    """A throwaway PostgreSQL cluster (Debian's postgresql 15): initdb in a temp folder, the server on a
    unix socket there; skipped, with the reason, where no server can be started."""
    from copilot.testing.ports import free_tcp_port

    if not (PG_BIN / "initdb").exists():
        pytest.skip(f"no PostgreSQL server here ({PG_BIN}/initdb; Debian: apt-get install postgresql)")
    as_postgres = []
    if os.geteuid() == 0:  # postgres refuses to run as root: run it as the postgres user
        try:
            owner = pwd.getpwnam("postgres")
        except KeyError:
            pytest.skip("running as root and there is no postgres user to run the server as")
        as_postgres = ["runuser", "-u", "postgres", "--"]
    root = Path(tempfile.mkdtemp(prefix="copilot-pg-"))
    if as_postgres:
        os.chown(root, owner.pw_uid, owner.pw_gid)
    port, data = free_tcp_port(), root / "data"
    try:
        for step in ([PG_BIN / "initdb", "-D", data, "-U", "postgres", "--auth=trust", "--no-sync"],
                     [PG_BIN / "pg_ctl", "-D", data, "-l", root / "log", "-w", "-o",
                      f"-p {port} -k {root} -c listen_addresses='' -c fsync=off", "start"]):
            done = subprocess.run([*as_postgres, *map(str, step)], capture_output=True, text=True, timeout=60)
            if done.returncode != 0:
                pytest.skip(f"could not start a PostgreSQL server: {step[0].name}: {done.stderr.strip()[-300:]}")
        yield f"postgresql://postgres@/postgres?host={root}&port={port}"
    finally:
        if (data / "postmaster.pid").exists():
            subprocess.run([*as_postgres, str(PG_BIN / "pg_ctl"), "-D", str(data), "-m", "immediate", "stop"],
                           capture_output=True, timeout=60)
        shutil.rmtree(root, ignore_errors=True)


def test_the_store_works_on_postgres_too(postgres_url):
    check_round_trip(postgres_url)


def test_a_database_from_a_newer_version_or_no_database_at_all_is_refused_with_the_reason(tmp_path):
    db = tmp_path / "p.db"
    ProgressStore(str(db)).close()
    with sa.create_engine(f"sqlite:///{db}").begin() as c:
        c.execute(sa.text("update alembic_version set version_num = '0099'"))
    with pytest.raises(ProgressStoreError, match="newer version"):
        ProgressStore(str(db))
    with pytest.raises(ProgressStoreError, match=r"u:\*\*\*@"):  # the password never shows
        ProgressStore("postgresql://u:secret@127.0.0.1:1/school")
    with pytest.raises(ProgressStoreError, match="not a database URL"):
        ProgressStore("sqlite://:x:/")


def test_the_api_lists_trainees_and_refuses_a_bad_trainee_id_with_a_404_over_a_real_server(tmp_path):
    store = ProgressStore(str(tmp_path / "p.db"))
    store.add(summary("ann"))
    state = CopilotState(DecisionCore(None, DecisionConfig(mode="nsc")))
    with ServerThread(state, step=False) as server, httpx.Client(base_url=server.url) as client:
        assert client.get("/trainees").json() == {"trainees": []}  # no store: nobody stored, and no 5xx
        assert "stores no sessions" in client.get("/trainees/1/progress").json()["detail"]
        state.progress = recorder = ProgressRecorder(store, SessionTracker({}))
        [ann] = client.get("/trainees").json()["trainees"]
        assert (ann["name"], ann["sessions"]) == ("ann", 1)
        progress = client.get(f"/trainees/{ann['id']}/progress").json()
        assert progress["sessions"][0]["subskills"]["hover"]["mean_score"] == 0.4
        for bad, reason in (("999", "no trainee with id 999"), ("abc", "a trainee id is a positive integer"),
                            ("0", "positive integer"), ("-1", "positive integer"), ("１", "positive integer"),
                            ("9" * 30, "no trainee with id 9999")):
            answer = client.get(f"/trainees/{bad}/progress")
            assert answer.status_code == 404 and reason in answer.json()["detail"], (bad, answer.text)
        assert wait_for(lambda: client.get("/health").json()["progress"] is not None, 5)  # the next tick's snapshot
        assert client.get("/health").json()["progress"]["revision"] == "0002"
        assert 'copilot_progress_writes_total{result="failed"} 0' in client.get("/metrics").text
        page = client.get("/progress")
        assert page.status_code == 200 and "progress.js" in page.text
        assert "/trainees/${id}/progress" in client.get("/static/progress.js").text
        assert client.get("/static/vendor/uPlot.iife.min.js").status_code == 200
    recorder.close()


def test_a_failed_write_is_counted_and_logged_and_the_next_one_is_stored(tmp_path, caplog):
    store = ProgressStore(str(tmp_path / "p.db"))
    recorder = ProgressRecorder(store, SessionTracker({}))
    recorder._write(dataclasses.replace(summary("bo"), task=None))  # NOT NULL: the database refuses it
    recorder._write(summary("ann"))
    recorder.close()
    assert recorder.counts == {"stored": 1, "failed": 1}
    assert "could not store the session of 'bo'" in caplog.text
    reopened = ProgressStore(str(tmp_path / "p.db"))
    assert [t["name"] for t in reopened.trainees()] == ["ann"]  # bo's trainee row rolled back with the session
    reopened.close()


def test_copilot_progress_prints_the_table_and_plots_the_curves(tmp_path, capsys):
    from copilot.cli import main

    def cli(*args):
        code = main(["progress", *args])
        out, err = capsys.readouterr()
        return subprocess.CompletedProcess(args, code, out, err)

    db = str(tmp_path / "p.db")
    store = ProgressStore(db)
    for i in range(3):
        store.add(summary("ann", i, 0.3 + 0.2 * i))
    store.close()
    result = cli("ann", "--db", db, "--plot", str(tmp_path / "ann.png"))
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert lines[0] == "trainee ann (id 1): 3 sessions"
    header = next(line for line in lines if line.startswith("#"))
    assert all(name in header for name in SUBSKILLS)
    rows = [line for line in lines if line[:1].isdigit()]
    assert len(rows) == 3 and "99%" in rows[0] and "0.30   12s" in rows[0]
    assert "0.70   12s" in rows[2] and "2026-12-01 09:02" in rows[2]
    assert (tmp_path / "ann.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    missing = cli("zed", "--db", db)
    assert missing.returncode == 2 and "no trainee 'zed'" in missing.stderr and "'ann'" in missing.stderr
    bad = cli("ann", "--db", "nosuch://x")
    assert bad.returncode == 2 and "copilot progress: error: cannot open the progress store" in bad.stderr


def wait_for(condition, seconds):
    for _ in range(int(seconds / 0.05)):
        if condition():
            return True
        threading.Event().wait(0.05)
    return False


def test_a_real_flight_through_the_service_stores_its_session_when_it_ends(tmp_path):
    """The simulator behind the co-pilot (md-sc, real time); `copilot pilot` flies task A, the session's clock
    starting with the task (its POST /session); the instructor ends the session (DELETE /session) 5 s
    into it. Its summary is in the database at once, and in the file after the service stops."""
    from test_copilot_e2e import CopilotThread, options

    from copilot.proxy import ProxyConfig

    db = tmp_path / "progress.db"
    config = ProxyConfig(pilots=["udpin:127.0.0.1:0"], stats_every_s=0)
    with CopilotThread(config, options(mode="md-sc", progress_db=str(db)), builtin_vehicle=True, speed=1.0) as service:
        sessions = service.copilot.core.sessions
        command = [sys.executable, "-m", "copilot.cli", "pilot", "--profile", "progressive-3", "--task", "A",
                   "--connect", f"udpout:127.0.0.1:{service.port('pilot0')}", "--copilot-api", service.api,
                   "--trainee", "sam", "--timeout", "60"]
        log = tmp_path / "pilot.log"
        with log.open("w") as out, subprocess.Popen(command, stdout=out, stderr=subprocess.STDOUT) as pilot:
            started = wait_for(lambda: sessions.current is not None and (sessions.current.k or 0) >= 250, 45)
            if started:
                assert httpx.delete(service.api + "/session").status_code == 200  # the instructor ends it
            pilot.terminate()
        assert started, f"the session did not run 5 s: {sessions.current}\n{log.read_text()}"
        assert wait_for(lambda: service.copilot.progress.counts["stored"] == 1, 5)
        flown = [d for d in service.decisions if d.k is not None]
        length = len(service.copilot.core.references["A"])
        listed = httpx.get(service.api + "/trainees").json()["trainees"]
    assert [(t["name"], t["sessions"]) for t in listed] == [("sam", 1)]
    store = ProgressStore(str(db))  # the service has stopped: read the file afresh
    try:
        [session] = store.progress(listed[0]["id"])["sessions"]
    finally:
        store.close()
    assert session["task"] == "A" and session["end_reason"] == STOPPED and session["modes"] == ["md-sc"]
    assert session["ticks"] == len(flown) >= 250 and session["duration_s"] == pytest.approx(len(flown) * DT)
    assert session["task_fraction"] == pytest.approx((flown[-1].k + 1) / length)
    assert session["mean_assistance"] == pytest.approx(np.mean([d.assistance for d in flown]))
    assert 0 < session["tracking_rmse_m"] < 5 and sum(p["seconds"] for p in session["subskills"].values()) > 4
    assert all(0 <= p["mean_score"] <= 1 for p in session["subskills"].values() if p["mean_score"] is not None)


def test_the_tests_own_sessions_go_to_a_throwaway_store_not_the_users():
    from copilot.progress.store import default_url

    assert default_url().startswith("sqlite:///") and "copilot-tests-progress-" in default_url()


def test_the_default_store_is_a_file_in_the_users_data_folder_and_progress_db_picks_another(monkeypatch, tmp_path):
    from copilot.cli import build_parser
    from copilot.cli.proxy import _progress_db
    from copilot.progress.store import default_url

    monkeypatch.delenv("COPILOT_PROGRESS_DB")
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path))
    assert default_url() == f"sqlite:///{tmp_path}/skill-copilot/progress.db"
    monkeypatch.delenv("XDG_DATA_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert default_url() == f"sqlite:///{tmp_path}/home/.local/share/skill-copilot/progress.db"
    args = build_parser().parse_args(["demo", "--progress-db", "off"])
    assert _progress_db(args.progress_db) is None
    assert _progress_db(build_parser().parse_args(["proxy"]).progress_db) == default_url()
    assert _progress_db("postgresql://u@h/school") == "postgresql://u@h/school"


@needs_chromium
def test_the_progress_page_lists_the_trainees_and_draws_their_curves_in_a_real_browser(tmp_path):
    from playwright.sync_api import expect, sync_playwright

    store = ProgressStore(str(tmp_path / "p.db"))
    for i in range(3):
        store.add(summary("ann", i, 0.3 + 0.2 * i))
    store.add(summary("bo", 5))
    state = CopilotState(DecisionCore(None, DecisionConfig(mode="nsc")))
    state.progress = recorder = ProgressRecorder(store, SessionTracker({}))
    errors = []
    with ServerThread(state, step=False) as server, sync_playwright() as playwright:
        browser = launch(playwright, tmp_path)
        try:
            page = browser.new_page(viewport={"width": 1200, "height": 900})
            page.on("pageerror", lambda error: errors.append(str(error)))
            page.goto(f"{server.url}/progress")
            expect(page.locator("#sessions tbody tr")).to_have_count(3)  # the page's CSP allows no eval: locators
            assert page.locator("#trainees button").all_inner_texts() == ["ann", "bo"]
            assert page.locator("#scores canvas").count() == 1 and page.locator("#assist canvas").count() == 1
            assert "hover 0.70 (12 s)" in page.locator("#sessions tbody tr").nth(2).inner_text()
            page.locator("#trainees button", has_text="bo").click()
            expect(page.locator("#sessions tbody tr")).to_have_count(1)
            assert "trainee=2" in page.url
            page.screenshot(path=str(tmp_path / "progress-page.png"), full_page=True)
            page.goto(f"{server.url}/progress?trainee=99")
            expect(page.locator("#status")).to_contain_text("no trainee with id 99")
        finally:
            browser.close()
    recorder.close()
    assert errors == []


def test_a_session_keeps_what_the_trainee_flew_with(tmp_path):
    acc = SummaryAccumulator("cy", "A", T0, np.zeros((40, 7)), bundle="b1")
    for k in range(10):
        acc.add(dataclasses.replace(decision(k), input="sticks", vehicle_mode="stabilized" if k < 6 else "altctl"))
    s = acc.summary("task complete")
    assert s.inputs == ("sticks/stabilized", "sticks/altctl")
    store = ProgressStore(str(tmp_path / "p.db"))
    try:
        store.add(s)
        (row,) = store.progress(store.find("cy")["id"])["sessions"]
        assert row["inputs"] == ["sticks/stabilized", "sticks/altctl"]
        assert "sticks/stabilized,sticks/altctl" in format_progress(store.progress(store.find("cy")["id"]))
    finally:
        store.close()


def test_the_demo_starts_up_without_alembic_noise(tmp_path):
    """The demo's log up to its banner: the store's one line says the revision; Alembic's INFO lines stay out."""
    from copilot.testing.processes import stop

    process = subprocess.Popen(
        [sys.executable, "-m", "copilot.cli", "demo", "--api", "127.0.0.1:0", "--pilot", "udpin:127.0.0.1:0",
         "--progress-db", str(tmp_path / "progress.db")],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    watchdog = threading.Timer(60, process.kill)  # a demo that never prints its banner fails, not hangs
    watchdog.start()
    try:
        start_up = []
        for line in process.stdout:
            start_up.append(line)
            if line.startswith("Ctrl-C stops."):
                break
    finally:
        watchdog.cancel()
        stop(process)
    assert start_up and start_up[-1].startswith("Ctrl-C stops."), "".join(start_up)
    assert not [line for line in start_up if "alembic" in line], "".join(start_up)
    assert sum("progress store" in line and "schema revision" in line for line in start_up) == 1
