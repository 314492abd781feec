# The simulated rig (rig.configuration.SimConfig): true plant, sensors and device behaviour.
# Friction: the paper's Coulomb model, tau = c1 w + c2 sgn(w), c1 = 0.06151, c2 = 0.04273.
plant:
  length_m: 0.5             # uniform bar: k = 3g/(2l); or give stiffness_per_s2 instead
  drive_per_s: 20.0         # a of eq. (1), 1/s
  viscous_per_s: 0.06151    # c1
  coulomb_rad_s2: 0.04273   # c2
  cubic_s_rad2: 0.0
  quadratic_per_rad: 0.0
  stribeck_rad_s2: 0.0
  stribeck_velocity_rad_s: 0.1
  torque_bias_rad_s2: 0.0
  angle_offset_rad: 0.0
firmware: python            # device logic: python, or c (the C firmware core of firmware/, built on first use)
firmware_id: rig-sim 0.1
counts_per_turn: 16384      # encoder resolution
angle_noise_rad: 0.0002     # white noise on the angle before quantisation, rad
cart_position_noise_m: 0.0
travel_min_m: -0.4
travel_max_m: 0.4
max_velocity_m_s: 1.5       # the drive's own maximum
watchdog_s: 0.1             # device watchdog
latency_s: 0.0              # one-way link latency
telemetry_rates_hz: [100, 200, 500, 1000]
physics_rate_hz: 4000       # must be a multiple of every telemetry and loop rate
loop_rates_hz: [500, 1000, 2000, 4000]  # the balance loop on the device (rig balance --on-device); [] for none
max_link_grace_s: 1.0       # the longest the device loop balances on after the link is lost
hold_angle_rad: 1.0         # where the simulated operator holds the bar before release
start_angle_rad: 0.0        # power-up angle (pi - 0.05 starts near upright)
push_rad_s: 0.5             # a `push` fault's velocity jump
seed: 0
