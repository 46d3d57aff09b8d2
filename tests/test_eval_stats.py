"""Paired statistics and targeting metrics on hand-made runs: the bootstrap over runs, the pairing by run,
the statements the report may make, and where the assistance went."""

import numpy as np
import pytest
from scipy.stats import wilcoxon

from sim.profile_files import get_profile
from sim.tasks import get_task
from trainer.eval_campaign import Job, RunRecord
from trainer.eval_report import Summary, summarise
from trainer.eval_stats import compare, expert_levels, format_paired, paired, stated_differences, targeting


def _summary(variant, run, hover, strafe, assistance=(0.0, 0.0), profile="uneven-1"):
    return Summary("uneven", profile, 0, "A", run, variant, 0.0, 0.0, 0.0, {"hover": hover, "strafe": strafe},
                   {"hover": assistance[0], "strafe": assistance[1]})


def test_the_bootstrap_resamples_runs_with_a_fixed_seed():
    d = [1.0, 2.0, 3.0, 4.0, 5.0]
    result = paired(d)
    assert result.mean == 3.0 and result.runs == 5
    # The CI of a mean of 5 runs with population std sqrt(2): about 3 -+ 1.96 * sqrt(2 / 5).
    assert 1.6 < result.low < 2.0 and 4.0 < result.high < 4.4
    assert result.p == pytest.approx(wilcoxon(d).pvalue) == pytest.approx(0.0625)  # exact: 2 / 2^5
    assert paired(d) == result  # the same seed, the same interval
    assert result.clear and str(result) == f"+3.00 [{result.low:+.2f}, {result.high:+.2f}]"
    # Any resample of runs that all differ by the same amount gives that amount.
    same = paired([0.5] * 4)
    assert (same.low, same.high, same.p) == (0.5, 0.5, pytest.approx(0.125))
    # No difference at all: p 1, nothing to state; one run: no interval.
    assert paired([0.0, 0.0, 0.0]).p == 1.0 and not paired([0.0, 0.0, 0.0]).clear
    one = paired([2.0])
    assert one.mean == 2.0 and np.isnan(one.low) and not one.clear


def test_variants_are_paired_by_run_not_by_order():
    md = [_summary("md-sc", r, hover=h, strafe=1.0, assistance=(0.6, 0.1)) for r, h in enumerate((1.0, 2.0, 3.0, 4.0))]
    sd = [_summary("sd-sc", r, hover=h + 0.5, strafe=1.0 + s, assistance=(0.5, 0.1))
          for r, h, s in zip(range(4), (1.0, 2.0, 3.0, 4.0), (0.2, -0.2, 0.2, -0.2))]
    lone = _summary("sd-sc", 9, hover=100.0, strafe=100.0)  # no md-sc partner: left out
    table = compare([lone, *reversed(sd), *md], "md-sc", "sd-sc")
    error, assistance = table["hover"]
    assert (error.mean, error.low, error.high, error.runs) == (-0.5, -0.5, -0.5, 4) and error.clear
    assert assistance.mean == pytest.approx(0.1) and assistance.clear
    strafe, strafe_assistance = table["strafe"]
    assert strafe.mean == pytest.approx(0.0) and strafe.low < 0 < strafe.high and not strafe.clear
    assert not strafe_assistance.clear
    text = stated_differences(table, "md-sc", "sd-sc")
    assert "hover: lower error (-0.50 [-0.50, -0.50] m) and more assistance" in text
    assert "No clear difference in strafe." in text and "strafe:" not in text
    assert stated_differences({"strafe": table["strafe"]}, "md-sc", "sd-sc").endswith(
        "no difference whose CI excludes 0.")
    rows = format_paired([*md, *sd], ("nsc", "sd-sc", "md-sc"))
    assert "| md-sc - sd-sc | hover | 4 | **-0.50 [-0.50, -0.50]** |" in rows
    assert "sd-sc - md-sc" not in rows  # each pair once


def _record(variant, alpha_hover, alpha_strafe, error_hover=0.1, error_strafe=0.1, profile="uneven-3", run=0):
    task = get_task("A")
    hover = task.subskill == 0
    job = Job("uneven", get_profile(profile), "A", run, (variant,))
    return RunRecord(job, variant, np.where(hover, error_hover, error_strafe), np.where(hover, alpha_hover, alpha_strafe),
                     np.full(len(task), np.nan), np.full(len(task), -1, np.int8), {})


def test_targeting_takes_weakness_from_the_profile_and_expert_level_from_nsc():
    # uneven-3 is weak in hover; without correction it flies strafe at expert level and hover not.
    experts = [summarise(_record("nsc", 1.0, 1.0, 0.2, 0.3, profile=p)) for p in ("expert-1", "expert-2")]
    levels = expert_levels(experts)
    assert levels == {"hover": pytest.approx(0.2), "strafe": pytest.approx(0.3)}
    records = [_record("nsc", 1.0, 1.0, 2.0, 0.25), _record("md-sc", 0.5, 0.9), _record("sd-sc", 1.0, 0.5)]
    summaries = [summarise(r) for r in records]
    strafe_share = np.mean(get_task("A").subskill == 2)
    md = targeting(records, summaries, "md-sc", "uneven-3", levels)
    assert md.expert_level == ("strafe",)
    assert (md.weak, md.strong, md.missed) == (pytest.approx(0.5), pytest.approx(0.1), 0.0)
    assert md.needless == pytest.approx(0.1 * strafe_share / (0.1 * strafe_share + 0.5 * (1 - strafe_share)))
    sd = targeting(records, summaries, "sd-sc", "uneven-3", levels)
    assert (sd.weak, sd.needless, sd.missed) == (0.0, 1.0, 1.0)  # all of it in strafe; every hover tick missed
    with pytest.raises(ValueError, match="no runs of md-sc-ref"):
        targeting(records, summaries, "md-sc-ref", "uneven-3", levels)
