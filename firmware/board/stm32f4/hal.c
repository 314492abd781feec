/*
 * The rig HAL of the STM32F4 port: the pendulum encoder (TIM2 encoder mode), the drive
 * (step/dir with a ramp, or analog velocity through the DAC), the safety lines, the
 * inputs (drive ready, encoder error, e-stop and end switches, the switches also latched
 * by EXTI on both edges). See board.h for the pins; firmware/docs/ explains each part.
 * This is the file a lab adapts to its cart.
 */
#include <string.h>

#include "board.h"
#include "rig_cpu.h"
#include "rig_mmio.h"
#include "stm32f4_regs.h"

#if defined(BOARD_DRIVE_ANALOG) && BOARD_DRIVE_ANALOG
#define DRIVE_STEPDIR 0
#else
#define DRIVE_STEPDIR 1
#endif

/* step/dir: the step period in TIM3 ticks at full speed must be at least 2 (a pulse) */
#define STEP_PSC (BOARD_TIM_APB1_HZ / BOARD_STEP_TICK_HZ - 1u)
_Static_assert(BOARD_TIM_APB1_HZ % BOARD_STEP_TICK_HZ == 0u && STEP_PSC <= 0xFFFFu, "TIM3's prescaler");
_Static_assert((uint64_t)BOARD_STEP_TICK_HZ * 1000000u / ((uint64_t)BOARD_MAX_VELOCITY_UM_S * BOARD_STEPS_PER_M) >= 2u,
               "the fastest step rate needs at least 2 timer ticks per step: lower BOARD_STEPS_PER_M or the tick");
#define STEP_SLOWEST_UM_S ((int32_t)((uint64_t)BOARD_STEP_TICK_HZ * 1000000u / (0x10000u * (uint64_t)BOARD_STEPS_PER_M) + 1u))
_Static_assert(BOARD_ANALOG_FULL_SCALE_UM_S >= BOARD_MAX_VELOCITY_UM_S, "the DAC's full scale covers the maximum");

static int32_t wrap_int32(uint32_t u)
{
    return u <= 0x7FFFFFFFu ? (int32_t)u : -(int32_t)(u ^ 0xFFFFFFFFu) - 1;
}

/* -- inputs ------------------------------------------------------------------------------ */

static volatile uint32_t switch_events; /* EXTI lines seen changing since the HAL last read them */

#define EXTI_LINES ((1u << BOARD_PIN_END_MIN) | (1u << BOARD_PIN_END_MAX) | (1u << BOARD_PIN_ESTOP))

void board_exti_handler(void)
{
    uint32_t pending = rig_mmio_read(EXTI_PR) & EXTI_LINES;
    rig_mmio_write(EXTI_PR, pending); /* cleared by writing 1 */
    switch_events |= pending;
}

/* The level now, or an edge since the last read (a press shorter than a poll). */
static bool switch_active(uint32_t pin)
{
    uint32_t primask = rig_cpu_irq_save();
    bool edge = (switch_events & (1u << pin)) != 0u;
    switch_events &= ~(1u << pin);
    rig_cpu_irq_restore(primask);
    return edge || (rig_mmio_read(GPIO_IDR(GPIOC)) & (1u << pin)) != 0u;
}

static bool hal_estop_pressed(void *ctx)
{
    (void)ctx;
    return switch_active(BOARD_PIN_ESTOP);
}

static bool hal_end_switch_min(void *ctx)
{
    (void)ctx;
    return switch_active(BOARD_PIN_END_MIN);
}

static bool hal_end_switch_max(void *ctx)
{
    (void)ctx;
    return switch_active(BOARD_PIN_END_MAX);
}

static bool hal_drive_ready(void *ctx)
{
    (void)ctx;
    return (rig_mmio_read(GPIO_IDR(GPIOB)) & (1u << BOARD_PIN_READY)) == 0u; /* low = ready */
}

