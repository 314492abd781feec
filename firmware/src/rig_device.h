/*
 * The rig's device side: the state machine of PROTOCOL.md section 5 behind a HAL.
 *
 * A device is fed bytes and time: rig_device_receive takes received bytes (from the
 * main loop; an interrupt only queues them, see rig_ring.h) and answers complete
 * commands at once; rig_device_poll runs the periodic work (watchdog, e-stop, encoder
 * and drive inputs, travel limits, the drive's enable, telemetry on the device clock)
 * and returns when it next wants to run: the board wakes its main loop then (and at
 * least once per millisecond), so telemetry is read on its grid. Both from the same
 * context: the device is not reentrant. Everything it does to the world goes through
 * the rig_hal (rig_hal.h).
 *
 * Build options: RIG_FW_SIM=1 builds the simulator's device (status SIMULATED, the
 * simulator commands 0x70-0x72 carried out through rig_hal.sim_command); the default,
 * RIG_FW_SIM=0, is real firmware, which answers them Nack(UNSUPPORTED).
 *
 * The balance loop (rig_loop.h, PROTOCOL.md 5.10) runs inside rig_device_poll: a board
 * that offers loop rates (rig_device_config.loop_rates_hz) runs its ticks at the grid
 * points of the loaded rate on its clock, so the tick's source is the board's clock:
 * a timer that wakes the main loop at the deadline poll returns, the simulated plant's
 * steps, or a hardware-in-the-loop plant's frames that set the clock (firmware/docs/loop.md).
 *
 * Failure modes: rig_device_init refuses a configuration the protocol cannot announce
 * or the device cannot honour (returns false; the device must not be used: the board
 * keeps the drive disabled). Nothing else fails: bad input is counted and answered as
 * the spec says, a failed output latches DRIVE_FAULT (PROTOCOL.md 5.8).
 */
#ifndef RIG_DEVICE_H
#define RIG_DEVICE_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "rig_frame.h"
#include "rig_hal.h"
#include "rig_loop.h"
#include "rig_protocol.h"

#ifndef RIG_FW_SIM
#define RIG_FW_SIM 0
#endif

/* Defaults for the board settings of rig_device_config (a port may take them). */
#define RIG_DEFAULT_STOP_HOLD_MS 200u      /* the quick stop brakes with the drive enabled this long */
#define RIG_DEFAULT_SAMPLE_WINDOW_US 50u   /* a reading later than this after its grid point is late */
#define RIG_INPUT_PERIOD_US 1000u          /* poll at least this often (inputs, watchdog) */

/* What the device announces in HelloReply and enforces. */
typedef struct {
    char firmware_id[RIG_FIRMWARE_ID_SIZE]; /* ASCII, NUL-padded (16 characters need no NUL) */
    uint32_t counts_per_turn;
    int32_t travel_min_um;                  /* below travel_max_um */
    int32_t travel_max_um;
    int32_t max_velocity_um_s;              /* > 0 */
    uint16_t watchdog_ms;                   /* > 0 */
    uint8_t rate_count;                     /* 1..RIG_MAX_TELEMETRY_RATES */
    uint16_t rates_hz[RIG_MAX_TELEMETRY_RATES]; /* each divides 1 000 000 (whole-us periods) */
    uint16_t features;                      /* RIG_FEATURE_* the board has (Capabilities); the
                                               simulator build adds SIMULATED itself */
    uint16_t stop_hold_ms;                  /* quick stop with the drive still enabled, <= 10000 */
    uint32_t sample_window_us;              /* below the shortest telemetry period */
    uint16_t output_refresh_ms;             /* write every output again this often; 0: on change only */
    /* the balance loop on the device (PROTOCOL.md 5.10): none when loop_rate_count is 0 */
    uint8_t loop_rate_count;                /* 0..RIG_MAX_LOOP_RATES */
    uint16_t loop_rates_hz[RIG_MAX_LOOP_RATES]; /* each divides 1 000 000 */
    uint16_t max_link_grace_ms;             /* the longest link grace LoadLimits may ask for */
} rig_device_config;

