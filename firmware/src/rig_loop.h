/*
 * The balance loop on the device (PROTOCOL.md 5.10): the controller's arithmetic, its
 * loads and its laws, in integer fixed point. rig_device.c runs it at every tick and
 * speaks the protocol around it; this module only computes, on its own struct.
 *
 * Arithmetic (firmware/docs/loop.md has it in full): the state is int32 in binary fixed
 * point, x in 2^-30 m, x' and every velocity command in 2^-27 m/s, alpha in 2^-29 rad,
 * alpha' in 2^-25 rad/s, cart accelerations in 2^-24 m/s^2, energies per unit inertia in
 * 2^-16 rad^2/s^2, dimensionless values in 2^-30. A coefficient loaded as an f32 is kept
 * exactly as its 24-bit significand m and its exponent; its product with a state is exact
 * in 64 bits (m times an int32), shifted to the target's format with 8 guard bits, the
 * terms of a sum added in 64 bits, the sum rounded once (half up) to the target. So the
 * same inputs give the same bits on every board (a Cortex-M3 without an FPU, a Cortex-M4F,
 * the host) and in the Python device (rig/sim/loop.py), which does the same integer steps.
 * No floating point, no division in a tick but one by the encoder's counts per turn (the
 * hardware divide) and, after a missed tick, one by the ticks it spans.
 *
 * How it fails: a load outside its range is refused (the caller answers Nack(OUT_OF_RANGE));
 * an estimate that leaves its format is an ESTIMATOR stop; nothing else fails. Not
 * reentrant: one context, as the rest of the core.
 */
#ifndef RIG_LOOP_H
#define RIG_LOOP_H

#include <stdbool.h>
#include <stdint.h>

#include "rig_protocol.h"

/* The fixed-point formats: fractional bits of each quantity. */
#define RIG_Q_X 30   /* m */
#define RIG_Q_V 27   /* m/s: x', u */
#define RIG_Q_A 29   /* rad */
#define RIG_Q_W 25   /* rad/s */
#define RIG_Q_ACC 24 /* m/s^2 */
#define RIG_Q_E 16   /* rad^2/s^2 */
#define RIG_Q_ONE 30 /* dimensionless */
#define RIG_GUARD 8  /* guard bits of a sum of products */

#define RIG_LOOP_MAX_MISSED 16u /* ticks missed in a row that stop the loop (OVERRUN) */

/* A coefficient m 2^-shift scaled to one source and target format (RIG_GUARD included). */
typedef struct {
    int32_t m;
    uint8_t shift;
} rig_term;

/* Which loads the loop has. */
enum {
    RIG_LOADED_GAIN = 0x01,
    RIG_LOADED_ROWS = 0x1E, /* one bit per estimator row, 0x02 << row */
    RIG_LOADED_LIMITS = 0x20,
    RIG_LOADED_SWING_UP = 0x40,
    RIG_LOADED_LET_DOWN = 0x80
};

/* The swing-up law and the catch window (LoadSwingUp), in the loop's formats. */
typedef struct {
    rig_term stiffness;     /* (1 + cos alpha) Q30 -> energy Q16 */
    rig_term inverse_drive; /* x'' Q24 -> u Q27 */
    rig_term energy_gain;   /* energy Q16 -> dimensionless Q30 */
    rig_term position_gain; /* x Q30 -> x'' Q24 */
    rig_term velocity_gain; /* x' Q27 -> x'' Q24 */
    int32_t upright_energy_q; /* 2 k, Q16 */
    int32_t acceleration_q;   /* Q24 */
    int32_t target_energy_q, kick_energy_q, energy_limit_q, catch_energy_band_q; /* Q16 */
    int32_t velocity_limit_q; /* Q27 */
    int32_t rest_rate_q, catch_rate_q; /* Q25 */
    int32_t catch_angle_q;    /* Q29 */
    uint16_t timeout_ms;
    uint8_t max_attempts;
} rig_swing_law;

/* The let-down law (LoadLetDown). */
typedef struct {
    rig_term damping;  /* alpha' cos theta Q25 -> x'' Q24 */
    rig_term position; /* x Q30 -> x'' Q24 */
    rig_term velocity; /* x' Q27 -> x'' Q24 */
    int32_t hanging_energy_q; /* Q16 */
    int32_t still_velocity_q; /* Q27 */
    uint16_t timeout_ms, settle_ms;
} rig_let_down_law;

