/* The device's balance loop in integer fixed point (see rig_loop.h, firmware/docs/loop.md). */
#include "rig_loop.h"

#include <string.h>

#define PI_Q29 1686629713LL           /* round(pi 2^29) */
#define HALF_PI_Q29 843314857LL       /* round(pi 2^28) */
#define TWO_PI_Q29 3373259426LL       /* round(pi 2^30) */
#define PI_2_61 7244019458077122842ULL /* round(pi 2^61) */
#define ONE_Q30 (1LL << 30)
#define MICRO 1000000LL
#define MAX_URAD 3141593              /* round(pi 1e6) */
#define TRAVEL_LIMIT_UM 2000000       /* the travel must lie inside +-2 m (Q30 holds [-2, 2) m) */
#define INT32_HIGH 2147483647LL
#define INT32_LOW (-2147483647LL - 1LL)

/* micro-units to the loop's formats: v 2^q / 1e6 as v C >> 20, C = round(2^(q+20) / 1e6) */
#define UM_TO_Q30 1125899907LL
#define UM_S_TO_Q27 140737488LL
#define URAD_TO_Q29 562949953LL
#define URAD_S_TO_Q25 35184372LL

/* cos x = sum (-1)^n x^2n / (2n)!, n = 0..6, in Q30 (Horner in x^2) */
static const int64_t COS_Q30[7] = {1073741824LL, -536870912LL, 44739243LL, -1491308LL, 26631LL, -296LL, 2LL};

/* the formats of the state [x, x', alpha, alpha'] and of the measurements [x, x', alpha] */
static const int STATE_Q[4] = {RIG_Q_X, RIG_Q_V, RIG_Q_A, RIG_Q_W};
static const int GAIN_Q[RIG_GAINS] = {RIG_Q_X, RIG_Q_V, RIG_Q_A, RIG_Q_W, RIG_Q_V};

/* -- fixed point ------------------------------------------------------------------- */

int64_t rig_asr(int64_t v, unsigned n)
{
    return v >= 0 ? v >> n : ~((~v) >> n);
}

static int64_t round_shift(int64_t v, unsigned n)
{
    return rig_asr(v + (1LL << (n - 1u)), n);
}

static int32_t saturate(int64_t v)
{
    return v > INT32_HIGH ? (int32_t)INT32_HIGH : v < INT32_LOW ? (int32_t)INT32_LOW : (int32_t)v;
}

static bool fits(int64_t v)
{
    return v >= INT32_LOW && v <= INT32_HIGH;
}

static int64_t clip(int64_t v, int64_t limit)
{
    return v > limit ? limit : v < -limit ? -limit : v;
}

static int64_t magnitude(int64_t v)
{
    return v < 0 ? -v : v;
}

bool rig_term_of(uint32_t bits, int source, int target, rig_term *out)
{
    uint32_t exponent = (bits >> 23) & 0xFFu;
    if (exponent == 0xFFu) {
        return false;
    }
    int32_t m = (int32_t)(bits & 0x7FFFFFu);
    if (exponent != 0u) {
        m |= 0x800000;
    }
    if ((bits & 0x80000000u) != 0u) {
        m = -m;
    }
    if (m == 0) {
        out->m = 0;
        out->shift = 0;
        return true;
    }
    int p = exponent != 0u ? 150 - (int)exponent : 149; /* |value| = |m| 2^-p */
    int shift = p + source - target - RIG_GUARD;
    if (shift < 0) {
        return false;
    }
    out->m = m;
    out->shift = (uint8_t)(shift > 63 ? 63 : shift);
    return true;
}

int64_t rig_term_apply(const rig_term *t, int64_t v)
{
    return rig_asr((int64_t)t->m * v, t->shift);
}

int64_t rig_round_guard(int64_t sum)
{
    return round_shift(sum, RIG_GUARD);
}

/* round(v c) in the term's target format */
static int64_t product(const rig_term *t, int64_t v)
{
    return rig_round_guard(rig_term_apply(t, v));
}

/* An f32 as a number in Q`target` (rounded); false if not finite or beyond int32. */
static bool value_of(uint32_t bits, int target, int32_t *out)
{
    rig_term t;
    if (!rig_term_of(bits, RIG_Q_ONE, target, &t)) {
        return false;
    }
    int64_t v = product(&t, ONE_Q30);
    if (!fits(v)) {
        return false;
    }
    *out = (int32_t)v;
    return true;
}

