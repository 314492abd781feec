/*
 * The hardware abstraction layer: what a board gives the rig firmware. The only code a
 * lab writes for its board is one `rig_hal` (these functions) and a main loop that feeds
 * received bytes and calls rig_device_poll (rig_device.h); firmware/README.md shows the
 * worked example, firmware/board/lm3s6965evb/.
 *
 * Every function gets `ctx`, the board's own pointer. The device calls them from
 * rig_device_receive and rig_device_poll only, never from an interrupt of its own; none
 * of them may call back into the device. Units are the wire's: micrometres, micrometres
 * per second, microseconds, encoder counts.
 */
#ifndef RIG_HAL_H
#define RIG_HAL_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "rig_protocol.h"

typedef struct rig_hal {
    void *ctx;

    /* -- inputs ------------------------------------------------------------------- */

    /* Microseconds since power-up: monotonic, never wrapping (64 bits). */
    uint64_t (*now_us)(void *ctx);

    /* The pendulum encoder's count as the hardware reads it (the device applies the
     * ZeroEncoder offset itself). Counts on through full turns; int32 arithmetic wraps. */
    int32_t (*encoder_counts)(void *ctx);

    /* True while the encoder signals an error (a missing index, a line fault, a
     * magnetic encoder's status bit): latches Fault.ENCODER and blocks ClearFaults. */
    bool (*encoder_error)(void *ctx);

    /* The cart position, positive towards +x, in the same frame as the travel limits. */
    int32_t (*cart_position_um)(void *ctx);

    /* The drive's measured cart velocity, or RIG_VELOCITY_NONE if it does not measure it. */
    int32_t (*cart_velocity_um_s)(void *ctx);

    /* True while the e-stop button is pressed (false on boards without one). */
    bool (*estop_pressed)(void *ctx);

    /* True while the end-of-travel switch on the -x / +x side is active (false on boards
     * without them): the cart counts as at that travel limit. */
    bool (*end_switch_min)(void *ctx);
    bool (*end_switch_max)(void *ctx);

    /* -- outputs ------------------------------------------------------------------ */

    /* The velocity the drive is to follow with its own dynamics. Called when it changes. */
    void (*set_drive_velocity)(void *ctx, int32_t velocity_um_s);

    /* While `stop` is true the drive brings the cart to rest as fast as it can (its
     * quick stop, or a brake) and keeps it there, whatever velocity was set; the device
     * sets it while a fault is latched (PROTOCOL.md 5.8). Called when it changes. */
    void (*set_quick_stop)(void *ctx, bool stop);

    /* Engage (true) or release (false) the cart clamp or brake. Called when it changes. */
    void (*set_clamp)(void *ctx, bool clamped);

    /* Send one whole frame (delimiter included, at most RIG_MAX_FRAME bytes). Queue it
     * or send it; if there is no room, drop it whole, never part of it (the frame has
     * used its sequence number: the host counts it as a gap). Must not block for long:
     * the device calls it from the main loop. */
    void (*uart_write)(void *ctx, const uint8_t *frame, size_t length);

    /* -- simulator build only (RIG_FW_SIM=1; leave NULL on a board) --------------- */

    /* Carry out SimHold, SimRelease or SimFault: decoded, checked (no negative
     * durations) and acked. Clamp(false) is handed over too, once carried out and before
     * its Ack, whether or not the clamp was engaged: it ends a SimHold (PROTOCOL.md 4). */
    void (*sim_command)(void *ctx, const rig_message *command);

    /* Status bits only the simulator knows (RIG_STATUS_HELD). */
    uint16_t (*sim_status)(void *ctx);
} rig_hal;

#endif
