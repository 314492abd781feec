/* STAND-IN PLANT for the emulated board (see standin_plant.h): not part of a real port. */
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

void standin_panel(int byte)
{
    switch (byte) {
    case 'E': standin.estop = true; break;
    case 'e': standin.estop = false; break;
    case 'X': standin.encoder_error = true; break;
    case 'x': standin.encoder_error = false; break;
    default: break;
    }
}
