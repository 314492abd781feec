/*
 * The LM3S6965 evaluation board port: registers from the LM3S6965 data sheet and the
 * ARMv7-M architecture manual (no CMSIS). See board.h. Every register access goes
 * through rig_mmio.h, so firmware/tests/test_port_lm3s.c runs this file's logic against
 * a fake register file.
 */
#include "board.h"

#include <string.h>

#include "rig_cpu.h"
#include "rig_looptime.h"
#include "rig_mmio.h"

/* system control */
#define SYSCTL_RIS 0x400FE050u
#define SYSCTL_RESC 0x400FE05Cu
#define SYSCTL_RCC 0x400FE060u
#define SYSCTL_RCGC0 0x400FE100u
#define SYSCTL_RCGC1 0x400FE104u
#define SYSCTL_RCGC2 0x400FE108u
#define RCC_MOSCDIS (1u << 0)
#define RCC_OSCSRC_MASK (3u << 4)
#define RCC_XTAL_MASK (0xFu << 6)
#define RCC_XTAL_8MHZ (0xEu << 6)
#define RCC_BYPASS (1u << 11)
#define RCC_PWRDN (1u << 13)
#define RCC_USESYSDIV (1u << 22)
#define RCC_SYSDIV_MASK (0xFu << 23)
#define RIS_PLLLRIS (1u << 6)
#define RESC_EXT (1u << 0)
#define RESC_POR (1u << 1)
#define RESC_BOR (1u << 2)
#define RESC_WDT (1u << 3)
#define RESC_SW (1u << 4)
#define RCGC0_WDT (1u << 3)
#define RCGC2_GPIOA (1u << 0)
#define RCGC2_GPIOB (1u << 1)
#define RCGC2_GPIOD (1u << 3)

/* 200 MHz PLL / (SYSDIV + 1) = 50 MHz */
#define PLL_HZ 200000000u
#define SYSDIV (PLL_HZ / BOARD_CPU_HZ - 1u)
_Static_assert(PLL_HZ % BOARD_CPU_HZ == 0u && SYSDIV >= 3u && SYSDIV <= 15u,
               "BOARD_CPU_HZ must be 200 MHz / n, n = 4..16 (RCC SYSDIV)");
_Static_assert(BOARD_CRYSTAL_HZ == 8000000u, "RCC_XTAL_8MHZ is the 8 MHz crystal's code");

/* GPIO */
#define GPIO_DATA(port, pins) ((port) + ((pins) << 2)) /* masked access: only `pins` change */
#define GPIO_DIR(port) ((port) + 0x400u)
#define GPIO_AFSEL(port) ((port) + 0x420u)
#define GPIO_DEN(port) ((port) + 0x51Cu)
#define GPIOA 0x40004000u
#define GPIOD 0x40007000u

/* UARTs */
#define UART0 0x4000C000u
#define UART1 0x4000D000u
#define UART_DR(u) ((u) + 0x000u)
#define UART_FR(u) ((u) + 0x018u)
#define UART_IBRD(u) ((u) + 0x024u)
#define UART_FBRD(u) ((u) + 0x028u)
#define UART_LCRH(u) ((u) + 0x02Cu)
#define UART_CTL(u) ((u) + 0x030u)
#define UART_IFLS(u) ((u) + 0x034u)
#define UART_IM(u) ((u) + 0x038u)
#define UART_MIS(u) ((u) + 0x040u)
#define UART_ICR(u) ((u) + 0x044u)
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
#define DR_ERRORS 0xF00u /* overrun, break, parity, framing */
#define DR_OE (1u << 11)

/* baud divisor in 1/64ths: 64 * CPU / (16 * baud), rounded */
#define UART_BRD_X64 ((4u * BOARD_CPU_HZ + BOARD_UART_BAUD / 2u) / BOARD_UART_BAUD)
_Static_assert(UART_BRD_X64 / 64u >= 1u && UART_BRD_X64 / 64u <= 0xFFFFu, "UART divisor out of the IBRD range");
_Static_assert((UART_BRD_X64 * BOARD_UART_BAUD) / 4u >= BOARD_CPU_HZ - BOARD_CPU_HZ / 100u
                   && (UART_BRD_X64 * BOARD_UART_BAUD) / 4u <= BOARD_CPU_HZ + BOARD_CPU_HZ / 100u,
               "the baud rate is more than 1 % off at this clock");

