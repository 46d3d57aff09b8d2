"""Evaluation: the closed loop through the shipped decision core, the Table 2 arithmetic, and a tiny campaign."""

import dataclasses
import subprocess
import sys

import numpy as np
import pyarrow.parquet as pq
import pytest

from copilot.skills.bundle import load_bundle
from sim.profile_files import get_profile
from sim.tasks import get_task
from trainer.eval_campaign import Job, RunRecord, fly_job
from trainer.eval_report import summarise, table2
from trainer.evaluate import EvalConfig, evaluate, report_again


@pytest.fixture(scope="module")
def bundle():
    return load_bundle()


def _tiny_jobs():
    from trainer.eval_campaign import plan

    return plan("uneven", [get_profile("uneven-2")], ("A",), 2, ("nsc", "md-sc"))


@pytest.fixture(scope="module")
def alone():
    """``_tiny_jobs()`` flown in this process, each core stepped alone (no batch): uneven-2 on task A,
    runs 0 and 1, NSC and MD-SC."""
    from trainer.eval_campaign import run_jobs

    return run_jobs(_tiny_jobs(), workers=1, progress=False, batch=0)


def test_every_variant_of_a_run_meets_the_same_hand(bundle, alone):
    job = Job("uneven", get_profile("uneven-2"), "A", 0, ("nsc", "fixed-test", "nsc"))
    with pytest.raises(KeyError):
        fly_job(job, bundle)  # an unknown variant is refused, not flown as something else
    nsc, again = fly_job(dataclasses.replace(job, variants=("nsc", "nsc")), bundle)
    np.testing.assert_array_equal(nsc.error, again.error)  # same seed, same pilot noise, same flight
    assert (nsc.alpha == 1.0).all() and np.isnan(nsc.score).all()
    [other] = [r for r in alone if r.job.run == 1 and r.variant == "nsc"]  # the next run: another hand
    assert not np.allclose(other.error, nsc.error)


def _record(variant, error, alpha, task="A", run=0):
    job = Job("uneven", get_profile("uneven-1"), task, run, (variant,))
    ticks = len(get_task(task))
    return RunRecord(job, variant, np.full(ticks, error), np.full(ticks, alpha), np.full(ticks, np.nan),
                     np.full(ticks, -1, np.int8), {})


def test_table2_reports_runs_reductions_and_assistance():
    records = [_record("nsc", 2.0, 1.0), _record("nsc", 4.0, 1.0, run=1),
               _record("md-sc", 1.0, 0.5), _record("md-sc", 2.0, 0.1, run=1)]
    table = table2(records, ("nsc", "md-sc"))
    assert set(table) == {"hover", "strafe"}  # task A's sub-skills
    nsc, md = table["hover"]["nsc"], table["hover"]["md-sc"]
    assert (nsc.rmse, nsc.rmse_std, nsc.reduction, nsc.assistance) == (3.0, 1.0, None, 0.0)
    assert md.rmse == 1.5 and md.reduction == pytest.approx(50.0) and md.assistance == pytest.approx(0.7)
    assert md.runs == 2 and md.tick_std == pytest.approx(0.5)
    summary = summarise(records[2])
    assert summary.rmse_by == {"hover": 1.0, "strafe": 1.0} and summary.switches_per_min == 0.0


def test_a_tiny_campaign_writes_the_report_and_results(tmp_path):
    config = EvalConfig(out=tmp_path, tasks=("A",), runs=dict.fromkeys(("progressive", "uneven", "confusable",
                                                                         "expert"), 1),
                        levels=(1, 10), variants=("nsc", "sd-sc", "md-sc", "md-sc-plan"), workers=1,
                        progress=False,
                        fig4=("A", "uneven-2", 0))
    report = evaluate(config)
    text = report.read_text()
    for heading in ("paper Fig. 3", "paper Table 2", "paper Fig. 4", "switches per minute", "## confusable",
                    "MD-SC - SD-SC error, m [95% CI]", "Paired differences", "md-sc - sd-sc |", "Targeting",
                    "| md-sc | confusable-2 | hover |", "md-sc-plan - md-sc |", "| md-sc-plan | confusable-2 | hover |"):
        assert heading in text
    for figure in ("progressive_fig3.png", "uneven_fig4.png", "uneven_assistance.png", "confusable_assistance.png"):
        assert (tmp_path / figure).stat().st_size > 10_000
    runs = pq.read_table(tmp_path / "runs.parquet").to_pydict()
    # progressive 2 levels x 2 variants, uneven 3 pilots x 4, confusable 5 x 4, the expert level 6 x NSC
    assert len(runs["run"]) == 2 * 2 + 3 * 4 + 5 * 4 + 6
    ticks = pq.read_table(tmp_path / "ticks.parquet", columns=["alpha"])
    assert ticks.num_rows == len(runs["run"]) * len(get_task("A"))
    # The report rebuilt from the stored results, without flying, says the same.
    again = report_again(config).read_text()
    assert again.split("\n", 3)[3] == text.split("\n", 3)[3]


RAY_SCRIPT = """
import sys, numpy as np, ray
from sim.profile_files import get_profile
from trainer.eval_campaign import plan, run_jobs
jobs = plan("uneven", [get_profile("uneven-2")], ("A",), 2, ("nsc", "md-sc"))
records = run_jobs(jobs, workers=2, progress=False, ray_address="local")
ray.shutdown()
np.savez(sys.argv[1], error=np.array([r.error for r in records]), alpha=np.array([r.alpha for r in records]))
"""


def test_a_process_pool_and_a_local_ray_fly_what_one_process_flies(tmp_path, alone):
    """Each core stepped alone, in one process (``alone``); lockstep batches of one job over two processes; on Ray, one batch."""
    from trainer.eval_campaign import run_jobs

    jobs = _tiny_jobs()
    pooled = run_jobs(jobs, workers=2, progress=False, batch=1)
    assert [(r.job, r.variant) for r in pooled] == [(r.job, r.variant) for r in alone]
    for a, b in zip(alone, pooled):
        np.testing.assert_array_equal(a.error, b.error)
        np.testing.assert_array_equal(a.alpha, b.alpha)
    pytest.importorskip("ray")
    # Ray runs in a process of its own: its local instance leaves log files open at exit.
    out = tmp_path / "ray.npz"
    done = subprocess.run([sys.executable, "-c", RAY_SCRIPT, str(out)], capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stderr[-2000:]
    on_ray = np.load(out)
    np.testing.assert_array_equal(on_ray["error"], np.array([r.error for r in alone]))
    np.testing.assert_array_equal(on_ray["alpha"], np.array([r.alpha for r in alone]))


@pytest.mark.slow
def test_one_run_over_mavlink_flies_like_the_offline_rollout():
    """copilot demo + copilot pilot over real UDP, in real time at 2x (~60 s), against the offline rollout."""
    from trainer.eval_mavlink import compare_over_mavlink

    comparison = compare_over_mavlink("uneven-3", "A", runs=4, speed=2.0)  # weak at hover: the co-pilot assists
    print("\n" + comparison.table())
    assert set(comparison.rows) == {"hover", "strafe"}
    assert comparison.ok