/* The state machine's state: everything but the receiver. */
typedef struct {
    uint16_t tx_seq;               /* seq of the next frame sent */
    uint16_t faults;               /* latched RIG_FAULT_* */
    bool clamped;
    bool watchdog_armed;
    bool inside_travel;            /* the cart was off both travel limits at the last check */
    bool estop_was_pressed;
    int32_t requested_velocity_um_s; /* the last accepted SetVelocity (0 after any stop) */
    int32_t encoder_zero;          /* raw count that reads 0 (ZeroEncoder) */
    uint16_t telemetry_rate_hz;    /* 0: off */
    uint32_t telemetry_period_us;
    uint64_t next_sample_us;       /* device time of the next telemetry sample */
    uint64_t last_command_us;      /* device time of the last valid command (the watchdog's) */
    bool engaged;                  /* the drive was engaged at the last output pass (5.8) */
    uint64_t release_until_us;     /* quick stop with the enable on until then */
    bool output_pending;           /* an output write failed at the last pass: retried at each poll */
    uint64_t last_refresh_us;
    /* Diagnostics' counters the core keeps */
    uint32_t late_samples;
    uint32_t output_failures;
    uint32_t tx_frames_dropped;
    /* the balance loop (rig_loop.h): its loads, its run, its tick grid */
    rig_loop loop;
    uint64_t next_tick_us;         /* device time of the next loop tick (while loaded) */
    bool ticked;                   /* the last poll ran a tick ... */
    bool tick_reported;            /* ... whose LoopReport is due with the telemetry sample */
    bool report_due;               /* a LoopReport is owed (a stop, a phase change) */
    rig_sensors tick_reading;      /* the last tick's reading (telemetry at the tick carries it) */
    /* what the HAL was last told (successfully), so outputs are written only when they change */
    int32_t out_velocity_um_s;
    bool out_quick_stop;
    bool out_clamp;
    bool out_enable;
} rig_device_state;

typedef struct {
    rig_hal hal;
    rig_device_config config;
    rig_receiver rx;
    rig_device_state state;
} rig_device;

/* Power-up (PROTOCOL.md 5.9): check `config`, copy it and `hal`, reset everything, ask
 * the board why it started (DEVICE_RESET after an MCU watchdog or fault-handler reset),
 * and tell the HAL: drive disabled, velocity 0, clamp released, quick stop on only if a
 * fault is latched. Returns false (and leaves the device unusable) if the configuration
 * is invalid or a HAL input or output function is missing. */
bool rig_device_init(rig_device *device, const rig_device_config *config, const rig_hal *hal);

/* Take received bytes; every command they complete is handled and answered now. */
void rig_device_receive(rig_device *device, const uint8_t *data, size_t length);

/* The periodic work; call at least once per millisecond (more often is fine). Takes at
 * most one telemetry sample per call, read now and stamped with the reading's time; a
 * late poll skips the grid points it missed (PROTOCOL.md 5.7). Returns the device time
 * (now_us's clock) at which it next wants to run: the next telemetry grid point, the
 * watchdog's or the drive release's deadline, the balance loop's next tick, at most
 * RIG_INPUT_PERIOD_US from now. A
 * board wakes its main loop then, so that readings fall on the grid. */
uint64_t rig_device_poll(rig_device *device);

/* -- observers (for tests, a simulator harness and a board's diagnostics) ------------ */

/* sizeof(rig_device), for a harness that allocates one without this header's layout. */
size_t rig_device_size(void);
uint16_t rig_device_faults(const rig_device *device);
/* The status bits a Telemetry sample would carry now. */
uint16_t rig_device_status(const rig_device *device);
/* The velocity the drive is told to follow now (0 while faulted or clamped). */
int32_t rig_device_commanded_velocity_um_s(const rig_device *device);
uint16_t rig_device_telemetry_rate_hz(const rig_device *device);
/* The raw encoder count that reads 0 (the ZeroEncoder offset). */
int32_t rig_device_encoder_zero(const rig_device *device);
const rig_counters *rig_device_counters(const rig_device *device);
/* The drive-enable output as last written (Status.DRIVE_ENABLED). */
bool rig_device_drive_enabled(const rig_device *device);
/* Whether the last rig_device_poll ran a balance-loop tick (a board times those polls:
 * Diagnostics' worst_tick_us/cycles). */
bool rig_device_ticked(const rig_device *device);
/* The balance loop's phase now (RIG_PHASE_*). */
uint8_t rig_device_loop_phase(const rig_device *device);
/* Diagnostics as the device would answer GetDiagnostics now (acked_seq 0). */
void rig_device_diagnostics(const rig_device *device, rig_diagnostics *out);

/* True if the two states are the same (for the fuzz test's "no change" check). */
bool rig_device_state_equal(const rig_device_state *a, const rig_device_state *b);

#endif