/* core peripherals */
#define SYST_CSR 0xE000E010u
#define SYST_RVR 0xE000E014u
#define SYST_CVR 0xE000E018u
#define NVIC_ISER0 0xE000E100u
#define NVIC_ICER0 0xE000E180u
#define SCB_ICSR 0xE000ED04u
#define SCB_AIRCR 0xE000ED0Cu
#define ICSR_PENDSTSET (1u << 26)
#define AIRCR_SYSRESETREQ 0x05FA0004u
#define UART0_IRQ 5u
#define WATCHDOG_IRQ 18u
#define TIMER0A_IRQ 19u

/* watchdog 0 */
#define WDT 0x40000000u
#define WDT_LOAD (WDT + 0x000u)
#define WDT_CTL (WDT + 0x008u)
#define WDT_ICR (WDT + 0x00Cu)
#define WDT_LOCK (WDT + 0xC00u)
#define WDT_UNLOCK 0x1ACCE551u
#define WDT_CTL_INTEN (1u << 0)
#define WDT_CTL_RESEN (1u << 1)
#define WDT_LOAD_CYCLES ((uint64_t)BOARD_CPU_HZ / 1000u * BOARD_WATCHDOG_WARN_MS)
_Static_assert(WDT_LOAD_CYCLES >= 1u && WDT_LOAD_CYCLES <= 0xFFFFFFFFu, "the watchdog load must fit 32 bits");

/*
 * The microsecond clock is SysTick, wrapping every 2^18 us (262 ms): the interrupt
 * counts wraps, the counter gives the time inside one. A clock that counted 1 ms
 * interrupts would lose time whenever two ticks fell due before one was taken (under
 * QEMU on a busy host that is most of them); one wrap in 262 ms is never missed. The
 * main loop's wake-up is a separate timer (Timer0A), one-shot, armed before each sleep
 * for the moment the device next wants to run (rig_device_poll's answer), so that the
 * main loop runs at the grid points where telemetry falls due (PROTOCOL.md 5.7); a
 * periodic timer would drift from the clock's grid (QEMU's counts one cycle short per
 * period: 20 ns per millisecond). Its late interrupts cost nothing but a late poll.
 */
#define WRAP_US (1u << 18)
#define CYCLES_PER_US (BOARD_CPU_HZ / 1000000u)
#define SYSTICK_RELOAD (WRAP_US * CYCLES_PER_US - 1u)
_Static_assert(BOARD_CPU_HZ % 1000000u == 0u, "the microsecond clock needs a whole number of cycles per us");
_Static_assert((uint64_t)WRAP_US * CYCLES_PER_US - 1u <= 0xFFFFFFu, "SysTick's reload is 24 bits: WRAP_US too long");
_Static_assert((uint64_t)RIG_INPUT_PERIOD_US * CYCLES_PER_US <= 0xFFFFFFFFu, "the wake-up timer's load is 32 bits");

#define TIMER0 0x40030000u
#define TIMER_CFG (TIMER0 + 0x000u)
#define TIMER_TAMR (TIMER0 + 0x004u)
#define TIMER_CTL (TIMER0 + 0x00Cu)
#define TIMER_IMR (TIMER0 + 0x018u)
#define TIMER_ICR (TIMER0 + 0x024u)
#define TIMER_TAILR (TIMER0 + 0x028u)

__attribute__((section(".noinit"))) volatile rig_reset_record board_reset_record;

static rig_board_diagnostics diagnostics; /* reset cause and count, filled at boot */
static rig_looptime looptime;

/* -- the safe state ------------------------------------------------------------------ */

void board_safe_outputs(void)
{
    /* the port's clock first (a gated port faults on access); the pins become outputs
     * with the data latch at its reset value, 0: enable low (as the pull-down held it),
     * quick stop and clamp low; then the quick stop is raised (the data register does
     * not keep writes to pins that are still inputs) */
    rig_mmio_set(SYSCTL_RCGC2, RCGC2_GPIOB);
    (void)rig_mmio_read(SYSCTL_RCGC2); /* the data sheet's delay after a clock is enabled */
    rig_mmio_set(GPIO_DEN(BOARD_GPIOB), BOARD_SAFETY_PINS);
    rig_mmio_set(GPIO_DIR(BOARD_GPIOB), BOARD_SAFETY_PINS);
    rig_mmio_write(GPIO_DATA(BOARD_GPIOB, BOARD_SAFETY_PINS), BOARD_PIN_QUICK_STOP);
}

