# The balance loop (rig.control.config.BalanceConfig). SI units: s, Hz, m, m/s, rad, rad/s.
rate_hz: 1000               # loop rate, at least 200
telemetry_rate_hz: null     # null: the smallest rate the device offers at or above rate_hz
duration_s: 10.0            # how long to hold after the catch
catch_angle_rad: 0.15       # the controller engages when |alpha| is within this of upright
catch_timeout_s: 30.0       # give up (aborted, not_caught) if nothing is caught in this time
x_ref_m: null               # cart set point; null: the middle of the travel
velocity_filter_hz: 40.0    # corner of the low-pass on the differenced angle (alpha')
estimator: filtered         # filtered (difference, the default) or kalman (observer; --estimator)
kalman:                     # estimator: kalman: the steady-state Kalman filter's noise model
  angle_noise_rad: 0.0002   # encoder angle noise (the encoder quantum is added in quadrature)
  position_noise_m: 0.00001 # cart position noise
  angle_accel_noise_rad_s2: 20.0  # process noise: unmodelled alpha'' (friction, model errors)
  cart_accel_noise_m_s2: 3.0      # process noise: unmodelled x''
encoder_sign: 1.0           # -1 for an encoder mounted reversed
push_rad_s: 0.5             # --fault push: the pendulum's velocity jumps by this
link_down_s: 0.0            # --fault link_down: for this long (0: the rest of the run)
encoder_stuck_s: 0.0        # --fault encoder_stuck: for this long (0: the rest of the run)
estop_button_s: 0.5         # --fault estop_button: the e-stop button held this long (0: until the simulator stops)
encoder_error_s: 0.5        # --fault encoder_error: the encoder signals an error this long (0: likewise)
status_interval_s: 0.2      # terminal status line redraw interval
log_dir: logs               # where the per-tick MCAP logs go (unless --out)
nominal_plant:              # designed on when no --params results file is given
  length_m: 0.5             # uniform bar, k = 3g/(2l)
  drive_per_s: 20.0         # a of eq. (1)
  viscous_per_s: 0.2107     # cubic model c1 (the paper's fit); the slope at zero velocity
  cubic_s_rad2: -0.1116     # cubic model c2 (does not enter the linearisation)
design:                     # LQR cost: sum z'Qz + R u^2, z = [x - x_ref, x', alpha, alpha']
  q: [100.0, 0.0, 10.0, 0.0]
  r: 1.0
supervisor:
  angle_limit_rad: 0.5      # |alpha| beyond this once engaged: fell
  travel_margin_m: null     # null: travel_margin_m of configs/rig.yaml
  stale_ticks: 20           # no new sample for this many ticks: stop
  link_timeout_s: 0.1       # ... and none within this: link lost
  frozen_encoder_s: 0.08    # angle unchanged this long ...
  frozen_encoder_travel_m: 0.003   # ... while the cart moved this far: encoder frozen
  clamp_on_stop: true       # clamp the cart after zeroing the velocity
realtime:
  spin_s: 0.0003            # sleep until this long before a deadline, then spin
  fifo_priority: 50         # SCHED_FIFO priority (0: normal scheduling)
  lock_memory: true         # mlockall
  timer_slack_ns: 1         # prctl(PR_SET_TIMERSLACK)
  switch_interval_s: 0.00005 # interpreter thread switch interval during the run (GIL hand-over)
swing_up:                   # rig balance --swing-up (rig.control.swingup); gains chosen by measurement (benchmarks/bench_swingup.py)
  acceleration_m_s2: 4.0    # limit of the wanted cart acceleration
  energy_gain: 20.0         # gain on the energy error (fraction of the upright's energy)
  energy_target_fraction: 1.04  # the energy aimed at: above the upright's, so the bar arrives at the top, not short of it
  position_gain_per_s2: 20.0  # spring on the cart position (keeps the swing-up inside the track)
  velocity_gain_per_s: 3.0  # damper on the cart velocity
  max_velocity_m_s: 1.0     # clip of the swing-up's commands (the rig's safe maximum clips too)
  kick_energy_fraction: 0.01  # below this energy (fraction of the upright's) and rest_rate_rad_s ...
  rest_rate_rad_s: 0.2      # ... the bar is at rest: the law pushes to start it
  catch_angle_rad: 0.25     # the LQR takes over within this of upright ...
  catch_rate_rad_s: 3.0     # ... with |alpha'| below this ...
  catch_energy_fraction: 0.2  # ... and the energy within this fraction of the upright's
  catching_s: 0.5           # the catching phase's length; then balancing
  catch_predict: true       # catch only when the LQR's predicted transient (with the clip) stays within ...
  catch_track_fraction: 0.85  # ... this fraction of the safe half-span ...
  catch_angle_fraction: 0.9   # ... and this fraction of the angle limit; else wait for a better moment
  timeout_s: 15.0           # cap on one swing-up (from the start or a fall to the catch)
  max_attempts: 3           # swing-ups in all (a failed catch or a fall starts the next)
  energy_limit_fraction: 1.4  # stop if the energy passes this fraction of the upright's while swinging or letting down
  let_down_damping_m_s2_per_rad_s: 0.6  # let-down: x'' = this * theta' cos(theta), energy only out
  let_down_position_gain_per_s2: 5.0    # let-down: spring on the cart
  let_down_velocity_gain_per_s: 1.0     # let-down: damper on the cart
  hanging_energy_fraction: 0.002 # the let-down ends below this energy with the cart still ...
  let_down_timeout_s: 15.0  # ... or after this long
online:                     # estimated while the loop runs (rig.control.online), re-designed at hand-over points
  drive: true               # the drive constant a of eq. (1), from the run's own motion
  friction: true            # viscous and Coulomb friction, while the bar swings
  redesign: true            # load the gains designed for the estimate before the catch and at it
  window_s: 0.02            # the drive estimate's window (one equation of eq. (1) integrated)
  min_windows: 20           # converged after this many windows ...
  converged_rel: 0.01       # ... with a relative standard error at most this
  redesign_threshold: 0.02  # re-design when the estimate is this far (relative) from the gains' a
  schedule_low: 0.5         # the gains are designed before the run for a from this ...
  schedule_high: 2.0        # ... to this times the design's ...
  schedule_step: 0.03       # ... this far apart (relative)
