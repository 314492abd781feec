/*
 * The hardware abstraction layer: what a board gives the rig firmware. The only code a
 * lab writes for its board is one `rig_hal` (these functions), one rig_device_config
 * and a main loop that feeds received bytes, calls rig_device_poll and feeds the MCU
 * watchdog (rig_device.h); firmware/docs/ has one page per peripheral kind, with the
 * STM32F4 port (firmware/board/stm32f4/) as the worked example.
 *
 * Every function gets `ctx`, the board's own pointer. The device calls them from
 * rig_device_receive and rig_device_poll only, never from an interrupt of its own; none
 * of them may call back into the device. Units are the wire's: micrometres, micrometres
 * per second, microseconds, encoder counts.
 *
 * Outputs return whether the hardware took the write (true) or reported that it failed
 * (false: a bus that did not answer, a DAC still busy, a queue that was full). The
 * device's policy for a failed drive, quick-stop, enable or clamp write is PROTOCOL.md
 * 5.8: count it, latch DRIVE_FAULT (quick stop on, enable off at once), write again at
 * every poll until it succeeds; ClearFaults keeps DRIVE_FAULT until then. A board whose
 * outputs cannot fail (GPIO, a timer register) returns true.
 */
#ifndef RIG_HAL_H
#define RIG_HAL_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "rig_protocol.h"

/* One reading of the sensors, and when it was taken. */
typedef struct {
    uint64_t time_us;           /* the board's clock (now_us) at the moment of the reading */
    int32_t encoder_counts;     /* the pendulum encoder's count as the hardware reads it */
    int32_t cart_position_um;   /* positive towards +x, in the frame of the travel limits */
    int32_t cart_velocity_um_s; /* the drive's measured velocity, or RIG_VELOCITY_NONE */
} rig_sensors;

/* The board's part of Diagnostics (PROTOCOL.md section 4): why it started and the
 * counters only the board sees. */
typedef struct {
    uint8_t reset_cause;        /* RIG_RESET_* */
    uint8_t reset_exception;    /* the exception number of the fault handler that reset it, else 0 */
    uint32_t watchdog_resets;   /* MCU watchdog and fault-handler resets since power-on */
    uint32_t uart_errors;       /* bytes received with a framing, parity, noise or break error */
    uint32_t rx_overruns;       /* received bytes lost for want of room (the queue, or the UART overran) */
    uint32_t worst_loop_us;     /* the longest main-loop pass, 0 if not measured */
    uint32_t worst_loop_cycles; /* the same in the board's clock cycles, 0 if not measured */
    uint32_t worst_tick_us;     /* the longest pass that ran a balance-loop tick (rig_device_ticked), 0: not measured */
    uint32_t worst_tick_cycles; /* the same in cycles */
} rig_board_diagnostics;

typedef struct rig_hal {
    void *ctx;

    /* -- inputs ------------------------------------------------------------------- */

    /* Microseconds since power-up: monotonic, never wrapping (64 bits). */
    uint64_t (*now_us)(void *ctx);

    /* Read the encoder, the cart position and velocity now, and say when (time_us). A
     * board whose hardware latches its sensors at a known instant (a timer-triggered
     * capture) reports that instant; the others read now_us next to the counters.
     * Telemetry carries time_us (PROTOCOL.md 5.7). The encoder counts on through full
     * turns (int32 arithmetic wraps); the device applies the ZeroEncoder offset. */
    void (*read_sensors)(void *ctx, rig_sensors *out);

    /* True while the encoder signals an error (a missing index, a line fault, a
     * magnetic encoder's status bit): latches Fault.ENCODER and blocks ClearFaults. */
    bool (*encoder_error)(void *ctx);

    /* True while the e-stop button is pressed (false on boards without one). */
    bool (*estop_pressed)(void *ctx);

    /* True while the end-of-travel switch on the -x / +x side is active (false on boards
     * without them): the cart counts as at that travel limit. */
    bool (*end_switch_min)(void *ctx);
    bool (*end_switch_max)(void *ctx);

    /* True while the drive reports ready (no fault of its own: over-current, over-
     * temperature, lost supply); false latches DRIVE_FAULT. A board without a ready
     * input returns true. Not "enabled and ready": the answer must not depend on the
     * enable output. */
    bool (*drive_ready)(void *ctx);

    /* -- outputs (see the top of this file: true = done) ------------------------------ */

    /* The velocity the drive is to follow with its own dynamics. Called when it changes
     * (and every output_refresh_ms if the configuration asks for it). */
    bool (*set_drive_velocity)(void *ctx, int32_t velocity_um_s);

    /* While `stop` is true the drive brings the cart to rest as fast as it can (its
     * quick stop, or a brake) and keeps it there, whatever velocity was set; the device
     * sets it while a fault is latched and while the drive is being released (PROTOCOL.md
     * 5.8). Called when it changes. */
    bool (*set_quick_stop)(void *ctx, bool stop);

    /* Engage (true) or release (false) the cart clamp or brake. Called when it changes. */
    bool (*set_clamp)(void *ctx, bool clamped);

    /* The drive's enable line: on only while the drive is engaged (a session runs, no
     * fault is latched) and for the stop-hold time after (PROTOCOL.md 5.8). Off at
     * power-up; the hardware must keep it off while the MCU is in reset (section 8). */
    bool (*set_drive_enable)(void *ctx, bool enabled);

    /* Send one whole frame (delimiter included, at most RIG_MAX_FRAME bytes). Queue it
     * or send it; if there is no room, drop it whole, never part of it, and return false
     * (the frame has used its sequence number: the host counts it as a gap; the device
     * counts it in Diagnostics' tx_frames_dropped). Must not block for long. */
    bool (*uart_write)(void *ctx, const uint8_t *frame, size_t length);

    /* The board's part of Diagnostics (may be NULL: reset cause UNKNOWN, counters 0).
     * rig_device_init asks it for the reset cause, to latch DEVICE_RESET. */
    void (*board_diagnostics)(void *ctx, rig_board_diagnostics *out);

    /* -- simulator build only (RIG_FW_SIM=1; leave NULL on a board) --------------- */

    /* Carry out SimHold, SimRelease or SimFault: decoded, checked (no negative
     * durations) and acked. Clamp(false) is handed over too, once carried out and before
     * its Ack, whether or not the clamp was engaged: it ends a SimHold (PROTOCOL.md 4). */
    void (*sim_command)(void *ctx, const rig_message *command);

    /* Status bits only the simulator knows (RIG_STATUS_HELD). */
    uint16_t (*sim_status)(void *ctx);
} rig_hal;

#endif
