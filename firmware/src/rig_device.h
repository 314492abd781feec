/*
 * The rig's device side: the state machine of PROTOCOL.md section 5 behind a HAL.
 *
 * A device is fed bytes and time: rig_device_receive takes received bytes (from the
 * main loop; an interrupt only queues them, see rig_ring.h) and answers complete
 * commands at once; rig_device_poll runs the periodic work (watchdog, e-stop and
 * encoder-error inputs, travel limits, telemetry on the device clock) and must be
 * called at least once per millisecond. Both from the same context: the device is not
 * reentrant. Everything it does to the world goes through the rig_hal (rig_hal.h).
 *
 * Build options: RIG_FW_SIM=1 builds the simulator's device (status SIMULATED, the
 * simulator commands 0x70-0x72 carried out through rig_hal.sim_command); the default,
 * RIG_FW_SIM=0, is real firmware, which answers them Nack(UNSUPPORTED).
 *
 * Failure modes: rig_device_init refuses a configuration the protocol cannot announce
 * or the device cannot honour (returns false; the device must not be used). Nothing
 * else fails: bad input is counted and answered as the spec says.
 */
#ifndef RIG_DEVICE_H
#define RIG_DEVICE_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "rig_frame.h"
#include "rig_hal.h"
#include "rig_protocol.h"

#ifndef RIG_FW_SIM
#define RIG_FW_SIM 0
#endif

/* A poll later than this after a telemetry sample was due skips the samples missed
 * (the host sees a gap in device time) instead of sending them late one by one. */
#ifndef RIG_TELEMETRY_MAX_LAG_US
#define RIG_TELEMETRY_MAX_LAG_US 100000u
#endif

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
    /* what the HAL was last told, so outputs are written only when they change */
    int32_t out_velocity_um_s;
    bool out_quick_stop;
    bool out_clamp;
} rig_device_state;

typedef struct {
    rig_hal hal;
    rig_device_config config;
    rig_receiver rx;
    rig_device_state state;
} rig_device;

/* Power-up (PROTOCOL.md 5.9): check `config`, copy it and `hal`, reset everything, and
 * tell the HAL: drive velocity 0, no quick stop, clamp released. Returns false (and
 * leaves the device unusable) if the configuration is invalid or a HAL input or
 * output function is missing. */
bool rig_device_init(rig_device *device, const rig_device_config *config, const rig_hal *hal);

/* Take received bytes; every command they complete is handled and answered now. */
void rig_device_receive(rig_device *device, const uint8_t *data, size_t length);

/* The periodic work; call at least once per millisecond (more often is fine). Takes at
 * most one telemetry sample per call; returns true if another one is already due (a
 * late poll: call again before sleeping, so the stream catches up). */
bool rig_device_poll(rig_device *device);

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

/* True if the two states are the same (for the fuzz test's "no change" check). */
bool rig_device_state_equal(const rig_device_state *a, const rig_device_state *b);

#endif