static bool hal_encoder_error(void *ctx)
{
    (void)ctx;
    return (rig_mmio_read(GPIO_IDR(GPIOB)) & (1u << BOARD_PIN_ENCODER_ERROR)) != 0u;
}

/* -- the drive -------------------------------------------------------------------------- */

static struct {
    int32_t target_um_s;  /* what the core asked for */
    int32_t actual_um_s;  /* step/dir: the ramp's present velocity; analog: what the DAC says */
    bool quick_stop;
    uint64_t serviced_us;
    int64_t steps;        /* step/dir: steps issued, + towards +x; analog: the cart encoder's counts */
    uint16_t counted;     /* TIM4's count at the last read */
    int32_t direction;    /* step/dir: the direction pin's present sign, +1 or -1 */
} drive;

uint32_t board_step_prescaler(void)
{
    return STEP_PSC;
}

/* TIM4's new counts since the last read: steps (step/dir) or cart encoder counts (analog). */
static void count_cart(void)
{
    uint16_t now = (uint16_t)rig_mmio_read(TIM_CNT(TIM4));
    uint16_t delta = (uint16_t)(now - drive.counted);
    drive.counted = now;
#if DRIVE_STEPDIR
    drive.steps += drive.direction * (int32_t)delta;
#else
    drive.steps += (int16_t)delta; /* an encoder counts both ways */
#endif
}

#if DRIVE_STEPDIR
/* Program the step output for `velocity` (um/s): direction pin, period, half-period pulse. */
static void step_output(int32_t velocity)
{
    uint32_t speed = (uint32_t)(velocity < 0 ? -(int64_t)velocity : velocity);
    if (speed < (uint32_t)STEP_SLOWEST_UM_S) {
        rig_mmio_write(TIM_CR1(TIM3), 0u); /* slower than one step per 65536 ticks: stopped */
        return;
    }
    int32_t direction = velocity < 0 ? -1 : 1;
    if (direction != drive.direction) {
        count_cart(); /* the steps so far belong to the old direction */
        drive.direction = direction;
        rig_mmio_write(GPIO_BSRR(GPIOA), direction > 0 ? GPIO_BSRR_SET(7u) : GPIO_BSRR_RESET(7u));
    }
    uint32_t period = (uint32_t)((uint64_t)BOARD_STEP_TICK_HZ * 1000000u / ((uint64_t)speed * BOARD_STEPS_PER_M));
    rig_mmio_write(TIM_ARR(TIM3), period - 1u);
    rig_mmio_write(TIM_CCR1(TIM3), period / 2u);
    rig_mmio_write(TIM_CR1(TIM3), TIM_CR1_ARPE | TIM_CR1_CEN);
}
#endif

void board_hal_service(uint64_t now_us)
{
    count_cart();
#if DRIVE_STEPDIR
    uint64_t dt = now_us - drive.serviced_us;
    drive.serviced_us = now_us;
    int32_t target = drive.quick_stop ? 0 : drive.target_um_s;
    uint64_t accel = drive.quick_stop ? BOARD_STEP_STOP_UM_S2 : BOARD_STEP_ACCEL_UM_S2;
    uint64_t step64 = accel * (dt > 1000000u ? 1000000u : dt) / 1000000u;
    int32_t step = step64 > 0x7FFFFFFFu ? 0x7FFFFFFF : (int32_t)step64;
    /* towards the target, through zero before a reversal (the direction pin changes at rest) */
    int32_t goal = ((int64_t)target * drive.actual_um_s < 0) ? 0 : target;
    if (drive.actual_um_s < goal) {
        drive.actual_um_s = goal - drive.actual_um_s > step ? drive.actual_um_s + step : goal;
    } else if (drive.actual_um_s > goal) {
        drive.actual_um_s = drive.actual_um_s - goal > step ? drive.actual_um_s - step : goal;
    }
    step_output(drive.actual_um_s);
#else
    drive.serviced_us = now_us;
#endif
}