static void drive_off(void)
{
    rig_mmio_write(GPIO_DATA(BOARD_GPIOB, BOARD_PIN_ENABLE), 0u);
    rig_mmio_write(GPIO_DATA(BOARD_GPIOB, BOARD_PIN_QUICK_STOP), BOARD_PIN_QUICK_STOP);
    rig_cpu_barrier();
}

void board_fault_stop(uint32_t exception)
{
    drive_off(); /* before anything else: the pins are the only thing that must happen */
    rig_reset_note_fault(&board_reset_record, exception);
    if (!(rig_mmio_read(WDT_CTL) & WDT_CTL_RESEN)) {
        rig_mmio_write(SCB_AIRCR, AIRCR_SYSRESETREQ); /* no watchdog yet (a fault during start-up) */
    }
    board_wait_for_reset();
}

/* The watchdog's first time-out: the main loop has not fed it for 50 ms. Stop the drive
 * now and note why; the reset follows at the second time-out unless the loop feeds it. */
void board_watchdog_handler(void)
{
    drive_off();
    rig_reset_note_watchdog(&board_reset_record);
    rig_mmio_write(NVIC_ICER0, 1u << WATCHDOG_IRQ); /* not again: it stays pending until the reset */
}

static void start_watchdog(void)
{
    rig_mmio_set(SYSCTL_RCGC0, RCGC0_WDT);
    (void)rig_mmio_read(SYSCTL_RCGC0);
    rig_mmio_write(WDT_LOCK, WDT_UNLOCK);
    rig_mmio_write(WDT_LOAD, (uint32_t)WDT_LOAD_CYCLES);
    rig_mmio_write(WDT_CTL, WDT_CTL_INTEN | WDT_CTL_RESEN); /* once INTEN is set the control is fixed */
    rig_mmio_write(WDT_LOCK, 0u);
    rig_mmio_write(NVIC_ISER0, 1u << WATCHDOG_IRQ);
}

static void feed_watchdog(void)
{
    rig_mmio_write(WDT_LOCK, WDT_UNLOCK);
    rig_mmio_write(WDT_ICR, 1u); /* clears the first time-out and reloads */
    rig_mmio_write(WDT_LOCK, 0u);
}

static uint8_t hardware_reset_cause(void)
{
    uint32_t resc = rig_mmio_read(SYSCTL_RESC);
    rig_mmio_write(SYSCTL_RESC, 0u); /* the next reset shows only its own cause */
    if (resc & RESC_POR) {
        return RIG_RESET_POWER_ON;
    }
    if (resc & RESC_BOR) {
        return RIG_RESET_BROWN_OUT;
    }
    if (resc & RESC_WDT) {
        return RIG_RESET_MCU_WATCHDOG;
    }
    if (resc & RESC_SW) {
        return RIG_RESET_SOFTWARE;
    }
    return (resc & RESC_EXT) ? (uint8_t)RIG_RESET_PIN : (uint8_t)RIG_RESET_UNKNOWN;
}

/* -- clock ------------------------------------------------------------------------- */

static volatile uint32_t wraps;

void board_systick_handler(void)
{
    wraps = wraps + 1u;
}

void board_timer0a_handler(void)
{
    rig_mmio_write(TIMER_ICR, 1u); /* a wake-up only: the main loop polls after any interrupt */
}

/* Cycles since SysTick started (64 bits), from the wrap count and the counter. */
uint64_t board_cycles(void)
{
    uint32_t primask = rig_cpu_irq_save();
    uint64_t wrapped = wraps;
    uint32_t count = rig_mmio_read(SYST_CVR);
    if (rig_mmio_read(SCB_ICSR) & ICSR_PENDSTSET) { /* wrapped, its interrupt not yet taken */
        wrapped++;
        count = rig_mmio_read(SYST_CVR);
    }
    rig_cpu_irq_restore(primask);
    return wrapped * (SYSTICK_RELOAD + 1u) + (SYSTICK_RELOAD - count);
}