static bool negative(uint32_t bits) { return (bits & 0x80000000u) != 0u; }
static bool nonzero(uint32_t bits) { return (bits & 0x7FFFFFFFu) != 0u; }
static bool positive(uint32_t bits) { return !negative(bits) && nonzero(bits); }

int64_t rig_cos_q30(int64_t alpha_q29)
{
    int64_t a = magnitude(alpha_q29);
    bool flip = false;
    if (a > HALF_PI_Q29) { /* cos a = -cos(pi - a) */
        a = PI_Q29 - a;
        flip = true;
    }
    int64_t y = round_shift(a * a, 28); /* a^2 in Q30 */
    int64_t c = COS_Q30[6];
    for (int n = 5; n >= 0; n--) {
        c = COS_Q30[n] + round_shift(y * c, 30);
    }
    return flip ? -c : c;
}

static int64_t wrap_angle(int64_t a)
{
    if (a >= PI_Q29) {
        a -= TWO_PI_Q29;
    } else if (a < -PI_Q29) {
        a += TWO_PI_Q29;
    }
    return a;
}

static int64_t to_q(int32_t micro, int64_t factor)
{
    return rig_asr((int64_t)micro * factor + (1LL << 19), 20);
}

static int32_t to_micro(int64_t v, unsigned q)
{
    return saturate(round_shift(v * MICRO, q));
}

int32_t rig_loop_um_s(int32_t v_q27)
{
    return to_micro(v_q27, RIG_Q_V);
}

/* floor(v / d), d > 0, without a signed 64-bit division */
static int64_t floor_div(int64_t v, uint32_t d)
{
    if (v >= 0) {
        return (int64_t)((uint64_t)v / d);
    }
    return -(int64_t)(((uint64_t)(-v) + d - 1u) / d);
}

int32_t rig_loop_alpha(const rig_loop *loop, int32_t counts)
{
    uint32_t cpt = loop->counts_per_turn;
    /* counts mod cpt in [0, cpt), with 32-bit unsigned arithmetic only */
    uint32_t r = (uint32_t)counts % cpt;
    if (counts < 0) {
        uint32_t wrap = (0xFFFFFFFFu % cpt + 1u) % cpt; /* 2^32 mod cpt */
        uint64_t s = (uint64_t)r + cpt - wrap;
        r = (uint32_t)(s >= cpt ? s - cpt : s);
    }
    uint64_t theta = loop->encoder_sign > 0 || r == 0u ? r : cpt - r;
    int64_t half_counts = 2 * (int64_t)theta - (int64_t)cpt; /* alpha = pi half_counts / cpt, in [-pi, pi) */
    return (int32_t)rig_asr(half_counts * loop->angle_per_halfcount + (1LL << 31), 32);
}

/* -- loads --------------------------------------------------------------------------- */

bool rig_loop_init(rig_loop *loop, uint32_t counts_per_turn, int32_t travel_min_um, int32_t travel_max_um,
                   int32_t max_velocity_um_s, uint16_t max_link_grace_ms)
{
    memset(loop, 0, sizeof *loop);
    if (counts_per_turn == 0u || travel_min_um <= -TRAVEL_LIMIT_UM || travel_max_um >= TRAVEL_LIMIT_UM
        || max_velocity_um_s <= 0) {
        return false;
    }
    loop->counts_per_turn = counts_per_turn;
    loop->travel_min_um = travel_min_um;
    loop->travel_max_um = travel_max_um;
    loop->max_velocity_um_s = max_velocity_um_s;
    loop->max_link_grace_ms = max_link_grace_ms;
    loop->angle_per_halfcount = (int64_t)((PI_2_61 + counts_per_turn / 2u) / counts_per_turn);
    loop->encoder_sign = 1;
    return true;
}

uint8_t rig_loop_load_gain(rig_loop *loop, const uint32_t gain_bits[RIG_GAINS])
{
    rig_term gain[RIG_GAINS];
    for (unsigned j = 0; j < RIG_GAINS; j++) {
        if (!rig_term_of(gain_bits[j], GAIN_Q[j], RIG_Q_V, &gain[j])) {
            return RIG_NACK_OUT_OF_RANGE;
        }
    }
    memcpy(loop->gain, gain, sizeof gain);
    loop->loaded |= RIG_LOADED_GAIN;
    return 0;
}

