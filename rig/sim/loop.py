"""The balance loop on the device, in Python: firmware/src/rig_loop.c step for step.

The controller's arithmetic, loads and laws in the integer fixed point of rig_loop.h
(firmware/docs/loop.md): int32 states in binary formats (x 2^-30 m, x' and commands
2^-27 m/s, alpha 2^-29 rad, alpha' 2^-25 rad/s, cart accelerations 2^-24 m/s^2, energies
2^-16 rad^2/s^2, dimensionless 2^-30), f32 coefficients kept exactly as their 24-bit
significand and exponent, products exact, sums with 8 guard bits rounded once. Python's
integers and its ``>>`` (a floor, as rig_asr) give the same bits as the C core on every
board, so `rig.sim.firmware.PythonFirmware`, which runs this, and the C core behind the
simulator send the same frames (tests/sim/test_conformance.py).

Failure modes: a load outside its range returns Nack(OUT_OF_RANGE)'s reason and changes
nothing; an estimate that leaves its format is an ESTIMATOR stop. Nothing raises.
"""

from __future__ import annotations

import dataclasses
import struct

from firmware_protocol.messages import ArmMode, LoopFlag, LoopPhase, LoopStop, NackReason

Q_X, Q_V, Q_A, Q_W, Q_ACC, Q_E, Q_ONE = 30, 27, 29, 25, 24, 16, 30
"""Fractional bits of x (m), x' and commands (m/s), alpha (rad), alpha' (rad/s), cart
accelerations (m/s^2), energies (rad^2/s^2) and dimensionless values."""
GUARD = 8
MAX_MISSED = 16
"""Ticks missed in a row that stop the loop (OVERRUN)."""

PI_Q29 = 1686629713
HALF_PI_Q29 = 843314857
TWO_PI_Q29 = 3373259426
PI_2_61 = 7244019458077122842
ONE_Q30 = 1 << 30
MICRO = 1_000_000
MAX_URAD = 3141593
TRAVEL_LIMIT_UM = 2_000_000
INT32_MAX = 2**31 - 1
INT32_MIN = -(2**31)
UM_TO_Q30 = 1125899907
UM_S_TO_Q27 = 140737488
URAD_TO_Q29 = 562949953
URAD_S_TO_Q25 = 35184372
VELOCITY_NONE = 0x7FFFFFFF
COS_Q30 = (1073741824, -536870912, 44739243, -1491308, 26631, -296, 2)
STATE_Q = (Q_X, Q_V, Q_A, Q_W)
GAIN_Q = (Q_X, Q_V, Q_A, Q_W, Q_V)

LOADED_GAIN, LOADED_ROWS, LOADED_LIMITS, LOADED_SWING_UP, LOADED_LET_DOWN = 0x01, 0x1E, 0x20, 0x40, 0x80
OUT_OF_RANGE = int(NackReason.OUT_OF_RANGE)
ZERO_TERM = (0, 0)

_F32 = struct.Struct("<f")
_U32 = struct.Struct("<I")


def f32_bits(value: float) -> int:
    """The binary32 bit pattern of a value the codec decoded (it is a binary32 already)."""
    return _U32.unpack(_F32.pack(value))[0]


def saturate(v: int) -> int:
    return INT32_MAX if v > INT32_MAX else INT32_MIN if v < INT32_MIN else v


def fits(v: int) -> bool:
    return INT32_MIN <= v <= INT32_MAX


def clip(v: int, limit: int) -> int:
    return limit if v > limit else -limit if v < -limit else v


def round_shift(v: int, n: int) -> int:
    return (v + (1 << (n - 1))) >> n


def term_of(bits: int, source: int, target: int):
    """(m, shift) of the f32 ``bits`` for a product from format ``source`` into
    ``target`` (rig_term_of), None if not finite or too large."""
    exponent = (bits >> 23) & 0xFF
    if exponent == 0xFF:
        return None
    m = bits & 0x7FFFFF
    if exponent:
        m |= 0x800000
    if bits & 0x80000000:
        m = -m
    if m == 0:
        return ZERO_TERM
    p = 150 - exponent if exponent else 149
    shift = p + source - target - GUARD
    if shift < 0:
        return None
    return (m, 63 if shift > 63 else shift)


def apply(term, v: int) -> int:
    return (term[0] * v) >> term[1]