uint64_t board_now_us(void)
{
    return board_cycles() / CYCLES_PER_US;
}

/* The data sheet's sequence: bypass the PLL, pick the crystal, power the PLL up, set the
 * divider, wait for the lock (bounded), then switch over. Returns false if it never locked. */
static bool start_pll(void)
{
    uint32_t rcc = rig_mmio_read(SYSCTL_RCC);
    rcc |= RCC_BYPASS;
    rcc &= ~RCC_USESYSDIV;
    rig_mmio_write(SYSCTL_RCC, rcc);
    rcc &= ~(RCC_XTAL_MASK | RCC_OSCSRC_MASK | RCC_MOSCDIS | RCC_PWRDN);
    rcc |= RCC_XTAL_8MHZ;
    rig_mmio_write(SYSCTL_RCC, rcc);
    rcc = (rcc & ~RCC_SYSDIV_MASK) | (SYSDIV << 23) | RCC_USESYSDIV;
    rig_mmio_write(SYSCTL_RCC, rcc);
    if (!rig_mmio_wait(SYSCTL_RIS, RIS_PLLLRIS, RIS_PLLLRIS, BOARD_PLL_LOCK_TRIES)) {
        return false;
    }
    rig_mmio_write(SYSCTL_RCC, rcc & ~RCC_BYPASS);
    return true;
}

static void start_clocks(void)
{
    rig_mmio_write(SYST_RVR, SYSTICK_RELOAD);
    rig_mmio_write(SYST_CVR, 0u);
    rig_mmio_write(SYST_CSR, 7u); /* processor clock, interrupt, enable */

    rig_mmio_set(SYSCTL_RCGC1, 1u << 16); /* Timer0 */
    (void)rig_mmio_read(SYSCTL_RCGC1);
    rig_mmio_write(TIMER_CTL, 0u);
    rig_mmio_write(TIMER_CFG, 0u);  /* 32-bit */
    rig_mmio_write(TIMER_TAMR, 1u); /* one-shot */
    rig_mmio_write(TIMER_IMR, 1u);  /* time-out interrupt */
}

void board_wake_at(uint64_t deadline_us)
{
    uint64_t now = board_now_us();
    uint64_t wait_us = deadline_us > now ? deadline_us - now : 1u;
    if (wait_us > RIG_INPUT_PERIOD_US) {
        wait_us = RIG_INPUT_PERIOD_US;
    }
    rig_mmio_write(TIMER_CTL, 0u);
    rig_mmio_write(TIMER_ICR, 1u);
    /* a whole number of cycles, never early (the hardware counts the load plus one) */
    rig_mmio_write(TIMER_TAILR, (uint32_t)(wait_us * CYCLES_PER_US));
    rig_mmio_write(TIMER_CTL, 1u);
}

/* -- UART ------------------------------------------------------------------------ */

rig_ring board_rx;
static uint32_t uart_errors;   /* framing, parity, break */
static uint32_t uart_overruns; /* bytes the FIFO had no room for (flagged on the next one) */

#define TX_QUEUE 1024u /* whole frames wait here for the UART's 16-byte FIFO */
_Static_assert((TX_QUEUE & (TX_QUEUE - 1u)) == 0u && TX_QUEUE >= 4u * RIG_MAX_FRAME,
               "the transmit queue: a power of two with room for a few whole frames");
static uint8_t tx_queue[TX_QUEUE];
static uint32_t tx_head, tx_tail; /* main loop only */

static void uart_init(uint32_t uart)
{
    rig_mmio_write(UART_CTL(uart), 0u);
    rig_mmio_write(UART_IBRD(uart), UART_BRD_X64 / 64u);
    rig_mmio_write(UART_FBRD(uart), UART_BRD_X64 % 64u);
    rig_mmio_write(UART_LCRH(uart), LCRH_WLEN_8 | LCRH_FEN);
    rig_mmio_write(UART_CTL(uart), CTL_UARTEN | CTL_TXE | CTL_RXE);
}

/* Drain the receive FIFO into the queue (a frame with a line error fails its CRC). */
/* From the UART's FIFO into the receive queue while the queue has room. With the queue
 * full the bytes stay in the FIFO and the receive interrupts are masked until the main
 * loop has taken some (board_uart_service unmasks them): a byte is lost, if at all, in
 * the FIFO, and the UART flags the next one with an overrun error (counted in
 * rx_overruns; framing, parity and break errors in uart_errors). */