uint8_t rig_loop_load_estimator(rig_loop *loop, uint8_t row, const uint32_t transition_bits[4], uint32_t input_gain_bits,
                                const uint32_t correction_bits[3])
{
    rig_term f[4], g, m[3];
    int target = STATE_Q[row];
    for (unsigned j = 0; j < 4u; j++) {
        if (!rig_term_of(transition_bits[j], STATE_Q[j], target, &f[j])) {
            return RIG_NACK_OUT_OF_RANGE;
        }
    }
    if (!rig_term_of(input_gain_bits, RIG_Q_V, target, &g)) {
        return RIG_NACK_OUT_OF_RANGE;
    }
    for (unsigned j = 0; j < 3u; j++) {
        if (!rig_term_of(correction_bits[j], STATE_Q[j], target, &m[j])) { /* y = [x, x', alpha] */
            return RIG_NACK_OUT_OF_RANGE;
        }
    }
    memcpy(loop->transition[row], f, sizeof f);
    loop->input_gain[row] = g;
    memcpy(loop->correction[row], m, sizeof m);
    loop->loaded |= (uint8_t)(0x02u << row);
    return 0;
}

uint8_t rig_loop_load_limits(rig_loop *loop, const rig_load_limits *l)
{
    int64_t low = (int64_t)loop->travel_min_um + l->travel_margin_um;
    int64_t high = (int64_t)loop->travel_max_um - l->travel_margin_um;
    uint32_t beta = l->tracking_gain_bits;
    rig_term tracking;
    if (l->travel_margin_um < 0 || !(low < high) || l->setpoint_um < low || l->setpoint_um > high
        || l->angle_limit_urad <= 0 || l->angle_limit_urad > MAX_URAD || l->velocity_clip_um_s <= 0
        || l->velocity_clip_um_s > loop->max_velocity_um_s || l->innovation_limit_urad <= 0
        || l->innovation_limit_urad > 2 * MAX_URAD || l->link_grace_ms > loop->max_link_grace_ms
        || (l->encoder_sign != 1 && l->encoder_sign != -1) || !positive(beta) || beta > 0x3F800000u
        || !rig_term_of(beta, RIG_Q_ONE, RIG_Q_ONE, &tracking)) {
        return RIG_NACK_OUT_OF_RANGE;
    }
    loop->setpoint_q = (int32_t)to_q(l->setpoint_um, UM_TO_Q30);
    loop->low_um = (int32_t)low;
    loop->high_um = (int32_t)high;
    loop->angle_limit_q = (int32_t)to_q(l->angle_limit_urad, URAD_TO_Q29);
    loop->velocity_clip_q = (int32_t)to_q(l->velocity_clip_um_s, UM_S_TO_Q27);
    loop->innovation_limit_q = (int32_t)to_q(l->innovation_limit_urad, URAD_TO_Q29);
    loop->link_grace_ms = l->link_grace_ms;
    loop->encoder_sign = l->encoder_sign;
    loop->tracking_gain = tracking;
    loop->loaded |= RIG_LOADED_LIMITS;
    loop->tracked = 0; /* the sign or the filter changed: the tracking estimate starts afresh */
    return 0;
}

/* LoadSwingUp's fields (PROTOCOL.md 5.10, in wire order) */
enum {
    SU_STIFFNESS, SU_INVERSE_DRIVE, SU_ACCELERATION, SU_ENERGY_GAIN, SU_TARGET, SU_POSITION_GAIN, SU_VELOCITY_GAIN,
    SU_VELOCITY_LIMIT, SU_KICK, SU_REST_RATE, SU_ENERGY_LIMIT, SU_CATCH_ANGLE, SU_CATCH_RATE, SU_CATCH_BAND
};

