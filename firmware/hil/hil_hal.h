/*
 * HARDWARE IN THE LOOP, for emulated boards only (a HIL=1 build): the plant is outside the
 * board, on its second UART (the stand-in's test panel line), and the board's clock is
 * the plant's. Not part of a port.
 *
 * The plant (rig/sim/hil.py: the simulator's board, rig/plant.py's one model) sends one
 * frame per physics step with the step's time and sensors; the board takes the frame's
 * time as its clock, polls the device once (a tick when the time is on the loop's grid:
 * the tick's source is the plant's steps), and answers with the drive's outputs; the plant
 * then integrates the next step with them. So the run is in lock step with the device's
 * ticks and independent of the emulator's speed. Frames are COBS with the protocol's
 * CRC-32 (rig_frame.h); payloads, little-endian:
 *
 *     plant -> board  'P' (0x50), u64 time_us, i32 encoder counts, i32 cart um,
 *                     i32 cart um/s, u8 flags (1 encoder error, 2 e-stop, 4 / 8 end
 *                     switch min / max, 32 drive not ready)                      22 bytes
 *     board -> plant  'D' (0x44), u64 time_us, i32 drive um/s, u8 outputs (1 quick
 *                     stop, 2 clamp, 4 drive enable)                             14 bytes
 *
 * The board's own output pins are written first, as with the stand-in.
 */
#ifndef HIL_HAL_H
#define HIL_HAL_H

#include <stdbool.h>
#include <stdint.h>

#include "rig_device.h"

#define HIL_STEP_FRAME 0x50u
#define HIL_DRIVE_FRAME 0x44u

/* `out`: the HIL rig's HAL over `board` (kept by reference). */
void hil_hal(rig_hal *out, const rig_hal *board);
/* The configuration marked as a stand-in (the plant is a model, never a cart). */
void hil_config(rig_device_config *config);
/* Feed one byte from the plant's UART; true when it completed a step frame (the clock and
 * the sensors are the frame's now). */
bool hil_feed(uint8_t byte);
/* The plant's time of the last step frame, us. */
uint64_t hil_now_us(void);
/* The drive frame answering the last step, encoded; its length. */
size_t hil_drive_frame(uint8_t *out, size_t size);
/* Step frames taken and frames dropped (bad CRC, COBS or length). */
uint32_t hil_steps(void);
uint32_t hil_bad_frames(void);

#endif