static void uart_drain(void)
{
    for (unsigned i = 0; i < 32u && !(rig_mmio_read(UART_FR(UART0)) & FR_RXFE); i++) {
        if (rig_ring_full(&board_rx)) {
            rig_mmio_clear(UART_IM(UART0), IM_RXIM | IM_RTIM);
            return;
        }
        uint32_t data = rig_mmio_read(UART_DR(UART0));
        if (data & DR_OE) {
            uart_overruns++;
        }
        if (data & (DR_ERRORS & ~DR_OE)) {
            uart_errors++;
        }
        rig_ring_push(&board_rx, (uint8_t)data);
    }
}

void board_uart0_handler(void)
{
    uint32_t pending = rig_mmio_read(UART_MIS(UART0));
    uart_drain();
    if (pending & IM_TXIM) {
        rig_mmio_clear(UART_IM(UART0), IM_TXIM); /* only a wake-up: the main loop refills the FIFO */
    }
    rig_mmio_write(UART_ICR(UART0), IM_RXIM | IM_RTIM | IM_TXIM);
}

void board_uart_service(void)
{
    /* what the receive interrupt has not taken yet: a FIFO that filled before its
     * interrupt was enabled (bytes arriving during start-up) raises none on QEMU's UART */
    uint32_t primask = rig_cpu_irq_save();
    uart_drain();
    if (!rig_ring_full(&board_rx)) {
        rig_mmio_set(UART_IM(UART0), IM_RXIM | IM_RTIM); /* room again: let the interrupt take bytes */
    }
    rig_cpu_irq_restore(primask);
    while (tx_tail != tx_head && !(rig_mmio_read(UART_FR(UART0)) & FR_TXFF)) {
        rig_mmio_write(UART_DR(UART0), tx_queue[tx_tail % TX_QUEUE]);
        tx_tail++;
    }
    if (tx_tail != tx_head) {
        rig_mmio_set(UART_IM(UART0), IM_TXIM); /* wake when the FIFO drains */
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
    if (rig_mmio_read(UART_FR(UART1)) & FR_RXFE) {
        return -1;
    }
    return (int)(rig_mmio_read(UART_DR(UART1)) & 0xFFu);
}

void board_panel_write(const uint8_t *bytes, size_t length)
{
    for (size_t i = 0; i < length; i++) {
        for (unsigned spins = 0; rig_mmio_read(UART_FR(UART1)) & FR_TXFF; spins++) {
            if (spins > 1000000u) {
                return; /* a panel line that never drains: give up the frame, never the main loop */
            }
        }
        rig_mmio_write(UART_DR(UART1), bytes[i]);
    }
}

void board_wait_for_interrupt(void)
{
    /* interrupts off while deciding, so one arriving in between still wakes the WFI */
    uint32_t primask = rig_cpu_irq_save();
    if (rig_ring_empty(&board_rx) && (rig_mmio_read(UART_FR(UART1)) & FR_RXFE)) {
        rig_cpu_wait_for_interrupt();
    }
    rig_cpu_irq_restore(primask);
}

void board_pass_begin(void)
{
    rig_looptime_begin(&looptime, board_cycles());
}

void board_pass_ticked(void)
{
    rig_looptime_ticked(&looptime);
}

void board_pass_end(void)
{
    rig_looptime_end(&looptime, board_cycles());
    feed_watchdog();
}

void board_init(void)
{
    rig_reset_boot(&board_reset_record, hardware_reset_cause(), &diagnostics);
    if (!start_pll()) {
        board_fault_stop(RIG_RESET_EXCEPTION_WAIT); /* the drive is off; reset and try again */
    }
    start_clocks();
    start_watchdog();
    rig_mmio_set(SYSCTL_RCGC1, 3u);                         /* UART0, UART1 */
    rig_mmio_set(SYSCTL_RCGC2, RCGC2_GPIOA | RCGC2_GPIOD); /* their pins */
    (void)rig_mmio_read(SYSCTL_RCGC2);
    rig_mmio_set(GPIO_AFSEL(GPIOA), 3u); /* PA0/PA1: U0Rx/U0Tx */
    rig_mmio_set(GPIO_DEN(GPIOA), 3u);
    rig_mmio_set(GPIO_AFSEL(GPIOD), 0xCu); /* PD2/PD3: U1Rx/U1Tx */
    rig_mmio_set(GPIO_DEN(GPIOD), 0xCu);
    uart_init(UART0);
    uart_init(UART1);
    rig_mmio_write(UART_IFLS(UART0), 0u); /* receive interrupt at 1/8 full, and on the receive timeout */
    rig_mmio_write(UART_IM(UART0), IM_RXIM | IM_RTIM);
    rig_mmio_write(NVIC_ISER0, (1u << UART0_IRQ) | (1u << TIMER0A_IRQ));
}

/* -- the rig HAL: the outputs are the safety lines; no sensors are wired on this board
 * (its image runs the stand-in plant, which replaces them: firmware/standin/) --------- */

static uint64_t hal_now_us(void *ctx)
{
    (void)ctx;
    return board_now_us();
}

static void hal_read_sensors(void *ctx, rig_sensors *out)
{
    (void)ctx;
    out->time_us = board_now_us();
    out->encoder_counts = 0;
    out->cart_position_um = 0;
    out->cart_velocity_um_s = RIG_VELOCITY_NONE;
}

static bool hal_false(void *ctx)
{
    (void)ctx;
    return false;
}

static bool hal_true(void *ctx)
{
    (void)ctx;
    return true;
}

static bool hal_set_drive_velocity(void *ctx, int32_t velocity_um_s)
{
    (void)ctx;
    (void)velocity_um_s; /* no drive wired: a port writes its DAC or step generator here */
    return true;
}

static bool hal_set_quick_stop(void *ctx, bool stop)
{
    (void)ctx;
    rig_mmio_write(GPIO_DATA(BOARD_GPIOB, BOARD_PIN_QUICK_STOP), stop ? BOARD_PIN_QUICK_STOP : 0u);
    return true;
}

static bool hal_set_clamp(void *ctx, bool clamped)
{
    (void)ctx;
    rig_mmio_write(GPIO_DATA(BOARD_GPIOB, BOARD_PIN_CLAMP), clamped ? BOARD_PIN_CLAMP : 0u);
    return true;
}

static bool hal_set_drive_enable(void *ctx, bool enabled)
{
    (void)ctx;
    rig_mmio_write(GPIO_DATA(BOARD_GPIOB, BOARD_PIN_ENABLE), enabled ? BOARD_PIN_ENABLE : 0u);
    return true;
}

static void hal_board_diagnostics(void *ctx, rig_board_diagnostics *out)
{
    (void)ctx;
    *out = diagnostics;
    out->uart_errors = uart_errors;
    out->rx_overruns = rig_ring_overruns(&board_rx) + uart_overruns;
    out->worst_loop_cycles = looptime.worst_cycles;
    out->worst_loop_us = looptime.worst_cycles / CYCLES_PER_US;
    out->worst_tick_cycles = looptime.worst_tick_cycles;
    out->worst_tick_us = looptime.worst_tick_cycles / CYCLES_PER_US;
}

const rig_hal board_hal = {
    .ctx = NULL,
    .now_us = hal_now_us,
    .read_sensors = hal_read_sensors,
    .encoder_error = hal_false,
    .estop_pressed = hal_false,
    .end_switch_min = hal_false,
    .end_switch_max = hal_false,
    .drive_ready = hal_true,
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
    .firmware_id = "rig-fw lm3s 2",
    .counts_per_turn = 4096,
    .travel_min_um = -400000,
    .travel_max_um = 400000,
    .max_velocity_um_s = 1500000,
    .watchdog_ms = 100,
    .rate_count = 4,
    .rates_hz = {100, 200, 500, 1000},
    /* the balance loop on the device; its tick source is this board's timer (the main loop wakes
       at rig_device_poll's next deadline, a tick's grid point among them) */
    .loop_rate_count = 3,
    .loop_rates_hz = {500, 1000, 2000},
    .max_link_grace_ms = 500,
    .features = RIG_FEATURE_DRIVE_ENABLE | RIG_FEATURE_MCU_WATCHDOG | RIG_FEATURE_CLAMP,
    .stop_hold_ms = RIG_DEFAULT_STOP_HOLD_MS,
    .sample_window_us = 200,
    .output_refresh_ms = 0,
};