uint8_t rig_loop_load_swing_up(rig_loop *loop, const rig_load_swing_up *w)
{
    const uint32_t *b = w->f32_bits;
    rig_swing_law n;
    int32_t vmax = saturate(to_q(loop->max_velocity_um_s, UM_S_TO_Q27));
    bool ok = positive(b[SU_STIFFNESS]) && rig_term_of(b[SU_STIFFNESS], RIG_Q_ONE, RIG_Q_E, &n.stiffness)
              && positive(b[SU_INVERSE_DRIVE]) && rig_term_of(b[SU_INVERSE_DRIVE], RIG_Q_ACC, RIG_Q_V, &n.inverse_drive)
              && positive(b[SU_ACCELERATION]) && value_of(b[SU_ACCELERATION], RIG_Q_ACC, &n.acceleration_q)
              && !negative(b[SU_ENERGY_GAIN]) && rig_term_of(b[SU_ENERGY_GAIN], RIG_Q_E, RIG_Q_ONE, &n.energy_gain)
              && !negative(b[SU_TARGET]) && value_of(b[SU_TARGET], RIG_Q_E, &n.target_energy_q)
              && !negative(b[SU_POSITION_GAIN])
              && rig_term_of(b[SU_POSITION_GAIN], RIG_Q_X, RIG_Q_ACC, &n.position_gain)
              && !negative(b[SU_VELOCITY_GAIN])
              && rig_term_of(b[SU_VELOCITY_GAIN], RIG_Q_V, RIG_Q_ACC, &n.velocity_gain)
              && positive(b[SU_VELOCITY_LIMIT]) && value_of(b[SU_VELOCITY_LIMIT], RIG_Q_V, &n.velocity_limit_q)
              && n.velocity_limit_q <= vmax
              && !negative(b[SU_KICK]) && value_of(b[SU_KICK], RIG_Q_E, &n.kick_energy_q)
              && !negative(b[SU_REST_RATE]) && value_of(b[SU_REST_RATE], RIG_Q_W, &n.rest_rate_q)
              && positive(b[SU_ENERGY_LIMIT]) && value_of(b[SU_ENERGY_LIMIT], RIG_Q_E, &n.energy_limit_q)
              && positive(b[SU_CATCH_ANGLE]) && value_of(b[SU_CATCH_ANGLE], RIG_Q_A, &n.catch_angle_q)
              && n.catch_angle_q <= PI_Q29
              && !negative(b[SU_CATCH_RATE]) && value_of(b[SU_CATCH_RATE], RIG_Q_W, &n.catch_rate_q)
              && !negative(b[SU_CATCH_BAND]) && value_of(b[SU_CATCH_BAND], RIG_Q_E, &n.catch_energy_band_q)
              && w->timeout_ms != 0u && w->max_attempts != 0u;
    if (!ok) {
        return RIG_NACK_OUT_OF_RANGE;
    }
    int64_t upright = product(&n.stiffness, 2 * ONE_Q30); /* 2 k */
    if (!fits(upright) || upright <= 0) {
        return RIG_NACK_OUT_OF_RANGE;
    }
    n.upright_energy_q = (int32_t)upright;
    n.timeout_ms = w->timeout_ms;
    n.max_attempts = w->max_attempts;
    loop->swing = n;
    loop->loaded |= RIG_LOADED_SWING_UP;
    return 0;
}

uint8_t rig_loop_load_let_down(rig_loop *loop, const rig_load_let_down *w)
{
    const uint32_t *b = w->f32_bits;
    rig_let_down_law n;
    bool ok = !negative(b[0]) && rig_term_of(b[0], RIG_Q_W, RIG_Q_ACC, &n.damping)
              && !negative(b[1]) && rig_term_of(b[1], RIG_Q_X, RIG_Q_ACC, &n.position)
              && !negative(b[2]) && rig_term_of(b[2], RIG_Q_V, RIG_Q_ACC, &n.velocity)
              && !negative(b[3]) && value_of(b[3], RIG_Q_E, &n.hanging_energy_q)
              && !negative(b[4]) && value_of(b[4], RIG_Q_V, &n.still_velocity_q) && w->timeout_ms != 0u;
    if (!ok) {
        return RIG_NACK_OUT_OF_RANGE;
    }
    n.timeout_ms = w->timeout_ms;
    n.settle_ms = w->settle_ms;
    loop->down = n;
    loop->loaded |= RIG_LOADED_LET_DOWN;
    return 0;
}

uint32_t rig_loop_ticks(const rig_loop *loop, uint16_t ms)
{
    return (uint32_t)ms * loop->rate_hz / 1000u;
}

