# How the host talks to the rig and the limits it keeps (rig.configuration.RigConfig).
rig_id: rig-1               # the operator's name for this rig (rig check, rig history): one per rig
port: /dev/ttyUSB0          # serial device or pyserial URL
baud: 1000000               # bit/s (a pty ignores it)
telemetry_rate_hz: 1000     # asked of the device; one of its offered rates
max_velocity_m_s: 1.0       # every velocity command is clipped to this right before sending
travel_margin_m: 0.05       # the supervisor stops this far from a travel limit
answer_timeout_s: 1.0       # no reply within this: the rig is called silent
