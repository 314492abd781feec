/*
 * The LM3S6965 evaluation board port: registers from the LM3S6965 data sheet and the
 * ARMv7-M architecture manual (no CMSIS). See board.h; the rig HAL at the end is the
 * part every port writes, here backed by the stand-in plant.
 */
#include "board.h"

#include <string.h>

#include "standin_plant.h"

#define REG(address) (*(volatile uint32_t *)(address))

/* system control */
#define SYSCTL_RIS REG(0x400FE050u)
#define SYSCTL_RCC REG(0x400FE060u)
#define SYSCTL_RCGC1 REG(0x400FE104u)
#define SYSCTL_RCGC2 REG(0x400FE108u)
#define RCC_MOSCDIS (1u << 0)
#define RCC_OSCSRC_MASK (3u << 4)
#define RCC_XTAL_MASK (0xFu << 6)
#define RCC_XTAL_8MHZ (0xEu << 6)
#define RCC_BYPASS (1u << 11)
#define RCC_PWRDN (1u << 13)
#define RCC_USESYSDIV (1u << 22)
#define RCC_SYSDIV_MASK (0xFu << 23)
#define RCC_SYSDIV_50MHZ (3u << 23) /* 200 MHz PLL / 4 */
#define RIS_PLLLRIS (1u << 6)

/* GPIO port A: PA0/PA1 are U0Rx/U0Tx, PD2/PD3 U1Rx/U1Tx */
#define GPIOA_AFSEL REG(0x40004420u)
#define GPIOA_DEN REG(0x4000451Cu)
#define GPIOD_AFSEL REG(0x40007420u)
#define GPIOD_DEN REG(0x4000751Cu)

/* UARTs */
#define UART0 0x4000C000u
#define UART1 0x4000D000u
#define UART_DR(u) REG((u) + 0x000u)
#define UART_FR(u) REG((u) + 0x018u)
#define UART_IBRD(u) REG((u) + 0x024u)
#define UART_FBRD(u) REG((u) + 0x028u)
#define UART_LCRH(u) REG((u) + 0x02Cu)
#define UART_CTL(u) REG((u) + 0x030u)
#define UART_IFLS(u) REG((u) + 0x034u)
#define UART_IM(u) REG((u) + 0x038u)
#define UART_MIS(u) REG((u) + 0x040u)
#define UART_ICR(u) REG((u) + 0x044u)
#define FR_RXFE (1u << 4)
#define FR_TXFF (1u << 5)
#define LCRH_FEN (1u << 4)
#define LCRH_WLEN_8 (3u << 5)
#define CTL_UARTEN (1u << 0)
#define CTL_TXE (1u << 8)
#define CTL_RXE (1u << 9)
#define IM_RXIM (1u << 4)
#define IM_TXIM (1u << 5)
#define IM_RTIM (1u << 6)
#define DR_ERRORS 0xF00u

/* core peripherals */
#define SYST_CSR REG(0xE000E010u)
#define SYST_RVR REG(0xE000E014u)
#define SYST_CVR REG(0xE000E018u)
#define NVIC_ISER0 REG(0xE000E100u)
#define SCB_ICSR REG(0xE000ED04u)
#define ICSR_PENDSTSET (1u << 26)
#define UART0_IRQ 5u

/*
 * The microsecond clock is SysTick, wrapping every 2^18 us (262 ms): the interrupt
 * counts wraps, the counter gives the time inside one. A clock that counted 1 ms
 * interrupts would lose time whenever two ticks fell due before one was taken (under
 * QEMU on a busy host that is most of them); one wrap in 262 ms is never missed. The
 * 1 kHz wake-up for the main loop is a separate timer (Timer0A), whose late or merged
 * interrupts cost nothing but a late poll.
 */
#define WRAP_US (1u << 18)
#define CYCLES_PER_US (BOARD_CPU_HZ / 1000000u)
#define SYSTICK_RELOAD (WRAP_US * CYCLES_PER_US - 1u) /* 13107199 < 2^24 */

#define TIMER0 0x40030000u
#define TIMER_CFG REG(TIMER0 + 0x000u)
#define TIMER_TAMR REG(TIMER0 + 0x004u)
#define TIMER_CTL REG(TIMER0 + 0x00Cu)
#define TIMER_IMR REG(TIMER0 + 0x018u)
#define TIMER_ICR REG(TIMER0 + 0x024u)
#define TIMER_TAILR REG(TIMER0 + 0x028u)
#define TIMER0A_IRQ 19u

static inline uint32_t irq_save(void)
{
    uint32_t primask;
    __asm volatile("mrs %0, primask\n\tcpsid i" : "=r"(primask)::"memory");
    return primask;
}

