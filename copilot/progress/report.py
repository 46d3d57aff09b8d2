"""A trainee's progress as ``copilot progress`` shows it: a table across sessions and its curves (PNG).

Both read the dict ``ProgressStore.progress`` returns (the body of ``GET /trainees/{id}/progress``).
The curves: per sub-skill the mean score by session with the authority thresholds 0.3 / 0.7
(under them the co-pilot takes over more), and below the mean assistance and the position RMSE.
"""

from __future__ import annotations

from pathlib import Path

from copilot.conventions import SCORE_THRESHOLDS, SUBSKILL_COLOURS, SUBSKILLS

__all__ = ["format_progress", "plot_progress"]


def _cell(part: dict | None) -> str:
    if part is None:
        return "-"
    score = "  -  " if part["mean_score"] is None else f"{part['mean_score']:.2f}"
    return f"{score} {part['seconds']:4.0f}s"


def format_progress(progress: dict) -> str:
    """One row per session: start, task, flight time, per sub-skill "mean score  seconds", assistance, RMSE."""
    trainee, rows = progress["trainee"], progress["sessions"]
    name = trainee["name"] or "(unnamed)"
    lines = [f"trainee {name} (id {trainee['id']}): {len(rows)} session{'s' * (len(rows) != 1)}",
             "flown: how far into the task; per sub-skill: mean score (0 novice .. 1 expert) and seconds in it; "
             "assist: mean 1 - alpha; RMSE: position error from the task's expert reference", ""]
    header = ["#", "started (UTC)", "task", "flown", "time", *SUBSKILLS, "assist", "RMSE m", "modes", "flew with",
              "ended"]
    table = [header]
    for i, s in enumerate(rows, start=1):
        rmse = "-" if s["tracking_rmse_m"] is None else f"{s['tracking_rmse_m']:.2f}"
        table.append([str(i), s["started"][:16].replace("T", " "), s["task"], f"{s['task_fraction']:.0%}",
                      f"{s['duration_s']:.0f}s",
                      *(_cell(s["subskills"].get(k)) for k in SUBSKILLS),
                      f"{s['mean_assistance']:.2f}", rmse, ",".join(s["modes"]), ",".join(s["inputs"]) or "-",
                      s["end_reason"]])
    widths = [max(len(row[c]) for row in table) for c in range(len(header))]
    lines += ["  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip() for row in table]
    return "\n".join(lines)


def plot_progress(progress: dict, path: str | Path) -> Path:
    """Draw the curves across sessions to ``path`` (PNG); the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    rows = progress["sessions"]
    number = list(range(1, len(rows) + 1))
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8.0, 6.0), sharex=True, height_ratios=(3, 2))
    for k in SUBSKILLS:
        scores = [s["subskills"].get(k, {}).get("mean_score") for s in rows]
        if all(v is None for v in scores):
            continue  # never flown (task A has no turn): no empty entry in the legend
        top.plot(number, [float("nan") if v is None else v for v in scores], marker="o", color=SUBSKILL_COLOURS[k],
                 label=k)
    for threshold in SCORE_THRESHOLDS:
        top.axhline(threshold, color="grey", lw=0.8, ls="--")
    top.set_ylim(0, 1)
    top.set_ylabel("mean score")
    top.legend(loc="lower right", fontsize="small", ncols=3)
    name = progress["trainee"]["name"] or "(unnamed)"
    top.set_title(f"{name}: score per sub-skill across sessions")
    bottom.plot(number, [s["mean_assistance"] for s in rows], marker="o", color="tab:red", label="assistance")
    bottom.set_ylabel("mean assistance (1 - alpha)")
    bottom.set_ylim(0, 1)
    error = bottom.twinx()
    error.plot(number, [float("nan") if s["tracking_rmse_m"] is None else s["tracking_rmse_m"] for s in rows],
               marker="s", color="black", label="position RMSE")
    error.set_ylabel("position RMSE, m")
    error.set_ylim(bottom=0)
    bottom.legend(handles=bottom.get_lines() + error.get_lines(), loc="upper right", fontsize="small")
    bottom.set_xlabel("session")
    bottom.set_xticks(number, [f"{i}\n{s['task']}" for i, s in zip(number, rows)])
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
