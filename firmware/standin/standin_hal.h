/*
 * STAND-IN: a board's HAL with the stand-in plant (standin_plant.h) as its sensors and
 * drive, for the emulated images. The clock, the UART and the board's diagnostics stay
 * the board's; every output goes first to the board's own line (its drive-enable,
 * quick-stop and clamp pins are written as on a cart, so the safe state is exercised
 * even in an emulator) and then to the stand-in; the sensors, buttons, switches and the
 * drive's ready line are the stand-in's.
 */
#ifndef STANDIN_HAL_H
#define STANDIN_HAL_H

#include "rig_device.h"

/* `out`: the emulated rig's HAL over `board` (kept by reference: it must outlive `out`).
 * `config`: the board's configuration, marked as a stand-in (Feature.STAND_IN, and
 * the stand-in's inputs and measured velocity). */
void standin_hal(rig_hal *out, const rig_hal *board);
void standin_config(rig_device_config *config);

#endif
