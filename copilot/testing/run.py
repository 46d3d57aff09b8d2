"""One flight through the co-pilot, summarised: the decisions it made and the commands that reached the vehicle."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Run"]


@dataclass
class Run:
    """A flight's slice of the service's recordings (``CopilotService.run_between``).

    ``decisions``: the decision record's rows (a pandas DataFrame, columns as
    ``copilot.skills.record`` lists them), ``t`` the proxy's monotonic clock. ``commands``: the
    tlog's command frames (``copilot.testing.wire.Command``), their ``time`` Unix time;
    ``clock_offset`` is Unix time minus the monotonic clock, which joins the two. ``report``: the
    scripted pilot's own ``FlightReport``, where one flew.
    """

    decisions: object
    commands: list = field(default_factory=list)
    clock_offset: float = 0.0
    report: object | None = None

    @property
    def session(self):
        """The rows of the co-pilot's training session (``k`` set): where it may assist."""
        return self.decisions[self.decisions["k"].notna()]

    @property
    def rmse(self) -> dict[str, float]:
        """Position RMSE per sub-skill of the task, m, as the scripted pilot measured it (empty for your own loop)."""
        return {} if self.report is None else self.report.rmse_by_subskill()

    @property
    def mean_alpha(self) -> dict[str, float]:
        """Mean alpha (1: the pilot alone) per sub-skill the co-pilot named, over the session's ticks
        (over every tick where no session ran)."""
        rows = self.session if len(self.session) else self.decisions
        rows = rows[rows["subskill"].notna()]
        return {str(s): float(a) for s, a in rows.groupby("subskill")["alpha"].mean().items()}

    @property
    def fallbacks(self) -> dict[str, int]:
        """Ticks on which the co-pilot fell back to the pilot's command, by reason."""
        return dict(Counter(str(f).split(":")[0] for f in self.decisions["fallback"].dropna()))

    def alpha_at(self, unix_times) -> np.ndarray:
        """The alpha each pilot frame at ``unix_times`` was blended with: that of the latest decision before it
        (a pilot frame is blended with the last step's alpha), 1 where that decision passed the pilot's
        command on (no ``u``), NaN before the first decision."""
        t = self.decisions["t"].to_numpy(dtype=float)
        alpha = np.where(self.decisions["u_roll"].isna(), 1.0, self.decisions["alpha"].to_numpy(dtype=float))
        i = np.searchsorted(t, np.asarray(unix_times, dtype=float) - self.clock_offset) - 1
        return np.where(i >= 0, alpha[np.clip(i, 0, None)], np.nan)

    def summary(self) -> str:
        alpha = ", ".join(f"{s} {a:.2f}" for s, a in sorted(self.mean_alpha.items()))
        rmse = ", ".join(f"{s} {r:.3f} m" for s, r in self.rmse.items())
        return (f"{len(self.decisions)} decisions ({len(self.session)} in a session), mean alpha: {alpha or '-'}; "
                f"RMSE: {rmse or '-'}; fallbacks: {self.fallbacks or 'none'}; {len(self.commands)} command frames")