typedef struct {
    /* what the device allows (its configuration) */
    uint32_t counts_per_turn;
    int32_t travel_min_um, travel_max_um, max_velocity_um_s;
    uint16_t max_link_grace_ms;
    int64_t angle_per_halfcount; /* pi 2^61 / counts_per_turn: alpha in Q29 from half-counts, >> 32 */

    /* loads */
    uint8_t loaded;      /* RIG_LOADED_* */
    uint16_t rate_hz;
    uint32_t period_us;
    rig_term gain[RIG_GAINS];
    rig_term transition[RIG_ESTIMATOR_ROWS][4];
    rig_term input_gain[RIG_ESTIMATOR_ROWS];
    rig_term correction[RIG_ESTIMATOR_ROWS][3];
    int32_t setpoint_q;  /* x_ref, Q30 */
    int32_t low_um, high_um; /* the travel less the margin */
    int32_t angle_limit_q, velocity_clip_q, innovation_limit_q;
    uint16_t link_grace_ms;
    int8_t encoder_sign;
    rig_term tracking_gain; /* beta, same format in and out */
    rig_swing_law swing;    /* LoadSwingUp */
    rig_let_down_law down;  /* LoadLetDown */

    /* the run */
    uint8_t phase;        /* RIG_PHASE_* */
    uint8_t flags;        /* RIG_LOOP_FLAG_* */
    uint8_t mode;         /* RIG_ARM_* of the running loop */
    uint8_t attempt;
    uint8_t stop_reason;  /* RIG_STOP_*, why it last stopped */
    bool starting;        /* the next balancing tick starts the estimate from the tracking one */
    uint32_t tick;        /* ticks since Arm */
    uint16_t overruns;    /* ticks missed since Arm */
    uint32_t missed_in_a_row;
    uint32_t phase_ticks; /* ticks since the phase began */
    uint32_t settled_ticks; /* let-down: ticks in a row at rest */
    uint32_t swing_timeout_ticks, let_down_timeout_ticks, settle_ticks;
    int32_t estimate[4];  /* [x, x', alpha, alpha'] the estimator's, Q30 Q27 Q29 Q25 */
    int32_t tracking[4];  /* the tracking estimate, same formats */
    int32_t last_x, last_alpha;
    uint32_t tracked;     /* tracking ticks since a load or ZeroEncoder (saturates) */
    int32_t u1;           /* the command to apply at the next tick, Q27 */
    int32_t u2;           /* the command applied at the last tick */
    int32_t applied_um_s; /* u2 in um/s: what the drive follows now */
    int64_t energy_q;     /* the last tick's energy, Q16 */
} rig_loop;

/* -- fixed point ------------------------------------------------------------------- */

/* floor(v / 2^n) for 0 <= n <= 63, defined for negative v (C's >> is not). */
int64_t rig_asr(int64_t v, unsigned n);
/* The coefficient of f32 `bits` for a product from format `source` into `target`;
 * false if it is not finite or too large for the target (its shift would be negative). */
bool rig_term_of(uint32_t bits, int source, int target, rig_term *out);
/* m v shifted to the target with the guard bits (a term of a sum). */
int64_t rig_term_apply(const rig_term *t, int64_t v);
/* A sum of terms rounded to its target (half up). */
int64_t rig_round_guard(int64_t sum);
/* cos alpha in Q30, alpha in Q29 within [-pi, pi]. */
int64_t rig_cos_q30(int64_t alpha_q29);
/* alpha (Q29, wrapped to [-pi, pi)) of an encoder reading. */
int32_t rig_loop_alpha(const rig_loop *loop, int32_t counts);

/* -- loads (each returns 0 or a RIG_NACK_* reason) ----------------------------------- */

/* The device's limits; false if the loop cannot run with them (travel beyond +-2 m, no
 * counts per turn). */
bool rig_loop_init(rig_loop *loop, uint32_t counts_per_turn, int32_t travel_min_um, int32_t travel_max_um,
                   int32_t max_velocity_um_s, uint16_t max_link_grace_ms);
uint8_t rig_loop_load_gain(rig_loop *loop, const uint32_t gain_bits[RIG_GAINS]);
uint8_t rig_loop_load_estimator(rig_loop *loop, uint8_t row, const uint32_t transition_bits[4],
                                uint32_t input_gain_bits, const uint32_t correction_bits[3]);
uint8_t rig_loop_load_limits(rig_loop *loop, const rig_load_limits *limits);
uint8_t rig_loop_load_swing_up(rig_loop *loop, const rig_load_swing_up *load);
uint8_t rig_loop_load_let_down(rig_loop *loop, const rig_load_let_down *load);

/* -- the run ------------------------------------------------------------------------- */

/* The measurements of one tick, in the loop's formats. */
typedef struct {
    int32_t x_um;
    int32_t x;       /* Q30 */
    int32_t v;       /* Q27, 0 when not measured */
    bool has_v;
    int32_t alpha;   /* Q29 */
} rig_loop_input;

void rig_loop_measure(const rig_loop *loop, int32_t counts, int32_t x_um, int32_t v_um_s, rig_loop_input *out);
/* The tracking estimate's update (every tick while loaded); `spans` ticks since the last. */
void rig_loop_track(rig_loop *loop, const rig_loop_input *in, uint32_t spans);
/* Start the loop in `mode` with the commanded velocity `u_um_s` held. */
void rig_loop_start(rig_loop *loop, uint8_t mode, int32_t u_um_s);
/* One running tick after tracking: the phase's law, its ends and supervision but the
 * device's (faults, travel, overruns: rig_device.c). Returns RIG_STOP_NONE and leaves the
 * next command in u1, or the stop reason. Sets *phase_changed on a catch, a fall that
 * swings up again, the end of a let-down. */
uint8_t rig_loop_step(rig_loop *loop, const rig_loop_input *in, uint32_t spans, bool at_min, bool at_max,
                      bool *phase_changed);
/* Begin letting down (Disarm LET_DOWN, or the link lost). */
void rig_loop_let_down(rig_loop *loop);
/* Stop: phase IDLE, the reason kept, velocity zero. */
void rig_loop_stop(rig_loop *loop, uint8_t reason);
/* Velocity in um/s of a Q27 command (rounded half up). */
int32_t rig_loop_um_s(int32_t v_q27);
/* The LoopReport of the present state (time and seq filled by the caller). */
void rig_loop_fill_report(const rig_loop *loop, rig_loop_report *out);
/* Ticks of `ms` milliseconds at the loaded rate. */
uint32_t rig_loop_ticks(const rig_loop *loop, uint16_t ms);

#endif
