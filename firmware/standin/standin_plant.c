/* STAND-IN PLANT for the emulated boards (see standin_plant.h): not part of a real port. */
#include "standin_plant.h"

standin_plant standin;

#define STEP_US 1000u

void standin_advance(uint64_t now_us)
{
    while (standin.time_us + STEP_US <= now_us) {
        standin.time_us += STEP_US;
        if (standin.quick_stop || standin.clamped || !standin.enabled) {
            standin.velocity_nm_s = 0;
            continue;
        }
        int64_t target = (int64_t)standin.command_um_s * 1000;
        standin.velocity_nm_s += (target - standin.velocity_nm_s) * STANDIN_DRIVE_PER_S * (int64_t)STEP_US / 1000000;
        standin.position_nm += standin.velocity_nm_s * (int64_t)STEP_US / 1000000;
        int64_t end = (int64_t)STANDIN_RAIL_END_UM * 1000;
        if (standin.position_nm > end || standin.position_nm < -end) {
            standin.position_nm = standin.position_nm > 0 ? end : -end; /* the end stop */
            standin.velocity_nm_s = 0;
        }
    }
}

bool standin_panel(int byte)
{
    switch (byte) {
    case 'E': standin.estop = true; return true;
    case 'e': standin.estop = false; return true;
    case 'X': standin.encoder_error = true; return true;
    case 'x': standin.encoder_error = false; return true;
    case 'D': standin.drive_fault = true; return true;
    case 'd': standin.drive_fault = false; return true;
    default: return false;
    }
}