/* -- the run ------------------------------------------------------------------------- */

void rig_loop_measure(const rig_loop *loop, int32_t counts, int32_t x_um, int32_t v_um_s, rig_loop_input *out)
{
    out->x_um = x_um;
    out->x = saturate(to_q(x_um, UM_TO_Q30));
    out->has_v = v_um_s != RIG_VELOCITY_NONE;
    out->v = out->has_v ? saturate(to_q(v_um_s, UM_S_TO_Q27)) : 0;
    out->alpha = rig_loop_alpha(loop, counts);
}

void rig_loop_track(rig_loop *loop, const rig_loop_input *in, uint32_t spans)
{
    int32_t *s = loop->tracking;
    if (loop->tracked == 0u) {
        s[0] = in->x;
        s[1] = in->v;
        s[2] = in->alpha;
        s[3] = 0;
    } else {
        if (in->has_v) {
            s[1] = in->v;
        } else { /* the difference of x, Q30 m/s, to Q27, filtered */
            int64_t raw = floor_div(((int64_t)in->x - loop->last_x) * loop->rate_hz, spans);
            raw = saturate(round_shift(raw, RIG_Q_X - RIG_Q_V));
            s[1] = saturate(s[1] + product(&loop->tracking_gain, raw - s[1]));
        }
        int64_t rate = floor_div(wrap_angle((int64_t)in->alpha - loop->last_alpha) * loop->rate_hz, spans);
        rate = saturate(round_shift(rate, RIG_Q_A - RIG_Q_W));
        s[3] = saturate(s[3] + product(&loop->tracking_gain, rate - s[3]));
        s[0] = in->x;
        s[2] = in->alpha;
    }
    loop->last_x = in->x;
    loop->last_alpha = in->alpha;
    if (loop->tracked != 0xFFFFFFFFu) {
        loop->tracked++;
    }
}

void rig_loop_start(rig_loop *loop, uint8_t mode, int32_t u_um_s)
{
    loop->mode = mode;
    loop->phase = mode == RIG_ARM_SWING_UP ? RIG_PHASE_SWINGING : RIG_PHASE_BALANCING;
    loop->attempt = mode == RIG_ARM_SWING_UP ? 1u : 0u;
    loop->flags = 0;
    loop->stop_reason = RIG_STOP_NONE;
    loop->starting = mode == RIG_ARM_BALANCE;
    loop->tick = 0;
    loop->overruns = 0;
    loop->missed_in_a_row = 0;
    loop->phase_ticks = 0;
    loop->settled_ticks = 0;
    loop->u1 = loop->u2 = saturate(to_q(u_um_s, UM_S_TO_Q27));
    loop->applied_um_s = u_um_s;
    loop->swing_timeout_ticks = rig_loop_ticks(loop, loop->swing.timeout_ms);
    loop->let_down_timeout_ticks = rig_loop_ticks(loop, loop->down.timeout_ms);
    loop->settle_ticks = rig_loop_ticks(loop, loop->down.settle_ms);
    memcpy(loop->estimate, loop->tracking, sizeof loop->estimate);
}

/* E = alpha'^2 / 2 + k (1 + cos alpha), Q16 */
static int64_t energy(const rig_loop *loop, int64_t cosine)
{
    int64_t w = loop->tracking[3];
    return round_shift(w * w, 2 * RIG_Q_W + 1 - RIG_Q_E) + product(&loop->swing.stiffness, ONE_Q30 + cosine);
}

/* The velocity command for a wanted cart acceleration (Q24): saturated at A, through
 * eq. (1) (u = x' + x'' / a), clipped to the swing-up's velocity limit. */
static int32_t velocity_for(const rig_loop *loop, int64_t wanted)
{
    wanted = clip(wanted, loop->swing.acceleration_q);
    int64_t u = (int64_t)loop->tracking[1] + product(&loop->swing.inverse_drive, wanted);
    return (int32_t)clip(u, loop->swing.velocity_limit_q);
}