static inline void irq_restore(uint32_t primask)
{
    __asm volatile("msr primask, %0" ::"r"(primask) : "memory");
}

/* -- clock ------------------------------------------------------------------------- */

static volatile uint32_t wraps;

void board_systick_handler(void)
{
    wraps = wraps + 1u;
}

void board_timer0a_handler(void)
{
    TIMER_ICR = 1u; /* a wake-up only: the main loop polls after any interrupt */
}

uint64_t board_now_us(void)
{
    uint32_t primask = irq_save();
    uint64_t wrapped = wraps;
    uint32_t count = SYST_CVR;
    if (SCB_ICSR & ICSR_PENDSTSET) { /* wrapped, its interrupt not yet taken */
        wrapped++;
        count = SYST_CVR;
    }
    irq_restore(primask);
    return wrapped * WRAP_US + (SYSTICK_RELOAD - count) / CYCLES_PER_US;
}

static void clock_init(void)
{
    /* the data sheet's sequence: bypass the PLL, pick the crystal, power the PLL up,
     * set the divider, wait for the lock, then switch over */
    uint32_t rcc = SYSCTL_RCC;
    rcc |= RCC_BYPASS;
    rcc &= ~RCC_USESYSDIV;
    SYSCTL_RCC = rcc;
    rcc &= ~(RCC_XTAL_MASK | RCC_OSCSRC_MASK | RCC_MOSCDIS | RCC_PWRDN);
    rcc |= RCC_XTAL_8MHZ;
    SYSCTL_RCC = rcc;
    rcc = (rcc & ~RCC_SYSDIV_MASK) | RCC_SYSDIV_50MHZ | RCC_USESYSDIV;
    SYSCTL_RCC = rcc;
    while (!(SYSCTL_RIS & RIS_PLLLRIS)) {
    }
    SYSCTL_RCC = rcc & ~RCC_BYPASS;

    SYST_RVR = SYSTICK_RELOAD;
    SYST_CVR = 0;
    SYST_CSR = 7u; /* processor clock, interrupt, enable */

    SYSCTL_RCGC1 |= 1u << 16; /* Timer0 */
    TIMER_CTL = 0;
    TIMER_CFG = 0;            /* 32-bit */
    TIMER_TAMR = 2u;          /* periodic */
    TIMER_TAILR = BOARD_CPU_HZ / 1000u - 1u;
    TIMER_IMR = 1u;           /* time-out interrupt */
    TIMER_CTL = 1u;           /* enable */
}

/* -- UART ------------------------------------------------------------------------ */

rig_ring board_rx;
static uint32_t uart_errors;

#define TX_QUEUE 1024u /* whole frames wait here for the UART's 16-byte FIFO */
static uint8_t tx_queue[TX_QUEUE];
static uint32_t tx_head, tx_tail; /* main loop only */

static void uart_init(uint32_t uart)
{
    UART_CTL(uart) = 0;
    /* 50 MHz / (16 * 1 Mbaud) = 3.125: IBRD 3, FBRD round(0.125 * 64) = 8 */
    UART_IBRD(uart) = 3u;
    UART_FBRD(uart) = 8u;
    UART_LCRH(uart) = LCRH_WLEN_8 | LCRH_FEN;
    UART_CTL(uart) = CTL_UARTEN | CTL_TXE | CTL_RXE;
}

/* Receive: drain the FIFO into the queue (a frame with a line error fails its CRC). */
void board_uart0_handler(void)
{
    uint32_t pending = UART_MIS(UART0);
    while (!(UART_FR(UART0) & FR_RXFE)) {
        uint32_t data = UART_DR(UART0);
        if (data & DR_ERRORS) {
            uart_errors++;
        }
        rig_ring_push(&board_rx, (uint8_t)data);
    }
    if (pending & IM_TXIM) {
        UART_IM(UART0) &= ~IM_TXIM; /* only a wake-up: the main loop refills the FIFO */
    }
    UART_ICR(UART0) = IM_RXIM | IM_RTIM | IM_TXIM;
}

void board_uart_service(void)
{
    while (tx_tail != tx_head && !(UART_FR(UART0) & FR_TXFF)) {
        UART_DR(UART0) = tx_queue[tx_tail % TX_QUEUE];
        tx_tail++;
    }
    if (tx_tail != tx_head) {
        UART_IM(UART0) |= IM_TXIM; /* wake when the FIFO drains */
    }
}

static bool uart_write(void *ctx, const uint8_t *frame, size_t length)
{
    (void)ctx;
    if (length > TX_QUEUE - (tx_head - tx_tail)) {
        return false; /* dropped whole, never a part: the host sees a seq gap */
    }
    for (size_t i = 0; i < length; i++) {
        tx_queue[tx_head % TX_QUEUE] = frame[i];
        tx_head++;
    }
    board_uart_service();
    return true;
}

