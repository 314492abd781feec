"""The recorder's settings (configs/record.yaml), validated when loaded.

Every number is finite and within its declared range (`rig.configuration.number`).

Failure modes: `ValueError` from a dataclass's checks, which `rig.configuration.load` turns into
a `ConfigError` naming the file, the key and the allowed range.
"""

from __future__ import annotations

import dataclasses

from rig.configuration import TWO_TURNS, check_numbers, number


@dataclasses.dataclass(frozen=True)
class DriveStepConfig:
    """Velocity steps for the drive constant: ``velocity_m_s`` for ``step_s`` each.

    cycles: repetitions of (+v, 0, -v, 0, -v, 0, +v, 0) (``--duration`` repeats cycles to
    fill it instead). settle_s: time at rest before the first step and after the last.
    """

    velocity_m_s: float = number(0.2, 0, 10, low_open=True, unit="m/s")
    step_s: float = number(0.5, 0, 60, low_open=True, unit="s")
    cycles: int = number(2, 1, 1000)
    settle_s: float = number(0.5, 0, 60, unit="s")

    def __post_init__(self) -> None:
        check_numbers(self)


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
    max_duration_s: float = number(300.0, 0, 86_400, low_open=True, unit="s")
    release_timeout_s: float = number(60.0, 0, 3600, low_open=True, unit="s")
    lift_threshold_rad: float = number(0.1, 0, 3, low_open=True, unit="rad")
    still_window_s: float = number(0.2, 0, 60, low_open=True, unit="s")
    release_drop_rad: float = number(0.02, 0, 3, low_open=True, unit="rad")
    sim_hold_angle_rad: float | None = number(None, -TWO_TURNS, TWO_TURNS, unit="rad")
    sim_hold_s: float = number(0.5, 0, 60, unit="s")
    decay_window_s: float = number(2.0, 0, 60, low_open=True, unit="s")
    end_noise_factor: float = number(8.0, 0, 1e6, low_open=True)
    end_min_counts: int = number(3, 0, 1 << 24, unit="counts")
    poll_interval_s: float = number(0.02, 0, 1, low_open=True, unit="s")
    link_timeout_s: float = number(0.5, 0, 60, low_open=True, unit="s")
    progress_interval_s: float = number(0.2, 0, 60, low_open=True, unit="s")
    flush_interval_s: float = number(0.5, 0, 1, low_open=True, unit="s", why="the crash-loss budget is 1 s")
    drive_step: DriveStepConfig = dataclasses.field(default_factory=DriveStepConfig)

    def __post_init__(self) -> None:
        check_numbers(self)
        if self.release_drop_rad >= self.lift_threshold_rad:
            raise ValueError("release_drop_rad must be below lift_threshold_rad")