static int32_t swing_up(const rig_loop *loop, int64_t e, int64_t cosine)
{
    const int32_t *s = loop->tracking;
    int64_t w = s[3];
    int64_t direction;
    if (magnitude(w) < loop->swing.rest_rate_q && e < loop->swing.kick_energy_q && loop->swing.target_energy_q > e) {
        direction = 1; /* at rest: push to start the swing */
    } else {
        int64_t turning = -w * cosine; /* sign of alpha' cos theta, cos theta = -cos alpha */
        direction = turning > 0 ? 1 : turning < 0 ? -1 : 0;
    }
    int64_t error = clip(product(&loop->swing.energy_gain, loop->swing.target_energy_q - e), ONE_Q30);
    int64_t pump = round_shift((int64_t)loop->swing.acceleration_q * error, RIG_Q_ONE);
    int64_t wanted = -pump * direction - product(&loop->swing.position_gain, (int64_t)s[0] - loop->setpoint_q)
                     - product(&loop->swing.velocity_gain, s[1]);
    return velocity_for(loop, wanted);
}

static int32_t let_down(const rig_loop *loop, int64_t e, int64_t cosine)
{
    const int32_t *s = loop->tracking;
    int64_t w = s[3];
    int64_t wanted;
    if (magnitude(w) < loop->swing.rest_rate_q && 2 * e > loop->swing.upright_energy_q) {
        wanted = rig_asr(loop->swing.acceleration_q, 1); /* at rest above the horizontal: tip it over */
    } else {
        int64_t w_cos_theta = round_shift(-w * cosine, RIG_Q_ONE);
        wanted = product(&loop->down.damping, w_cos_theta)
                 - product(&loop->down.position, (int64_t)s[0] - loop->setpoint_q)
                 - product(&loop->down.velocity, s[1]);
    }
    return velocity_for(loop, wanted);
}

static int32_t lqr(const rig_loop *loop, bool at_min, bool at_max)
{
    const int32_t *s = loop->estimate;
    int64_t z[RIG_GAINS] = {(int64_t)s[0] - loop->setpoint_q, s[1], s[2], s[3], loop->u1};
    int64_t sum = 0;
    for (unsigned j = 0; j < RIG_GAINS; j++) {
        sum += rig_term_apply(&loop->gain[j], z[j]);
    }
    int64_t u = clip(-rig_round_guard(sum), loop->velocity_clip_q);
    if ((at_min && u < 0) || (at_max && u > 0)) {
        u = 0; /* at a travel limit: never further out */
    }
    return (int32_t)u;
}

/* Predict over `spans` ticks with the command that acted (u2), correct with the
 * measurements; false if the innovation is beyond its limit or the estimate leaves its format. */
static bool estimate(rig_loop *loop, const rig_loop_input *in, uint32_t spans)
{
    int32_t *s = loop->estimate;
    for (uint32_t n = 0; n < spans && n < RIG_LOOP_MAX_MISSED; n++) {
        int64_t p[4];
        for (unsigned i = 0; i < 4u; i++) {
            int64_t sum = rig_term_apply(&loop->input_gain[i], loop->u2);
            for (unsigned j = 0; j < 4u; j++) {
                sum += rig_term_apply(&loop->transition[i][j], s[j]);
            }
            p[i] = rig_round_guard(sum);
            if (!fits(p[i])) {
                return false;
            }
        }
        for (unsigned i = 0; i < 4u; i++) {
            s[i] = (int32_t)p[i];
        }
    }
    int64_t e[3] = {(int64_t)in->x - s[0], in->has_v ? (int64_t)in->v - s[1] : 0, wrap_angle((int64_t)in->alpha - s[2])};
    if (magnitude(e[2]) > loop->innovation_limit_q) {
        return false;
    }
    int64_t corrected[4];
    for (unsigned i = 0; i < 4u; i++) {
        int64_t sum = (int64_t)s[i] * (1LL << RIG_GUARD);
        for (unsigned j = 0; j < 3u; j++) {
            sum += rig_term_apply(&loop->correction[i][j], e[j]);
        }
        corrected[i] = rig_round_guard(sum);
        if (!fits(corrected[i])) {
            return false;
        }
    }
    for (unsigned i = 0; i < 4u; i++) {
        s[i] = (int32_t)corrected[i];
    }
    return true;
}

static bool in_catch_window(const rig_loop *loop, int32_t alpha, int64_t e)
{
    return magnitude(alpha) < loop->swing.catch_angle_q && magnitude(loop->tracking[3]) < loop->swing.catch_rate_q
           && magnitude(e - loop->swing.upright_energy_q) < loop->swing.catch_energy_band_q;
}

