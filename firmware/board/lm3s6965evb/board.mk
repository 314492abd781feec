# Build options of the lm3s6965evb port (included by firmware/Makefile).
#
# Under QEMU on a busy host the emulated CPU is now and then descheduled for 100 ms or
# more; the device then catches up on the telemetry samples that fell due meanwhile
# (stamped with their own device times) instead of skipping them, for up to 1 s.
BOARD_CFLAGS := -DRIG_TELEMETRY_MAX_LAG_US=1000000u