static bool hal_set_drive_velocity(void *ctx, int32_t velocity_um_s)
{
    (void)ctx;
    drive.target_um_s = velocity_um_s;
#if !DRIVE_STEPDIR
    if (!drive.quick_stop) {
        int32_t code = 2048 + (int32_t)((int64_t)velocity_um_s * 2047 / BOARD_ANALOG_FULL_SCALE_UM_S);
        code = code < 0 ? 0 : code > 4095 ? 4095 : code;
        rig_mmio_write(DAC_DHR12R1, (uint32_t)code);
        drive.actual_um_s = velocity_um_s;
    }
#endif
    return true; /* a timer and a DAC cannot refuse a write; a CAN or SPI drive would say so here */
}

static bool hal_set_quick_stop(void *ctx, bool stop)
{
    (void)ctx;
    rig_mmio_write(GPIO_BSRR(GPIOB), stop ? GPIO_BSRR_SET(BOARD_PIN_QUICK_STOP) : GPIO_BSRR_RESET(BOARD_PIN_QUICK_STOP));
    drive.quick_stop = stop;
#if !DRIVE_STEPDIR
    if (stop) {
        rig_mmio_write(DAC_DHR12R1, 2048u); /* 0 V: the drive's own quick stop does the rest */
        drive.actual_um_s = 0;
    }
#endif
    return true;
}

static bool hal_set_clamp(void *ctx, bool clamped)
{
    (void)ctx;
    rig_mmio_write(GPIO_BSRR(GPIOB), clamped ? GPIO_BSRR_SET(BOARD_PIN_CLAMP) : GPIO_BSRR_RESET(BOARD_PIN_CLAMP));
    return true;
}

static bool hal_set_drive_enable(void *ctx, bool enabled)
{
    (void)ctx;
    rig_mmio_write(GPIO_BSRR(GPIOB), enabled ? GPIO_BSRR_SET(BOARD_PIN_ENABLE) : GPIO_BSRR_RESET(BOARD_PIN_ENABLE));
    return true;
}

/* -- sensors ----------------------------------------------------------------------------- */

static uint64_t hal_now_us(void *ctx)
{
    (void)ctx;
    return board_now_us();
}

static void hal_read_sensors(void *ctx, rig_sensors *out)
{
    (void)ctx;
    out->time_us = board_now_us();
    out->encoder_counts = wrap_int32(rig_mmio_read(TIM_CNT(TIM2)));
    count_cart();
#if DRIVE_STEPDIR
    out->cart_position_um = (int32_t)(drive.steps * 1000000 / (int64_t)BOARD_STEPS_PER_M);
    out->cart_velocity_um_s = drive.actual_um_s; /* the step rate issued: exact while no step is lost */
#else
    out->cart_position_um = (int32_t)(drive.steps * 1000000 / (int64_t)BOARD_CART_COUNTS_PER_M);
    out->cart_velocity_um_s = RIG_VELOCITY_NONE;
#endif
}

static void hal_board_diagnostics(void *ctx, rig_board_diagnostics *out)
{
    (void)ctx;
    board_diagnostics(out);
}

/* -- start-up ----------------------------------------------------------------------------- */

static void pin_mode(uint32_t port, uint32_t pin, uint32_t mode)
{
    rig_mmio_field(GPIO_MODER(port), 0x3u << (2u * pin), mode << (2u * pin));
}

static void pin_pull_up(uint32_t port, uint32_t pin)
{
    rig_mmio_field(GPIO_PUPDR(port), 0x3u << (2u * pin), GPIO_PULL_UP << (2u * pin));
}

static void pin_af(uint32_t port, uint32_t pin, uint32_t af)
{
    pin_mode(port, pin, GPIO_MODE_AF);
    uint32_t afr = pin < 8u ? GPIO_AFRL(port) : GPIO_AFRH(port);
    rig_mmio_field(afr, 0xFu << (4u * (pin % 8u)), af << (4u * (pin % 8u)));
}

