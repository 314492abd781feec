/*
 * STAND-IN PLANT, for emulated boards only (QEMU's lm3s6965evb and netduinoplus2 have no
 * motor, no cart and no encoder): not part of a port. An image built with it reports
 * Status.STAND_IN and Feature.STAND_IN, so a host never takes it for a cart (nor for the
 * simulated rig: it refuses SimHold, SimRelease and SimFault like any real firmware).
 *
 * The cart follows the commanded velocity through eq. (1)'s first-order lag
 * (x'' = a (u - x'), a = 20 1/s), integrated in 1 ms steps in integer nanometres; the
 * quick stop, the clamp and a disabled drive keep it still; the rail ends at +-0.45 m
 * with end-of-travel switches from +-0.41 m. The encoder reads a fixed angle
 * (STANDIN_ENCODER_COUNTS). The e-stop button, the encoder's error line and the drive's
 * ready line come from a test panel (the board's second UART): 'E'/'e' press/release the
 * e-stop, 'X'/'x' raise/clear the encoder error, 'D'/'d' make the drive report a
 * fault / ready again. standin_hal.h puts it behind a board's HAL.
 */
#ifndef STANDIN_PLANT_H
#define STANDIN_PLANT_H

#include <stdbool.h>
#include <stdint.h>

#define STANDIN_ENCODER_COUNTS 1234
#define STANDIN_DRIVE_PER_S 20
#define STANDIN_RAIL_END_UM 450000
#define STANDIN_SWITCH_UM 410000

typedef struct {
    int64_t position_nm;
    int64_t velocity_nm_s;
    int32_t command_um_s;
    bool quick_stop;
    bool clamped;
    bool enabled;
    bool estop;
    bool encoder_error;
    bool drive_fault;
    uint64_t time_us; /* integrated up to here */
} standin_plant;

extern standin_plant standin;

/* Integrate up to `now_us` in 1 ms steps. */
void standin_advance(uint64_t now_us);

/* A byte from the test panel; returns true if it was one of the panel's commands. */
bool standin_panel(int byte);

#endif
