"""A training run's folder: per-epoch losses and metrics as CSV and JSON, loss curves as PNG.

Rows are dicts of ``epoch`` plus values named ``losses/...`` and ``metrics/...``, so a CSV
column or a plotted curve keeps the name the training loop gave it.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

__all__ = ["RunLog"]


class RunLog:
    """Collects one model's per-epoch rows; ``write`` saves ``<name>.csv``, ``<name>.json``, ``<name>_losses.png``."""

    def __init__(self, folder: Path, name: str):
        self.folder, self.name = Path(folder), name
        self.rows: list[dict] = []

    def log(self, epoch: int, **values: float) -> None:
        self.rows.append({"epoch": epoch, **{k: float(v) for k, v in values.items()}})

    def write(self) -> list[Path]:
        self.folder.mkdir(parents=True, exist_ok=True)
        columns = list(dict.fromkeys(k for row in self.rows for k in row))
        csv_path, json_path = self.folder / f"{self.name}.csv", self.folder / f"{self.name}.json"
        with csv_path.open("w", newline="") as f:
            writer = csv.DictWriter(f, columns)
            writer.writeheader()
            writer.writerows(self.rows)
        json_path.write_text(json.dumps(self.rows, indent=1) + "\n")
        from trainer.skill_plots import plot_losses

        return [csv_path, json_path, plot_losses(self.folder / f"{self.name}_losses.png", self.name, self.rows)]