static void enter(rig_loop *loop, uint8_t phase, bool *phase_changed)
{
    loop->phase = phase;
    loop->phase_ticks = 0;
    loop->settled_ticks = 0;
    *phase_changed = true;
}

uint8_t rig_loop_step(rig_loop *loop, const rig_loop_input *in, uint32_t spans, bool at_min, bool at_max,
                      bool *phase_changed)
{
    bool swing = (loop->loaded & RIG_LOADED_SWING_UP) != 0u;
    int64_t cosine = swing ? rig_cos_q30(in->alpha) : 0;
    int64_t e = swing ? energy(loop, cosine) : 0;
    loop->energy_q = e;
    loop->phase_ticks += spans;
    int32_t u;
    switch (loop->phase) {
    case RIG_PHASE_SWINGING:
        if (e > loop->swing.energy_limit_q) {
            return RIG_STOP_ENERGY;
        }
        if (in_catch_window(loop, in->alpha, e)) {
            enter(loop, RIG_PHASE_BALANCING, phase_changed);
            memcpy(loop->estimate, loop->tracking, sizeof loop->estimate);
            u = lqr(loop, at_min, at_max);
        } else if (loop->phase_ticks > loop->swing_timeout_ticks) {
            return RIG_STOP_NOT_CAUGHT;
        } else {
            u = swing_up(loop, e, cosine);
        }
        break;
    case RIG_PHASE_BALANCING:
        if (magnitude(in->alpha) > loop->angle_limit_q) {
            if (loop->mode != RIG_ARM_SWING_UP || loop->attempt >= loop->swing.max_attempts) {
                return RIG_STOP_ANGLE;
            }
            loop->attempt++; /* a fall: swing up again */
            enter(loop, RIG_PHASE_SWINGING, phase_changed);
            u = swing_up(loop, e, cosine);
            break;
        }
        if (loop->starting) {
            memcpy(loop->estimate, loop->tracking, sizeof loop->estimate);
            loop->starting = false;
        } else if (!estimate(loop, in, spans)) {
            return RIG_STOP_ESTIMATOR;
        }
        u = lqr(loop, at_min, at_max);
        break;
    default: /* letting down */
        if (e > loop->swing.energy_limit_q) {
            return RIG_STOP_ENERGY;
        }
        if (e >= loop->down.hanging_energy_q || magnitude(loop->tracking[1]) >= loop->down.still_velocity_q) {
            loop->settled_ticks = 0;
        } else {
            loop->settled_ticks += spans;
        }
        if (loop->settled_ticks >= loop->settle_ticks || loop->phase_ticks > loop->let_down_timeout_ticks) {
            return (loop->flags & RIG_LOOP_FLAG_LINK_LOST) != 0u ? RIG_STOP_LINK_LOST : RIG_STOP_LET_DOWN;
        }
        u = let_down(loop, e, cosine);
        break;
    }
    loop->u2 = loop->u1;
    loop->u1 = u;
    return RIG_STOP_NONE;
}

void rig_loop_let_down(rig_loop *loop)
{
    bool changed = false;
    enter(loop, RIG_PHASE_LETTING_DOWN, &changed);
}

void rig_loop_stop(rig_loop *loop, uint8_t reason)
{
    loop->phase = RIG_PHASE_IDLE;
    loop->flags = 0;
    loop->stop_reason = reason;
    loop->applied_um_s = 0;
}

void rig_loop_fill_report(const rig_loop *loop, rig_loop_report *out)
{
    const int32_t *s = loop->phase == RIG_PHASE_BALANCING && !loop->starting ? loop->estimate : loop->tracking;
    out->tick = loop->tick;
    out->applied_velocity_um_s = loop->applied_um_s;
    out->x_um = to_micro(s[0], RIG_Q_X);
    out->x_dot_um_s = to_micro(s[1], RIG_Q_V);
    out->alpha_urad = to_micro(s[2], RIG_Q_A);
    out->alpha_dot_urad_s = to_micro(s[3], RIG_Q_W);
    out->overruns = loop->overruns;
    out->phase = loop->phase;
    out->flags = loop->flags;
    out->attempt = loop->attempt;
    out->stop_reason = loop->stop_reason;
}