static void encoder_mode(uint32_t timer, uint32_t top)
{
    rig_mmio_write(TIM_CR1(timer), 0u);
    rig_mmio_write(TIM_CCMR1(timer), TIM_CCMR1_CC1S_TI1 | TIM_CCMR1_CC2S_TI2 | TIM_CCMR1_IC1F_N8 | TIM_CCMR1_IC2F_N8);
    rig_mmio_write(TIM_SMCR(timer), TIM_SMCR_SMS_ENCODER3);
    rig_mmio_write(TIM_ARR(timer), top);
    rig_mmio_write(TIM_CNT(timer), 0u);
    rig_mmio_write(TIM_CR1(timer), TIM_CR1_CEN);
}

void board_hal_init(void)
{
    rig_mmio_set(RCC_AHB1ENR, RCC_AHB1ENR_GPIOA | RCC_AHB1ENR_GPIOB | RCC_AHB1ENR_GPIOC);
    rig_mmio_set(RCC_APB1ENR, RCC_APB1ENR_TIM2 | RCC_APB1ENR_TIM3 | RCC_APB1ENR_TIM4 | RCC_APB1ENR_DAC);
    rig_mmio_set(RCC_APB2ENR, RCC_APB2ENR_SYSCFG);
    (void)rig_mmio_read(RCC_APB2ENR);

    /* inputs, pulled up: a cut wire reads not ready, in error, pressed, at the limit */
    pin_mode(GPIOB, BOARD_PIN_READY, GPIO_MODE_INPUT);
    pin_pull_up(GPIOB, BOARD_PIN_READY);
    pin_mode(GPIOB, BOARD_PIN_ENCODER_ERROR, GPIO_MODE_INPUT);
    pin_pull_up(GPIOB, BOARD_PIN_ENCODER_ERROR);
    static const uint32_t switches[] = {BOARD_PIN_END_MIN, BOARD_PIN_END_MAX, BOARD_PIN_ESTOP};
    for (unsigned i = 0; i < 3u; i++) {
        pin_mode(GPIOC, switches[i], GPIO_MODE_INPUT);
        pin_pull_up(GPIOC, switches[i]);
    }
    /* EXTI: both edges of PC0, PC1, PC13 */
    rig_mmio_field(SYSCFG_EXTICR(0), 0xFFu, (SYSCFG_PORT_C << (4u * BOARD_PIN_END_MIN)) | (SYSCFG_PORT_C << (4u * BOARD_PIN_END_MAX)));
    rig_mmio_field(SYSCFG_EXTICR(3), 0xFu << 4, SYSCFG_PORT_C << 4); /* line 13: EXTICR4 bits 7:4 */
    rig_mmio_set(EXTI_RTSR, EXTI_LINES);
    rig_mmio_set(EXTI_FTSR, EXTI_LINES);
    rig_mmio_write(EXTI_PR, EXTI_LINES);
    rig_mmio_set(EXTI_IMR, EXTI_LINES);
    rig_mmio_write(NVIC_ISER(0), (1u << IRQ_EXTI0) | (1u << IRQ_EXTI1));
    rig_mmio_write(NVIC_ISER(IRQ_EXTI15_10 / 32u), 1u << (IRQ_EXTI15_10 % 32u));

    /* the pendulum encoder: TIM2 CH1/CH2 on PA0/PA1 (AF1), 32 bits */
    pin_af(GPIOA, 0u, 1u);
    pin_af(GPIOA, 1u, 1u);
    encoder_mode(TIM2, 0xFFFFFFFFu);

    memset(&drive, 0, sizeof drive);
    drive.direction = 1;
#if DRIVE_STEPDIR
    /* step: TIM3 CH1 on PA6 (AF2), PWM mode 1; dir: PA7; TIM4 counts TIM3's updates */
    pin_af(GPIOA, 6u, 2u);
    pin_mode(GPIOA, 7u, GPIO_MODE_OUTPUT);
    rig_mmio_write(TIM_CR1(TIM3), 0u);
    rig_mmio_write(TIM_PSC(TIM3), STEP_PSC);
    rig_mmio_write(TIM_CCMR1(TIM3), TIM_CCMR1_OC1M_PWM1 | TIM_CCMR1_OC1PE);
    rig_mmio_write(TIM_CCER(TIM3), TIM_CCER_CC1E);
    rig_mmio_write(TIM_CR2(TIM3), TIM_CR2_MMS_UPDATE);
    rig_mmio_write(TIM_CR1(TIM4), 0u);
    rig_mmio_write(TIM_SMCR(TIM4), TIM_SMCR_TS_ITR2 | TIM_SMCR_SMS_EXTERNAL1);
    rig_mmio_write(TIM_ARR(TIM4), 0xFFFFu);
    rig_mmio_write(TIM_CNT(TIM4), 0u);
    rig_mmio_write(TIM_CR1(TIM4), TIM_CR1_CEN);
#else
    /* analog: DAC1 on PA4 at 0 V; the cart's encoder on TIM4 CH1/CH2, PB6/PB7 (AF2) */
    pin_mode(GPIOA, 4u, GPIO_MODE_ANALOG);
    rig_mmio_write(DAC_DHR12R1, 2048u);
    rig_mmio_set(DAC_CR, DAC_CR_EN1);
    pin_af(GPIOB, 6u, 2u);
    pin_af(GPIOB, 7u, 2u);
    encoder_mode(TIM4, 0xFFFFu);
#endif
    drive.counted = (uint16_t)rig_mmio_read(TIM_CNT(TIM4));
    drive.serviced_us = board_now_us();
}