def round_guard(total: int) -> int:
    return (total + 128) >> GUARD


def product(term, v: int) -> int:
    return (((term[0] * v) >> term[1]) + 128) >> GUARD


def value_of(bits: int, target: int) -> int | None:
    t = term_of(bits, Q_ONE, target)
    if t is None:
        return None
    v = product(t, ONE_Q30)
    return v if fits(v) else None


def negative(bits: int) -> bool:
    return bool(bits & 0x80000000)


def positive(bits: int) -> bool:
    return not bits & 0x80000000 and bool(bits & 0x7FFFFFFF)


def cos_q30(alpha_q29: int) -> int:
    a = -alpha_q29 if alpha_q29 < 0 else alpha_q29
    flip = a > HALF_PI_Q29
    if flip:
        a = PI_Q29 - a
    y = (a * a + (1 << 27)) >> 28
    c = COS_Q30[6]
    for n in range(5, -1, -1):
        c = COS_Q30[n] + ((y * c + (1 << 29)) >> 30)
    return -c if flip else c


def wrap_angle(a: int) -> int:
    if a >= PI_Q29:
        return a - TWO_PI_Q29
    if a < -PI_Q29:
        return a + TWO_PI_Q29
    return a


def to_q(micro: int, factor: int) -> int:
    return (micro * factor + (1 << 19)) >> 20


def to_micro(v: int, q: int) -> int:
    return saturate((v * MICRO + (1 << (q - 1))) >> q)


def um_s(v_q27: int) -> int:
    return to_micro(v_q27, Q_V)


@dataclasses.dataclass
class SwingLaw:
    """rig_swing_law: the swing-up law and catch window in the loop's formats."""

    stiffness: tuple = ZERO_TERM
    inverse_drive: tuple = ZERO_TERM
    energy_gain: tuple = ZERO_TERM
    position_gain: tuple = ZERO_TERM
    velocity_gain: tuple = ZERO_TERM
    upright_energy_q: int = 0
    acceleration_q: int = 0
    target_energy_q: int = 0
    kick_energy_q: int = 0
    energy_limit_q: int = 0
    catch_energy_band_q: int = 0
    velocity_limit_q: int = 0
    rest_rate_q: int = 0
    catch_rate_q: int = 0
    catch_angle_q: int = 0
    timeout_ms: int = 0
    max_attempts: int = 0


@dataclasses.dataclass
class LetDownLaw:
    """rig_let_down_law."""

    damping: tuple = ZERO_TERM
    position: tuple = ZERO_TERM
    velocity: tuple = ZERO_TERM
    hanging_energy_q: int = 0
    still_velocity_q: int = 0
    timeout_ms: int = 0
    settle_ms: int = 0


@dataclasses.dataclass
class Input:
    """rig_loop_input: one tick's measurements in the loop's formats."""

    x_um: int
    x: int
    v: int
    has_v: bool
    alpha: int


