/*
 * A board for host tests: the HAL backed by plain variables the test sets (clock,
 * encoder, cart, buttons, switches, the drive's ready line, outputs that fail, a
 * reading taken late), recording what the device does (drive outputs in the order they
 * were written, transmitted frames, simulator commands). Optionally a kinematic cart: each
 * fake_board_advance integrates position from velocity, and the velocity follows the
 * drive through eq. (1)'s first-order lag, at rest while quick-stopped or clamped.
 * Host only (uses libc).
 */
#ifndef FAKE_BOARD_H
#define FAKE_BOARD_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "rig_device.h"

#define FAKE_TX_CAPACITY (1u << 20)

typedef struct {
    /* inputs, set by the test */
    uint64_t now_us;
    int32_t encoder_counts;
    bool encoder_error;
    bool estop;
    bool switch_min;
    bool switch_max;
    int32_t position_um;
    int32_t velocity_um_s;
    bool drive_not_ready;     /* the drive's ready input says not ready */
    uint64_t reading_delay_us; /* read_sensors reports its reading this much after now */
    rig_board_diagnostics diagnostics; /* what board_diagnostics reports (reset cause, counters) */
    /* outputs that report failure (and do not act) while set */
    bool fail_velocity, fail_quick_stop, fail_clamp, fail_enable;
    /* outputs, as the device last set them */
    int32_t drive_velocity_um_s;
    bool quick_stop;
    bool clamp;
    bool enable;
    unsigned output_calls;
    char output_log[64];      /* the last writes, oldest first: V velocity, Q/q quick stop
                                 on/off, C/c clamp, E/e enable (a lower-case X: failed) */
    unsigned output_log_length;
    unsigned sensor_reads;
    /* transmitted bytes since the last fake_board_take */
    uint8_t *tx;
    size_t tx_length;
    bool tx_drops;          /* when true, uart_write drops every frame */
    unsigned frames_written;
    bool clamp_at_last_write;      /* the outputs when the last frame was written */
    bool quick_stop_at_last_write;
    /* simulator hooks */
    unsigned sim_commands;
    rig_message last_sim_command;
    uint16_t sim_status_bits;
    /* the kinematic cart */
    bool plant;
    int64_t plant_velocity_nm_s;
    int64_t plant_position_nm;
} fake_board;

/* A board at time 0 with everything off, and its HAL. */
void fake_board_init(fake_board *board, rig_hal *hal);
void fake_board_free(fake_board *board);

/* Move the clock to `t_us` in steps of `step_us`, polling the device after each step
 * (and integrating the cart if board->plant). */
void fake_board_advance(fake_board *board, rig_device *device, uint64_t t_us, uint64_t step_us);

/* Decode the frames transmitted since the last call into `out` (at most `max`);
 * returns their number and forgets them. Aborts on a frame that does not decode. */
size_t fake_board_take(fake_board *board, rig_message *out, size_t max);

/* The configuration of vectors.json's device section: travel -0.4..0.4 m, 1.5 m/s,
 * rates 100, 200, 500, 1000 Hz, watchdog 100 ms, 16384 counts per turn. */
rig_device_config fake_board_vector_config(void);

#endif