int board_panel_read(void)
{
    if (UART_FR(UART1) & FR_RXFE) {
        return -1;
    }
    return (int)(UART_DR(UART1) & 0xFFu);
}

void board_wait_for_interrupt(void)
{
    /* interrupts off while deciding, so one arriving in between still wakes the WFI */
    uint32_t primask = irq_save();
    if (board_rx.head == board_rx.tail && (UART_FR(UART1) & FR_RXFE)) {
        __asm volatile("wfi");
    }
    irq_restore(primask);
}

void board_init(void)
{
    clock_init();
    SYSCTL_RCGC1 |= 3u; /* UART0, UART1 */
    SYSCTL_RCGC2 |= 1u | 8u; /* GPIO A, D */
    GPIOA_AFSEL |= 3u;
    GPIOA_DEN |= 3u;
    GPIOD_AFSEL |= 0xCu;
    GPIOD_DEN |= 0xCu;
    uart_init(UART0);
    uart_init(UART1);
    UART_IFLS(UART0) = 0; /* receive interrupt at 1/8 full, and on the receive timeout */
    UART_IM(UART0) = IM_RXIM | IM_RTIM;
    NVIC_ISER0 = (1u << UART0_IRQ) | (1u << TIMER0A_IRQ);
}

/* -- the rig HAL: this is what a port writes (here on the stand-in plant) ------------ */

static uint64_t hal_now_us(void *ctx)
{
    (void)ctx;
    return board_now_us();
}

static void hal_read_sensors(void *ctx, rig_sensors *out)
{
    (void)ctx;
    out->time_us = board_now_us();
    out->encoder_counts = STANDIN_ENCODER_COUNTS; /* a real port reads its quadrature counter here */
    out->cart_position_um = (int32_t)(standin.position_nm / 1000);
    out->cart_velocity_um_s = (int32_t)(standin.velocity_nm_s / 1000);
}

static bool hal_encoder_error(void *ctx)
{
    (void)ctx;
    return standin.encoder_error;
}

static bool hal_estop_pressed(void *ctx)
{
    (void)ctx;
    return standin.estop;
}

static bool hal_end_switch_min(void *ctx)
{
    (void)ctx;
    return standin.position_nm <= -(int64_t)STANDIN_SWITCH_UM * 1000;
}

static bool hal_end_switch_max(void *ctx)
{
    (void)ctx;
    return standin.position_nm >= (int64_t)STANDIN_SWITCH_UM * 1000;
}

static bool hal_drive_ready(void *ctx)
{
    (void)ctx;
    return true;
}

static bool hal_set_drive_velocity(void *ctx, int32_t velocity_um_s)
{
    (void)ctx;
    standin.command_um_s = velocity_um_s;
    return true;
}

static bool hal_set_quick_stop(void *ctx, bool stop)
{
    (void)ctx;
    standin.quick_stop = stop;
    if (stop) {
        standin.velocity_nm_s = 0; /* the drive's quick stop, at once */
    }
    return true;
}

static bool hal_set_clamp(void *ctx, bool clamped)
{
    (void)ctx;
    standin.clamped = clamped;
    if (clamped) {
        standin.velocity_nm_s = 0;
    }
    return true;
}

static bool hal_set_drive_enable(void *ctx, bool enabled)
{
    (void)ctx;
    standin.enabled = enabled;
    return true;
}

static void hal_board_diagnostics(void *ctx, rig_board_diagnostics *out)
{
    (void)ctx;
    out->reset_cause = RIG_RESET_UNKNOWN;
    out->uart_errors = uart_errors;
    out->rx_overruns = board_rx.overruns;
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
    .uart_write = uart_write,
    .board_diagnostics = hal_board_diagnostics,
    .sim_command = NULL,
    .sim_status = NULL,
};

const rig_device_config board_config = {
    .firmware_id = "rig-fw lm3s 0.1",
    .counts_per_turn = 4096,
    .travel_min_um = -400000,
    .travel_max_um = 400000,
    .max_velocity_um_s = 1500000,
    .watchdog_ms = 100,
    .rate_count = 4,
    .rates_hz = {100, 200, 500, 1000},
    .features = RIG_FEATURE_STAND_IN | RIG_FEATURE_CART_VELOCITY | RIG_FEATURE_DRIVE_ENABLE | RIG_FEATURE_END_SWITCHES
                | RIG_FEATURE_ESTOP_INPUT | RIG_FEATURE_ENCODER_ERROR_INPUT | RIG_FEATURE_CLAMP,
    .stop_hold_ms = RIG_DEFAULT_STOP_HOLD_MS,
    .sample_window_us = 200,
};
