# The recorder (rig.commands.record.RecordConfig): `rig record` reads this file.
# Times in s, angles in rad (0 = hanging), velocities in m/s.
out_dir: logs                 # where recordings go without --out
max_duration_s: 300.0         # longest free vibration without --duration
release_timeout_s: 60.0       # time to lift the pendulum, hold it still and let go
lift_threshold_rad: 0.1       # farther than this from hanging = lifted
still_window_s: 0.2           # held = moving less than release_drop_rad / 2 over this window
release_drop_rad: 0.02        # falling back from the held angle by this much = released
sim_hold_angle_rad: null      # simulated rig: where it holds the bar (null: sim config's hold_angle_rad)
sim_hold_s: 0.5               # simulated rig: how long it holds the bar still before letting go
decay_window_s: 2.0           # amplitude = half the peak-to-peak angle over this window (> one period)
end_noise_factor: 8.0         # decayed when the amplitude is below this many noise standard deviations
end_min_counts: 3             # ... and at least this many encoder steps
poll_interval_s: 0.02         # samples are fetched and written this often
link_timeout_s: 0.5           # no sample for this long: the rig is gone
progress_interval_s: 0.2      # refresh of the progress line at a terminal
flush_interval_s: 0.5         # log time between flushes (<= 1 s: a crash loses at most this)
drive_step:                   # `rig record --drive-step`: +v, 0, -v, 0, -v, 0, +v, 0
  velocity_m_s: 0.2
  step_s: 0.5
  cycles: 2
  settle_s: 0.5