class DeviceLoop:
    """rig_loop: the loads and the run of the balance loop on the device."""

    def __init__(self, counts_per_turn: int, travel_min_um: int, travel_max_um: int, max_velocity_um_s: int,
                 max_link_grace_ms: int):
        self.counts_per_turn = counts_per_turn
        self.travel_min_um = travel_min_um
        self.travel_max_um = travel_max_um
        self.max_velocity_um_s = max_velocity_um_s
        self.max_link_grace_ms = max_link_grace_ms
        self.angle_per_halfcount = (PI_2_61 + counts_per_turn // 2) // counts_per_turn
        self.loaded = 0
        self.rate_hz = 0
        self.period_us = 0
        self.gain = [ZERO_TERM] * 5
        self.transition = [[ZERO_TERM] * 4 for _ in range(4)]
        self.input_gain = [ZERO_TERM] * 4
        self.correction = [[ZERO_TERM] * 3 for _ in range(4)]
        self.setpoint_q = 0
        self.low_um = self.high_um = 0
        self.angle_limit_q = self.velocity_clip_q = self.innovation_limit_q = 0
        self.link_grace_ms = 0
        self.encoder_sign = 1
        self.tracking_gain = ZERO_TERM
        self.swing = SwingLaw()
        self.down = LetDownLaw()
        # the run
        self.phase = LoopPhase.IDLE
        self.flags = 0
        self.mode = ArmMode.BALANCE
        self.attempt = 0
        self.stop_reason = LoopStop.NONE
        self.starting = False
        self.tick = 0
        self.overruns = 0
        self.missed_in_a_row = 0
        self.phase_ticks = 0
        self.settled_ticks = 0
        self.swing_timeout_ticks = self.let_down_timeout_ticks = self.settle_ticks = 0
        self.estimate = [0, 0, 0, 0]
        self.tracking = [0, 0, 0, 0]
        self.last_x = self.last_alpha = 0
        self.tracked = 0
        self.u1 = self.u2 = 0
        self.applied_um_s = 0
        self.energy_q = 0

    @staticmethod
    def possible(counts_per_turn: int, travel_min_um: int, travel_max_um: int, max_velocity_um_s: int) -> bool:
        """rig_loop_init's check: a loop can run with these limits."""
        return (counts_per_turn != 0 and travel_min_um > -TRAVEL_LIMIT_UM and travel_max_um < TRAVEL_LIMIT_UM
                and max_velocity_um_s > 0)

    # -- the encoder ------------------------------------------------------------------
    def alpha(self, counts: int) -> int:
        cpt = self.counts_per_turn
        r = counts % cpt
        theta = r if self.encoder_sign > 0 or r == 0 else cpt - r
        return ((2 * theta - cpt) * self.angle_per_halfcount + (1 << 31)) >> 32

    def ticks(self, ms: int) -> int:
        return ms * self.rate_hz // 1000

    # -- loads -----------------------------------------------------------------------
    def load_gain(self, gain_bits) -> int:
        gain = [term_of(b, GAIN_Q[j], Q_V) for j, b in enumerate(gain_bits)]
        if None in gain:
            return OUT_OF_RANGE
        self.gain = gain
        self.loaded |= LOADED_GAIN
        return 0

    def load_estimator(self, row: int, transition_bits, input_gain_bits: int, correction_bits) -> int:
        target = STATE_Q[row]
        f = [term_of(b, STATE_Q[j], target) for j, b in enumerate(transition_bits)]
        if None in f:
            return OUT_OF_RANGE
        g = term_of(input_gain_bits, Q_V, target)
        if g is None:
            return OUT_OF_RANGE
        m = [term_of(b, STATE_Q[j], target) for j, b in enumerate(correction_bits)]
        if None in m:
            return OUT_OF_RANGE
        self.transition[row] = f
        self.input_gain[row] = g
        self.correction[row] = m
        self.loaded |= 0x02 << row
        return 0

    def load_limits(self, setpoint_um, angle_limit_urad, travel_margin_um, velocity_clip_um_s, innovation_limit_urad,
                    link_grace_ms, encoder_sign, tracking_gain_bits) -> int:
        low = self.travel_min_um + travel_margin_um
        high = self.travel_max_um - travel_margin_um
        beta = tracking_gain_bits
        if (travel_margin_um < 0 or not low < high or setpoint_um < low or setpoint_um > high or angle_limit_urad <= 0
                or angle_limit_urad > MAX_URAD or velocity_clip_um_s <= 0 or velocity_clip_um_s > self.max_velocity_um_s
                or innovation_limit_urad <= 0 or innovation_limit_urad > 2 * MAX_URAD
                or link_grace_ms > self.max_link_grace_ms or encoder_sign not in (1, -1) or not positive(beta)
                or beta > 0x3F800000):
            return OUT_OF_RANGE
        tracking = term_of(beta, Q_ONE, Q_ONE)
        if tracking is None:
            return OUT_OF_RANGE
        self.setpoint_q = to_q(setpoint_um, UM_TO_Q30)
        self.low_um, self.high_um = low, high
        self.angle_limit_q = to_q(angle_limit_urad, URAD_TO_Q29)
        self.velocity_clip_q = to_q(velocity_clip_um_s, UM_S_TO_Q27)
        self.innovation_limit_q = to_q(innovation_limit_urad, URAD_TO_Q29)
        self.link_grace_ms = link_grace_ms
        self.encoder_sign = encoder_sign
        self.tracking_gain = tracking
        self.loaded |= LOADED_LIMITS
        self.tracked = 0
        return 0

    def load_swing_up(self, b, timeout_ms: int, max_attempts: int) -> int:
        """``b``: the 14 f32 bit patterns in wire order."""
        vmax = saturate(to_q(self.max_velocity_um_s, UM_S_TO_Q27))
        n = SwingLaw()
        checks = (
            (positive, 0, "stiffness", lambda v: term_of(v, Q_ONE, Q_E)),
            (positive, 1, "inverse_drive", lambda v: term_of(v, Q_ACC, Q_V)),
            (positive, 2, "acceleration_q", lambda v: value_of(v, Q_ACC)),
            (_not_negative, 3, "energy_gain", lambda v: term_of(v, Q_E, Q_ONE)),
            (_not_negative, 4, "target_energy_q", lambda v: value_of(v, Q_E)),
            (_not_negative, 5, "position_gain", lambda v: term_of(v, Q_X, Q_ACC)),
            (_not_negative, 6, "velocity_gain", lambda v: term_of(v, Q_V, Q_ACC)),
            (positive, 7, "velocity_limit_q", lambda v: value_of(v, Q_V)),
            (_not_negative, 8, "kick_energy_q", lambda v: value_of(v, Q_E)),
            (_not_negative, 9, "rest_rate_q", lambda v: value_of(v, Q_W)),
            (positive, 10, "energy_limit_q", lambda v: value_of(v, Q_E)),
            (positive, 11, "catch_angle_q", lambda v: value_of(v, Q_A)),
            (_not_negative, 12, "catch_rate_q", lambda v: value_of(v, Q_W)),
            (_not_negative, 13, "catch_energy_band_q", lambda v: value_of(v, Q_E)),
        )
        for sign_ok, i, name, convert in checks:
            if not sign_ok(b[i]):
                return OUT_OF_RANGE
            value = convert(b[i])
            if value is None:
                return OUT_OF_RANGE
            setattr(n, name, value)
            if name == "velocity_limit_q" and value > vmax:
                return OUT_OF_RANGE
            if name == "catch_angle_q" and value > PI_Q29:
                return OUT_OF_RANGE
        if timeout_ms == 0 or max_attempts == 0:
            return OUT_OF_RANGE
        upright = product(n.stiffness, 2 * ONE_Q30)
        if not fits(upright) or upright <= 0:
            return OUT_OF_RANGE
        n.upright_energy_q = upright
        n.timeout_ms = timeout_ms
        n.max_attempts = max_attempts
        self.swing = n
        self.loaded |= LOADED_SWING_UP
        return 0

    def load_let_down(self, b, timeout_ms: int, settle_ms: int) -> int:
        n = LetDownLaw()
        for i, name, convert in ((0, "damping", lambda v: term_of(v, Q_W, Q_ACC)),
                                 (1, "position", lambda v: term_of(v, Q_X, Q_ACC)),
                                 (2, "velocity", lambda v: term_of(v, Q_V, Q_ACC)),
                                 (3, "hanging_energy_q", lambda v: value_of(v, Q_E)),
                                 (4, "still_velocity_q", lambda v: value_of(v, Q_V))):
            if negative(b[i]):
                return OUT_OF_RANGE
            value = convert(b[i])
            if value is None:
                return OUT_OF_RANGE
            setattr(n, name, value)
        if timeout_ms == 0:
            return OUT_OF_RANGE
        n.timeout_ms = timeout_ms
        n.settle_ms = settle_ms
        self.down = n
        self.loaded |= LOADED_LET_DOWN
        return 0

    # -- the run ---------------------------------------------------------------------
    def measure(self, counts: int, x_um: int, v_um_s: int) -> Input:
        has_v = v_um_s != VELOCITY_NONE
        return Input(x_um, saturate(to_q(x_um, UM_TO_Q30)), saturate(to_q(v_um_s, UM_S_TO_Q27)) if has_v else 0, has_v,
                     self.alpha(counts))

    def track(self, inp: Input, spans: int) -> None:
        s = self.tracking
        if self.tracked == 0:
            s[0], s[1], s[2], s[3] = inp.x, inp.v, inp.alpha, 0
        else:
            if inp.has_v:
                s[1] = inp.v
            else:
                raw = ((inp.x - self.last_x) * self.rate_hz) // spans
                raw = saturate(round_shift(raw, Q_X - Q_V))
                s[1] = saturate(s[1] + product(self.tracking_gain, raw - s[1]))
            rate = (wrap_angle(inp.alpha - self.last_alpha) * self.rate_hz) // spans
            rate = saturate(round_shift(rate, Q_A - Q_W))
            s[3] = saturate(s[3] + product(self.tracking_gain, rate - s[3]))
            s[0] = inp.x
            s[2] = inp.alpha
        self.last_x = inp.x
        self.last_alpha = inp.alpha
        if self.tracked != 0xFFFFFFFF:
            self.tracked += 1

    def start(self, mode: int, u_um_s: int) -> None:
        swing = mode == ArmMode.SWING_UP
        self.mode = mode
        self.phase = LoopPhase.SWINGING if swing else LoopPhase.BALANCING
        self.attempt = 1 if swing else 0
        self.flags = 0
        self.stop_reason = LoopStop.NONE
        self.starting = mode == ArmMode.BALANCE
        self.tick = self.overruns = self.missed_in_a_row = self.phase_ticks = self.settled_ticks = 0
        self.u1 = self.u2 = saturate(to_q(u_um_s, UM_S_TO_Q27))
        self.applied_um_s = u_um_s
        self.swing_timeout_ticks = self.ticks(self.swing.timeout_ms)
        self.let_down_timeout_ticks = self.ticks(self.down.timeout_ms)
        self.settle_ticks = self.ticks(self.down.settle_ms)
        self.estimate = list(self.tracking)

    def _energy(self, cosine: int) -> int:
        w = self.tracking[3]
        return ((w * w + (1 << 34)) >> 35) + product(self.swing.stiffness, ONE_Q30 + cosine)

    def _velocity_for(self, wanted: int) -> int:
        swing = self.swing
        wanted = clip(wanted, swing.acceleration_q)
        u = self.tracking[1] + product(swing.inverse_drive, wanted)
        return clip(u, swing.velocity_limit_q)

    def _swing_up(self, e: int, cosine: int) -> int:
        s = self.tracking
        sw = self.swing
        w = s[3]
        if abs(w) < sw.rest_rate_q and e < sw.kick_energy_q and sw.target_energy_q > e:
            direction = 1
        else:
            turning = -w * cosine
            direction = 1 if turning > 0 else -1 if turning < 0 else 0
        error = clip(product(sw.energy_gain, sw.target_energy_q - e), ONE_Q30)
        pump = (sw.acceleration_q * error + (1 << 29)) >> 30
        wanted = -pump * direction - product(sw.position_gain, s[0] - self.setpoint_q) - product(sw.velocity_gain, s[1])
        return self._velocity_for(wanted)

    def _let_down(self, e: int, cosine: int) -> int:
        s = self.tracking
        sw, down = self.swing, self.down
        w = s[3]
        if abs(w) < sw.rest_rate_q and 2 * e > sw.upright_energy_q:
            wanted = sw.acceleration_q >> 1
        else:
            w_cos_theta = (-w * cosine + (1 << 29)) >> 30
            wanted = (product(down.damping, w_cos_theta) - product(down.position, s[0] - self.setpoint_q)
                      - product(down.velocity, s[1]))
        return self._velocity_for(wanted)

    def _lqr(self, at_min: bool, at_max: bool) -> int:
        s = self.estimate
        g = self.gain
        total = (apply(g[0], s[0] - self.setpoint_q) + apply(g[1], s[1]) + apply(g[2], s[2]) + apply(g[3], s[3])
                 + apply(g[4], self.u1))
        u = clip(-round_guard(total), self.velocity_clip_q)
        if (at_min and u < 0) or (at_max and u > 0):
            u = 0
        return u

    def _estimate(self, inp: Input, spans: int) -> bool:
        s = self.estimate
        transition, input_gain, u2 = self.transition, self.input_gain, self.u2
        for _ in range(min(spans, MAX_MISSED)):
            p = []
            for i in range(4):
                f = transition[i]
                total = (apply(input_gain[i], u2) + apply(f[0], s[0]) + apply(f[1], s[1]) + apply(f[2], s[2])
                         + apply(f[3], s[3]))
                v = round_guard(total)
                if not fits(v):
                    return False
                p.append(v)
            s[:] = p
        e = (inp.x - s[0], inp.v - s[1] if inp.has_v else 0, wrap_angle(inp.alpha - s[2]))
        if abs(e[2]) > self.innovation_limit_q:
            return False
        corrected = []
        for i in range(4):
            m = self.correction[i]
            v = round_guard(s[i] * 256 + apply(m[0], e[0]) + apply(m[1], e[1]) + apply(m[2], e[2]))
            if not fits(v):
                return False
            corrected.append(v)
        s[:] = corrected
        return True

    def _in_catch_window(self, alpha: int, e: int) -> bool:
        sw = self.swing
        return (abs(alpha) < sw.catch_angle_q and abs(self.tracking[3]) < sw.catch_rate_q
                and abs(e - sw.upright_energy_q) < sw.catch_energy_band_q)

    def _enter(self, phase: LoopPhase) -> None:
        self.phase = phase
        self.phase_ticks = 0
        self.settled_ticks = 0

    def step(self, inp: Input, spans: int, at_min: bool, at_max: bool) -> tuple[int, bool]:
        """rig_loop_step: (the stop reason or LoopStop.NONE, whether the phase changed)."""
        swing = bool(self.loaded & LOADED_SWING_UP)
        cosine = cos_q30(inp.alpha) if swing else 0
        e = self._energy(cosine) if swing else 0
        self.energy_q = e
        self.phase_ticks += spans
        changed = False
        phase = self.phase
        if phase == LoopPhase.SWINGING:
            if e > self.swing.energy_limit_q:
                return LoopStop.ENERGY, changed
            if self._in_catch_window(inp.alpha, e):
                self._enter(LoopPhase.BALANCING)
                changed = True
                self.estimate = list(self.tracking)
                u = self._lqr(at_min, at_max)
            elif self.phase_ticks > self.swing_timeout_ticks:
                return LoopStop.NOT_CAUGHT, changed
            else:
                u = self._swing_up(e, cosine)
        elif phase == LoopPhase.BALANCING:
            if abs(inp.alpha) > self.angle_limit_q:
                if self.mode != ArmMode.SWING_UP or self.attempt >= self.swing.max_attempts:
                    return LoopStop.ANGLE, changed
                self.attempt += 1
                self._enter(LoopPhase.SWINGING)
                changed = True
                u = self._swing_up(e, cosine)
            else:
                if self.starting:
                    self.estimate = list(self.tracking)
                    self.starting = False
                elif not self._estimate(inp, spans):
                    return LoopStop.ESTIMATOR, changed
                u = self._lqr(at_min, at_max)
        else:
            if e > self.swing.energy_limit_q:
                return LoopStop.ENERGY, changed
            if e >= self.down.hanging_energy_q or abs(self.tracking[1]) >= self.down.still_velocity_q:
                self.settled_ticks = 0
            else:
                self.settled_ticks += spans
            if self.settled_ticks >= self.settle_ticks or self.phase_ticks > self.let_down_timeout_ticks:
                return (LoopStop.LINK_LOST if self.flags & LoopFlag.LINK_LOST else LoopStop.LET_DOWN), changed
            u = self._let_down(e, cosine)
        self.u2 = self.u1
        self.u1 = u
        return LoopStop.NONE, changed

    def let_down(self) -> None:
        self._enter(LoopPhase.LETTING_DOWN)

    def stop(self, reason: int) -> None:
        self.phase = LoopPhase.IDLE
        self.flags = 0
        self.stop_reason = reason
        self.applied_um_s = 0

    def report_fields(self) -> tuple:
        """(tick, applied um/s, x um, x' um/s, alpha urad, alpha' urad/s, overruns, phase,
        flags, attempt, stop_reason) of rig_loop_fill_report."""
        s = self.estimate if self.phase == LoopPhase.BALANCING and not self.starting else self.tracking
        return (self.tick, self.applied_um_s, to_micro(s[0], Q_X), to_micro(s[1], Q_V), to_micro(s[2], Q_A),
                to_micro(s[3], Q_W), self.overruns, self.phase, self.flags, self.attempt, self.stop_reason)

    def equal_state(self) -> tuple:
        """What rig_device_state_equal's loop_equal compares (for tests)."""
        return (self.loaded, self.rate_hz, int(self.phase), self.flags, int(self.mode), self.attempt, int(self.stop_reason),
                self.starting, self.tick, self.overruns, self.missed_in_a_row, self.phase_ticks, self.settled_ticks,
                self.tracked, self.u1, self.u2, self.applied_um_s, self.last_x, self.last_alpha, tuple(self.estimate),
                tuple(self.tracking), self.setpoint_q, self.link_grace_ms, self.encoder_sign)


def _not_negative(bits: int) -> bool:
    return not negative(bits)
