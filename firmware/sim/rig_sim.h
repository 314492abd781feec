/*
 * The simulator's board for the firmware core: the core's simulator build
 * (RIG_FW_SIM=1) as a shared library that the Python simulator drives (rig/sim/cfirmware.py,
 * through ctypes). The simulated plant, its sensors, the operator and the injected
 * faults stay in Python (rig/sim/board.py); this file is only the HAL between them.
 *
 * Inputs are values the simulator writes before each call (rig_sim_inputs, or the
 * arguments of rig_sim_poll) and whenever one changes during a call (a callback may call
 * rig_sim_inputs again): the HAL's input functions read them. Outputs, transmitted
 * frames and simulator commands are callbacks into the simulator, made at the moment
 * the core makes them, so their order is the core's.
 *
 * Everything is in the wire's integers (um, um/s, us, counts). One rig_sim is one
 * device: the memory (rig_sim_size() bytes, 8-byte aligned) belongs to the caller. Host
 * only; not part of a port.
 */
#ifndef RIG_SIM_H
#define RIG_SIM_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

/* Input flags (rig_sim_inputs' `flags`). */
enum {
    RIG_SIM_IN_ENCODER_ERROR = 1u,
    RIG_SIM_IN_ESTOP = 2u,
    RIG_SIM_IN_SWITCH_MIN = 4u,
    RIG_SIM_IN_SWITCH_MAX = 8u,
    RIG_SIM_IN_HELD = 16u,
    RIG_SIM_IN_DRIVE_NOT_READY = 32u
};

/* Which output rig_sim_output_fn reports. */
enum { RIG_SIM_OUT_VELOCITY = 0, RIG_SIM_OUT_QUICK_STOP = 1, RIG_SIM_OUT_CLAMP = 2, RIG_SIM_OUT_ENABLE = 3 };

/* An output changed: RIG_SIM_OUT_VELOCITY (um/s), _QUICK_STOP, _CLAMP or _ENABLE (0 or
 * 1); returns whether the write succeeded (rig_hal.h's output status). */
typedef bool (*rig_sim_output_fn)(int32_t output, int32_t value);
/* One whole frame to transmit (delimiter included); false: dropped. */
typedef bool (*rig_sim_write_fn)(const uint8_t *frame, uint32_t length);
/* A simulator command to carry out (rig_hal.sim_command): `type` RIG_SIM_HOLD (a: the
 * angle in urad), RIG_SIM_RELEASE, RIG_SIM_FAULT (a: kind, b: value in millionths) or
 * RIG_CLAMP (released); encoder_zero is the ZeroEncoder offset now, in counts. */
typedef void (*rig_sim_command_fn)(uint8_t type, int32_t a, int32_t b, int32_t encoder_zero);

/* Bytes to allocate for one device. */
size_t rig_sim_size(void);

/* The rig_device_config board settings (rig_device.h) that the simulator chooses. */
typedef struct {
    uint16_t features;
    uint16_t stop_hold_ms;
    uint32_t sample_window_us;
    uint16_t output_refresh_ms;
    uint8_t loop_rate_count;      /* the balance loop's rates (none: 0) */
    uint16_t loop_rates_hz[8];
    uint16_t max_link_grace_ms;
} rig_sim_settings;

/* Power-up with this configuration (firmware_id: 16 bytes, NUL-padded) and these
 * callbacks; false if the core refuses the configuration (rig_device_init). The
 * simulated board's reset cause is POWER_ON, its board counters zero. */
bool rig_sim_init(void *memory, const char *firmware_id, uint32_t counts_per_turn, int32_t travel_min_um,
                  int32_t travel_max_um, int32_t max_velocity_um_s, uint16_t watchdog_ms, uint8_t rate_count,
                  const uint16_t *rates_hz, const rig_sim_settings *settings, rig_sim_output_fn output,
                  rig_sim_write_fn write, rig_sim_command_fn command);

/* The board's inputs from now on. */
void rig_sim_inputs(void *memory, uint64_t now_us, int32_t encoder_counts, int32_t position_um,
                    int32_t velocity_um_s, uint32_t flags);

/* Received bytes (rig_device_receive). */
void rig_sim_receive(void *memory, const uint8_t *data, size_t length);

/* Set the inputs, then rig_device_poll; returns what it returns (its next deadline). */
uint64_t rig_sim_poll(void *memory, uint64_t now_us, int32_t encoder_counts, int32_t position_um,
                      int32_t velocity_um_s, uint32_t flags);

/* The observable state: out[0] faults, [1] status, [2] commanded velocity (um/s),
 * [3] telemetry rate (Hz), [4] encoder zero (counts), [5] seq of the next frame sent,
 * [6] clamped (0/1), [7] drive enabled (0/1), [8] late samples, [9] output failures,
 * [10] frames dropped. */
#define RIG_SIM_OBSERVED 11
void rig_sim_observe(const void *memory, int64_t out[RIG_SIM_OBSERVED]);

/* The balance loop's state as rig_device_state_equal compares it (rig/sim/loop.py's
 * equal_state order), then the next tick's time and whether a report is owed. */
#define RIG_SIM_LOOP_OBSERVED 26
void rig_sim_observe_loop(const void *memory, int64_t out[RIG_SIM_LOOP_OBSERVED]);
/* The estimator's and the tracking estimate's [x, x', alpha, alpha'] in the loop's formats
 * (positions 19 and 20 of rig_sim_observe_loop are left 0 for these). */
void rig_sim_estimates(const void *memory, int32_t out[8]);

/* The receiver counters in rig_counters' order (13 values). */
void rig_sim_counters(const void *memory, uint32_t out[13]);

#endif