const rig_hal board_hal = {
    .ctx = NULL,
    .now_us = hal_now_us,
    .read_sensors = hal_read_sensors,
    .encoder_error = hal_encoder_error,
    .estop_pressed = hal_estop_pressed,
    .end_switch_min = hal_end_switch_min,
    .end_switch_max = hal_end_switch_max,
    .drive_ready = hal_drive_ready,
    .set_drive_velocity = hal_set_drive_velocity,
    .set_quick_stop = hal_set_quick_stop,
    .set_clamp = hal_set_clamp,
    .set_drive_enable = hal_set_drive_enable,
    .uart_write = board_uart_write,
    .board_diagnostics = hal_board_diagnostics,
    .sim_command = NULL,
    .sim_status = NULL,
};

const rig_device_config board_config = {
    .firmware_id = "rig-fw stm32f4 2",
    .counts_per_turn = BOARD_ENCODER_COUNTS_PER_TURN,
    .travel_min_um = -400000,
    .travel_max_um = 400000,
    .max_velocity_um_s = BOARD_MAX_VELOCITY_UM_S,
    .watchdog_ms = 100,
    .rate_count = 4,
    .rates_hz = {100, 200, 500, 1000},
    /* the balance loop on the device; its tick source is this board's timer (the main loop wakes
       at rig_device_poll's next deadline, a tick's grid point among them) */
    .loop_rate_count = 5,
    .loop_rates_hz = {500, 1000, 2000, 5000, 10000},
    .max_link_grace_ms = 500,
    .features = RIG_FEATURE_DRIVE_ENABLE | RIG_FEATURE_DRIVE_READY | RIG_FEATURE_MCU_WATCHDOG | RIG_FEATURE_END_SWITCHES
                | RIG_FEATURE_ESTOP_INPUT | RIG_FEATURE_ENCODER_ERROR_INPUT | RIG_FEATURE_CLAMP
                | (DRIVE_STEPDIR ? RIG_FEATURE_CART_VELOCITY : 0u),
    .stop_hold_ms = RIG_DEFAULT_STOP_HOLD_MS,
    .sample_window_us = 200,
    .output_refresh_ms = 0,
};
