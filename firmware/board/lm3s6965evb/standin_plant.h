/*
 * STAND-IN PLANT, for the emulated board only: QEMU's lm3s6965evb has no motor, no cart
 * and no encoder, so this module stands in for them. A lab porting the firmware to its
 * rig deletes it and reads its drive and encoder in board.c instead.
 *
 * The cart follows the commanded velocity through eq. (1)'s first-order lag
 * (x'' = a (u - x'), a = 20 1/s), integrated in 1 ms steps in integer nanometres; the
 * quick stop and the clamp stop it at once and keep it still; the rail ends at
 * +-0.45 m with end-of-travel switches from +-0.41 m. The encoder reads a fixed
 * angle (STANDIN_ENCODER_COUNTS). The e-stop button and the encoder's error line are
 * driven from the test panel, UART1: the bytes 'E'/'e' press/release the e-stop, 'X'/'x'
 * raise/clear the encoder error.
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
    uint64_t time_us; /* integrated up to here */
} standin_plant;

extern standin_plant standin;

/* Integrate up to `now_us` in 1 ms steps. */
void standin_advance(uint64_t now_us);

/* A byte from the test panel. */
void standin_panel(int byte);

#endif
