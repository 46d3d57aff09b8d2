"""The skill models' figures as a printed table, each marked against its target."""

from __future__ import annotations

from copilot.conventions import SUBSKILLS

__all__ = ["format_report"]


def _mark(ok: bool) -> str:
    return "ok" if ok else "MISS"


def _classifier(report: dict) -> list[str]:
    window = report.get("window")  # absent from the reports of bundles trained before streaming
    lines = [f"classifier, held-out pilots, online (streaming, every tick; in brackets the window classifier, "
             f"150 ticks every {window['classify_every']}, held):" if window else
             f"classifier, held-out pilots, online (window 150 every {report['classify_every']} ticks, held):"]
    for group in ("expert", "novice", "all"):
        r = report[group]
        hsmm, designed = (f" ({100 * window[group][key]:5.1f}%)" if window else ""
                          for key in ("accuracy_hsmm", "accuracy_designed"))
        lines.append(f"  {group:<7} vs HSMM {100 * r['accuracy_hsmm']:5.1f}%{hsmm}"
                     f"   vs designed {100 * r['accuracy_designed']:5.1f}%{designed}"
                     "   recall " + " ".join(f"{s} {100 * v:.0f}%" for s, v in r["recall_hsmm"].items()))
    r = report["all"]
    lines.append(f"  targets: >= 95% vs HSMM {_mark(r['accuracy_hsmm'] >= 0.95)}, "
                 f">= 90% vs designed {_mark(r['accuracy_designed'] >= 0.90)}")
    return lines


def _discriminators(reports: dict) -> list[str]:
    kinds = list(reports)
    lines = ["discriminators, held-out pilots, per HSMM sub-skill: AUC / expert mean / novice mean / expert under wrong z",
             f"  {'':<15}" + "".join(f"{k:>30}" for k in kinds)]
    for s in SUBSKILLS:
        cells = []
        for k in kinds:
            r = reports[k]["holdout"][s]
            wrong = f"{r['expert_wrong_subskill_mean']:.2f}" if "expert_wrong_subskill_mean" in r else "  - "
            ok = r["auc"] >= 0.95 and r["expert_mean"] > 0.7 and r["novice_mean"] < 0.3 and (
                r.get("expert_wrong_subskill_mean", 0.0) < 0.3)
            cells.append(f"{r['auc']:.3f} {r['expert_mean']:.2f} {r['novice_mean']:.2f} {wrong} {_mark(ok):>4}")
        lines.append(f"  {s:<15}" + "".join(f"{c:>30}" for c in cells))
    if all("progressive" in reports[k] for k in kinds):
        lines.append("progressive pilots: Spearman of mean score against level per task (target >= 0.9)")
        for task in reports[kinds[0]]["progressive"]:
            lines.append(f"  task {task:<10}" + "".join(
                f"{reports[k]['progressive'][task]['spearman']:>24.3f} {_mark(reports[k]['progressive'][task]['spearman'] >= 0.9):>4}"
                for k in kinds))
    if all("uneven" in reports[k] for k in kinds):
        lines.append("uneven pilots: mean score per designed sub-skill (weak ones starred); target: weak lowest")
        for pilot in reports[kinds[0]]["uneven"]:
            for k in kinds:
                r = reports[k]["uneven"][pilot]
                cells = " ".join(f"{s}{'*' if s in r['weak'] else ''} {v:.2f}" for s, v in r["mean_score"].items())
                lines.append(f"  {pilot:<11} {k:<14} {cells}  {_mark(r['weak_lowest'])}")
    return lines


def format_report(metrics: dict) -> str:
    """Every figure in ``metrics`` (as :func:`trainer.train_skills.train` returns them), one block per model."""
    lines = [f"held-out pilots: {', '.join(metrics['holdout'])}"]
    if "classifier" in metrics:
        lines += _classifier(metrics["classifier"])
    if "discriminators" in metrics:
        lines += _discriminators(metrics["discriminators"])
    return "\n".join(lines)
