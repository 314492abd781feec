"""The recorder's settings (configs/record.yaml), validated when loaded.

Failure modes: `ValueError` from a dataclass's checks, which `rig.configuration.load` turns into
a `ConfigError` naming the file and key.
"""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class DriveStepConfig:
    """Velocity steps for the drive constant: ``velocity_m_s`` for ``step_s`` each.

    cycles: repetitions of (+v, 0, -v, 0, -v, 0, +v, 0) (``--duration`` repeats cycles to
    fill it instead). settle_s: time at rest before the first step and after the last.
    """

    velocity_m_s: float = 0.2
    step_s: float = 0.5
    cycles: int = 2
    settle_s: float = 0.5

    def __post_init__(self) -> None:
        for name in ("velocity_m_s", "step_s", "cycles"):
            if not getattr(self, name) > 0:
                raise ValueError(f"drive_step.{name} must be positive")
        if self.settle_s < 0:
            raise ValueError("drive_step.settle_s must not be negative")


@dataclasses.dataclass(frozen=True)
class RecordConfig:
    """The recorder's settings (configs/record.yaml); times in s, angles in rad.

    out_dir: where logs go without --out. max_duration_s: the longest free vibration
    without --duration. release_timeout_s: how long to wait for the bar to be lifted and
    released. lift_threshold_rad: a bar farther than this from hanging counts as lifted.
    still_window_s / release_drop_rad: lifted and moving less than release_drop_rad over
    still_window_s counts as held; falling away from the held angle by more than
    release_drop_rad is the release. sim_hold_angle_rad: where the simulated rig's
    "operator" holds the bar (None: the sim config's hold_angle_rad); sim_hold_s: how
    long before letting go. decay_window_s: the window of the amplitude (longer than a
    period). end_noise_factor, end_min_counts: the amplitude that counts as decayed into
    the noise. poll_interval_s: how often samples are fetched and written.
    link_timeout_s: no sample for this long = the rig is gone. progress_interval_s:
    refresh of the progress line (wall time). flush_interval_s: log time between
    flushes (at most 1 s: the crash-loss budget).
    """

    out_dir: str = "logs"
    max_duration_s: float = 300.0
    release_timeout_s: float = 60.0
    lift_threshold_rad: float = 0.1
    still_window_s: float = 0.2
    release_drop_rad: float = 0.02
    sim_hold_angle_rad: float | None = None
    sim_hold_s: float = 0.5
    decay_window_s: float = 2.0
    end_noise_factor: float = 8.0
    end_min_counts: int = 3
    poll_interval_s: float = 0.02
    link_timeout_s: float = 0.5
    progress_interval_s: float = 0.2
    flush_interval_s: float = 0.5
    drive_step: DriveStepConfig = dataclasses.field(default_factory=DriveStepConfig)

    def __post_init__(self) -> None:
        for name in (
            "max_duration_s",
            "release_timeout_s",
            "lift_threshold_rad",
            "still_window_s",
            "release_drop_rad",
            "decay_window_s",
            "end_noise_factor",
            "poll_interval_s",
            "link_timeout_s",
            "progress_interval_s",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive")
        if not 0 < self.flush_interval_s <= 1.0:
            raise ValueError("flush_interval_s must be in (0, 1] s")
        if self.release_drop_rad >= self.lift_threshold_rad:
            raise ValueError("release_drop_rad must be below lift_threshold_rad")
