"""What training reports: the held-out figures beside their yardsticks."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hgtool.learn.evaluation import TrialError, Yardsticks


@dataclass(frozen=True)
class Dagger:
    """DAgger's iterates as they drove at the training places: the success rate of each
    (0: the nets before any round; the last: after all of them), and the one kept."""

    success_rates: list[float] = field(default_factory=list)
    chosen: int | None = None


@dataclass
class Report:
    arch: str
    history: int
    trials_train: int
    trials_val: int
    joint_error_deg: dict[str, dict[str, float]]
    final: list[TrialError]
    train_seconds: float
    model: str | None = None
    epochs: list[int] = field(default_factory=list)
    yardsticks: Yardsticks = field(default_factory=Yardsticks)
    # how ``final`` was measured: the model's own rollout fed the recorded object
    # positions (open loop, as the paper extracted its sequence), or the model driving the
    # simulated rig from each trial's start through the camera (closed loop)
    final_mode: str = "open loop"
    teacher: str = "commands"
    dagger: Dagger = field(default_factory=Dagger)

    def summary(self, values: Sequence[float]) -> dict[str, float | None]:
        if not values:
            return {"median": None, "max": None, "p90": None}
        return {"median": float(np.median(values)), "max": float(np.max(values)),
                "p90": float(np.percentile(values, 90))}

    def to_json(self) -> dict[str, Any]:
        mm = self.summary([e.final_mm for e in self.final])
        pct = self.summary([e.final_pct for e in self.final])
        y = self.yardsticks

        def median(errs: list[TrialError], of_mm: bool = False) -> dict[str, float | None]:
            return {"median": self.summary([e.final_mm if of_mm else e.final_pct
                                            for e in errs])["median"]}

        return {
            "model": self.model, "arch": self.arch, "history": self.history,
            "trials": {"train": self.trials_train, "val": self.trials_val},
            "joint_error_deg": self.joint_error_deg,
            "final_error_mm": {"median": mm["median"], "max": mm["max"]},
            "final_error_pct": {"median": pct["median"], "max": pct["max"]},
            "final_error_mode": self.final_mode, "teacher": self.teacher,
            "repeat_error_pct": median(y.repeats),
            "repeat_mean_error_pct": median(y.repeat_mean),
            "servo_step_mm": median(y.servo_step, of_mm=True),
            "servo_step_pct": median(y.servo_step),
            "servo_rounding_pct": median(y.servo_rounding),
            "dagger": {"success_at_training_places": self.dagger.success_rates,
                       "chosen": self.dagger.chosen},
            "train_seconds": round(self.train_seconds, 3),
        }
