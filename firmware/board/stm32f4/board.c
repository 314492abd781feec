/*
 * The STM32F4 port: clock tree, reset cause, safety lines, fault stop, IWDG, the
 * microsecond clock, the wake-up, the UARTs, the main loop's pass (see board.h).
 * Registers from RM0090 through rig_mmio.h, so that firmware/tests/test_port_stm32f4.c
 * runs this logic against a fake register file: QEMU 7.2's netduinoplus2 stubs RCC,
 * GPIO, IWDG and DMA (they read 0), and its timers' update interrupts re-fire without
 * end, so this port uses no timer interrupt and bounds every wait.
 */
#include "board.h"

#include <string.h>

#include "rig_cpu.h"
#include "rig_looptime.h"
#include "rig_mmio.h"
#include "stm32f4_regs.h"

/* -- the clock tree, checked at compile time (RM0090 6.3.2, 7.3.2) -------------------- */
#define PLL_INPUT_HZ (BOARD_HSE_HZ / BOARD_PLL_M)
#define PLL_VCO_HZ (PLL_INPUT_HZ * BOARD_PLL_N)
_Static_assert(BOARD_HSE_HZ % BOARD_PLL_M == 0u && PLL_INPUT_HZ >= 1000000u && PLL_INPUT_HZ <= 2000000u,
               "the PLL's input must be 1 to 2 MHz");
_Static_assert(PLL_VCO_HZ >= 100000000u && PLL_VCO_HZ <= 432000000u, "the PLL's VCO must run at 100-432 MHz");
_Static_assert(BOARD_PLL_P == 2u || BOARD_PLL_P == 4u || BOARD_PLL_P == 6u || BOARD_PLL_P == 8u, "PLLP is 2, 4, 6 or 8");
_Static_assert(BOARD_CPU_HZ <= 168000000u && PLL_VCO_HZ % BOARD_PLL_P == 0u, "SYSCLK at most 168 MHz (F405/407)");
_Static_assert(PLL_VCO_HZ / BOARD_PLL_Q == 48000000u, "the USB clock (VCO / PLLQ) must be 48 MHz");
_Static_assert(BOARD_APB1_HZ <= 42000000u && BOARD_APB2_HZ <= 84000000u, "APB1 at most 42 MHz, APB2 at most 84 MHz");
_Static_assert(BOARD_CPU_HZ % 1000000u == 0u, "whole cycles per microsecond");

/* USART1 on APB2, USART2 on APB1, 16x oversampling: BRR = f / baud (mantissa.fraction) */
#define USART1_BRR ((BOARD_APB2_HZ + BOARD_UART_BAUD / 2u) / BOARD_UART_BAUD)
#define USART2_BRR ((BOARD_APB1_HZ + BOARD_UART_BAUD / 2u) / BOARD_UART_BAUD)
_Static_assert(USART1_BRR >= 16u && USART1_BRR <= 0xFFFFu && USART2_BRR >= 16u, "USART divisor out of range");
_Static_assert(USART1_BRR * BOARD_UART_BAUD >= BOARD_APB2_HZ - BOARD_APB2_HZ / 100u
                   && USART1_BRR * BOARD_UART_BAUD <= BOARD_APB2_HZ + BOARD_APB2_HZ / 100u,
               "the protocol's baud rate is more than 1 % off at this clock");

/* the wake-up: SysTick counts CPU cycles, 24 bits */
#define CYCLES_PER_US (BOARD_CPU_HZ / 1000000u)
_Static_assert((uint64_t)RIG_INPUT_PERIOD_US * CYCLES_PER_US - 1u <= 0xFFFFFFu, "SysTick's reload is 24 bits");

/* the microsecond clock's calibration: TIM5 against 1 ms of SysTick */
#define CALIBRATION_CYCLES (BOARD_CPU_HZ / 1000u)
#define NOMINAL_TIM5_PSC (BOARD_TIM_APB1_HZ / 1000000u - 1u)
_Static_assert(BOARD_TIM_APB1_HZ % 1000000u == 0u && NOMINAL_TIM5_PSC <= 0xFFFFu, "TIM5 must count whole microseconds");
_Static_assert(CALIBRATION_CYCLES <= 0xFFFFFFu, "the calibration must fit one SysTick period");

/* IWDG: (RELOAD + 1) * 4 * 2^PR / LSI */
#define IWDG_TIMEOUT_US ((uint64_t)(BOARD_IWDG_RELOAD + 1u) * (4u << BOARD_IWDG_PR) * 1000000u / BOARD_LSI_HZ)
_Static_assert(BOARD_IWDG_PR <= 6u && BOARD_IWDG_RELOAD <= 0xFFFu, "IWDG prescaler 0-6, reload 12 bits");
_Static_assert(IWDG_TIMEOUT_US >= 20000u && IWDG_TIMEOUT_US <= 200000u, "the IWDG should reset within 20-200 ms");

__attribute__((section(".noinit"))) volatile rig_reset_record board_reset_record;

static rig_board_diagnostics diagnostics;
static rig_looptime looptime;
static bool watchdog_started;
static bool cycle_counter; /* the DWT cycle counter runs (QEMU has none) */

/* -- the safe state ------------------------------------------------------------------ */

void board_safe_outputs(void)
{
    /* the port's clock, then the output latch (kept in any mode on this part: enable
     * low, quick stop high, clamp released), then the pins as outputs */
    rig_mmio_set(RCC_AHB1ENR, RCC_AHB1ENR_GPIOB);
    (void)rig_mmio_read(RCC_AHB1ENR); /* two cycles before the port may be used (RM0090 7.3.10) */
    rig_mmio_write(GPIO_BSRR(GPIOB), GPIO_BSRR_RESET(BOARD_PIN_ENABLE) | GPIO_BSRR_SET(BOARD_PIN_QUICK_STOP)
                                         | GPIO_BSRR_RESET(BOARD_PIN_CLAMP));
    rig_mmio_field(GPIO_MODER(GPIOB), 0x3Fu,
                   (GPIO_MODE_OUTPUT << (2u * BOARD_PIN_ENABLE)) | (GPIO_MODE_OUTPUT << (2u * BOARD_PIN_QUICK_STOP))
                       | (GPIO_MODE_OUTPUT << (2u * BOARD_PIN_CLAMP)));
}

static void drive_off(void)
{
    /* one store switches the enable off and the quick stop on; then the step output and
     * the analog command (0 V) */
    rig_mmio_write(GPIO_BSRR(GPIOB), GPIO_BSRR_RESET(BOARD_PIN_ENABLE) | GPIO_BSRR_SET(BOARD_PIN_QUICK_STOP));
    rig_mmio_write(TIM_CR1(TIM3), 0u);
    rig_mmio_write(DAC_DHR12R1, 2048u);
    rig_cpu_barrier();
}

void board_fault_stop(uint32_t exception)
{
    drive_off(); /* before anything else */
    rig_reset_note_fault(&board_reset_record, exception);
    if (!watchdog_started) {
        rig_mmio_write(SCB_AIRCR, SCB_AIRCR_SYSRESETREQ); /* a fault before the IWDG runs */
    }
    board_wait_for_reset();
}

static uint8_t hardware_reset_cause(void)
{
    uint32_t csr = rig_mmio_read(RCC_CSR);
    rig_mmio_set(RCC_CSR, RCC_CSR_RMVF); /* the next reset shows only its own flags */
    /* PINRSTF comes with every reset (the pin is driven by the reset circuit): last */
    if (csr & RCC_CSR_PORRSTF) {
        return RIG_RESET_POWER_ON;
    }
    if (csr & RCC_CSR_BORRSTF) {
        return RIG_RESET_BROWN_OUT;
    }
    if (csr & (RCC_CSR_IWDGRSTF | RCC_CSR_WWDGRSTF)) {
        return RIG_RESET_MCU_WATCHDOG;
    }
    if (csr & RCC_CSR_SFTRSTF) {
        return RIG_RESET_SOFTWARE;
    }
    return (csr & RCC_CSR_PINRSTF) ? (uint8_t)RIG_RESET_PIN : (uint8_t)RIG_RESET_UNKNOWN;
}

/* -- clock tree ------------------------------------------------------------------------ */

/* 168 MHz from the HSE (RM0090 6.3); false if an oscillator or the switch never came. A
 * register file that reads all zero (QEMU's stub: on a chip HSION is set from reset)
 * is taken as already clocked as configured. */
static bool start_clock(void)
{
    if (rig_mmio_read(RCC_CR) == 0u) {
        return true;
    }
    rig_mmio_set(RCC_CR, RCC_CR_HSEON);
    if (!rig_mmio_wait(RCC_CR, RCC_CR_HSERDY, RCC_CR_HSERDY, BOARD_WAIT_TRIES)) {
        return false;
    }
    rig_mmio_write(FLASH_ACR, BOARD_FLASH_WAIT_STATES | FLASH_ACR_PRFTEN | FLASH_ACR_ICEN | FLASH_ACR_DCEN);
    if (!rig_mmio_wait(FLASH_ACR, FLASH_ACR_LATENCY_MASK, BOARD_FLASH_WAIT_STATES, BOARD_WAIT_TRIES)) {
        return false;
    }
    rig_mmio_field(RCC_CFGR, (0x7u << 10) | (0x7u << 13), RCC_CFGR_PPRE1_DIV4 | RCC_CFGR_PPRE2_DIV2);
    rig_mmio_write(RCC_PLLCFGR, BOARD_PLL_M | (BOARD_PLL_N << 6) | ((BOARD_PLL_P / 2u - 1u) << 16)
                                    | RCC_PLLCFGR_SRC_HSE | (BOARD_PLL_Q << 24));
    rig_mmio_set(RCC_CR, RCC_CR_PLLON);
    if (!rig_mmio_wait(RCC_CR, RCC_CR_PLLRDY, RCC_CR_PLLRDY, BOARD_WAIT_TRIES)) {
        return false;
    }
    rig_mmio_field(RCC_CFGR, RCC_CFGR_SW_MASK, RCC_CFGR_SW_PLL);
    return rig_mmio_wait(RCC_CFGR, RCC_CFGR_SWS_MASK, RCC_CFGR_SWS_PLL, BOARD_WAIT_TRIES);
}

/* -- the microsecond clock: TIM5, 32 bits, extended to 64 ------------------------------ */

static uint32_t clock_low;
static uint64_t clock_high;

/* TIM5's prescaler for 1 MHz, from the ticks it counts in 1 ms of SysTick (CPU cycles):
 * 84 MHz on the chip, 1 GHz in QEMU's model. A count that makes no sense (a register
 * file that does not count) gives the nominal prescaler. */
static uint32_t calibrate_tim5(void)
{
    rig_mmio_write(SYST_RVR, 0xFFFFFFu);
    rig_mmio_write(SYST_CVR, 0u);
    rig_mmio_write(SYST_CSR, 5u); /* CPU clock, enabled, no interrupt */
    /* each counter read right after the SysTick read it is paired with */
    uint32_t start = rig_mmio_read(SYST_CVR);
    uint32_t ticks0 = rig_mmio_read(TIM_CNT(TIM5));
    uint32_t elapsed = 0;
    for (uint32_t i = 0; i < BOARD_WAIT_TRIES && elapsed < CALIBRATION_CYCLES; i++) {
        elapsed = (start - rig_mmio_read(SYST_CVR)) & 0xFFFFFFu;
    }
    uint32_t ticks = rig_mmio_read(TIM_CNT(TIM5)) - ticks0;
    rig_mmio_write(SYST_CSR, 0u);
    if (elapsed < CALIBRATION_CYCLES || ticks < 1000u * 2u) {
        return NOMINAL_TIM5_PSC;
    }
    uint32_t per_us = (uint32_t)(((uint64_t)ticks * CALIBRATION_CYCLES / elapsed + 500u) / 1000u);
    return per_us >= 2u && per_us <= 0x10000u ? per_us - 1u : NOMINAL_TIM5_PSC;
}

static void start_microsecond_clock(void)
{
    rig_mmio_set(RCC_APB1ENR, RCC_APB1ENR_TIM5);
    (void)rig_mmio_read(RCC_APB1ENR);
    rig_mmio_write(TIM_CR1(TIM5), 0u);
    rig_mmio_write(TIM_PSC(TIM5), 0u);
    rig_mmio_write(TIM_ARR(TIM5), 0xFFFFFFFFu);
    rig_mmio_write(TIM_EGR(TIM5), TIM_EGR_UG);
    rig_mmio_write(TIM_CR1(TIM5), TIM_CR1_CEN);
    rig_mmio_write(TIM_PSC(TIM5), calibrate_tim5());
    rig_mmio_write(TIM_EGR(TIM5), TIM_EGR_UG); /* the prescaler takes effect at an update */
    rig_mmio_write(TIM_CNT(TIM5), 0u);
    clock_low = 0;
    clock_high = 0;
}

uint64_t board_now_us(void)
{
    uint32_t primask = rig_cpu_irq_save();
    uint32_t low = rig_mmio_read(TIM_CNT(TIM5));
    if (low < clock_low) {
        clock_high += (uint64_t)1u << 32; /* read at least every 71 minutes: the main loop does */
    }
    clock_low = low;
    uint64_t now = clock_high | low;
    rig_cpu_irq_restore(primask);
    return now;
}

/* Cycles for the worst pass: the DWT cycle counter where there is one, else the clock. */
static uint64_t board_cycles(void)
{
    return cycle_counter ? rig_mmio_read(DWT_CYCCNT) : board_now_us() * CYCLES_PER_US;
}

static void start_cycle_counter(void)
{
    rig_mmio_set(SCB_DEMCR, SCB_DEMCR_TRCENA);
    rig_mmio_write(DWT_CYCCNT, 0u);
    rig_mmio_set(DWT_CTRL, DWT_CTRL_CYCCNTENA);
    cycle_counter = rig_mmio_read(DWT_CYCCNT) != 0u || rig_mmio_read(DWT_CYCCNT) != 0u;
}

/* -- the wake-up: SysTick, armed before each sleep for the device's next deadline -------- */

void board_systick_handler(void)
{
    /* a wake-up only: the main loop polls after any interrupt */
}

void board_wake_at(uint64_t deadline_us)
{
    uint64_t now = board_now_us();
    uint64_t wait_us = deadline_us > now ? deadline_us - now : 1u;
    if (wait_us > RIG_INPUT_PERIOD_US) {
        wait_us = RIG_INPUT_PERIOD_US;
    }
    rig_mmio_write(SYST_CSR, 0u);
    rig_mmio_write(SYST_RVR, (uint32_t)(wait_us * CYCLES_PER_US - 1u));
    rig_mmio_write(SYST_CVR, 0u);
    rig_mmio_write(SYST_CSR, SYST_CSR_ENABLE_TICKINT_CPU);
}

/* -- IWDG ---------------------------------------------------------------------------- */

static bool start_watchdog(void)
{
    rig_mmio_set(DBGMCU_APB1_FZ, DBGMCU_IWDG_STOP); /* a debugger's halt does not reset the board */
    rig_mmio_write(IWDG_KR, IWDG_KEY_START);
    watchdog_started = true;
    rig_mmio_write(IWDG_KR, IWDG_KEY_ACCESS);
    rig_mmio_write(IWDG_PR, BOARD_IWDG_PR);
    rig_mmio_write(IWDG_RLR, BOARD_IWDG_RELOAD);
    bool updated = rig_mmio_wait(IWDG_SR, IWDG_SR_PVU | IWDG_SR_RVU, 0u, BOARD_WAIT_TRIES);
    rig_mmio_write(IWDG_KR, IWDG_KEY_RELOAD);
    return updated;
}

static void feed_watchdog(void)
{
    rig_mmio_write(IWDG_KR, IWDG_KEY_RELOAD);
}

/* -- UARTs ------------------------------------------------------------------------------ */

rig_ring board_rx;
static uint32_t uart_errors;   /* noise, framing, parity */
static uint32_t uart_overruns; /* ORE: a byte arrived before the last was read */

#define TX_QUEUE 1024u
_Static_assert((TX_QUEUE & (TX_QUEUE - 1u)) == 0u && TX_QUEUE >= 4u * RIG_MAX_FRAME,
               "the transmit queue: a power of two with room for a few whole frames");
static uint8_t tx_queue[TX_QUEUE];
static uint32_t tx_head, tx_tail; /* main loop only */

static void pin_af7(uint32_t port, uint32_t pin)
{
    rig_mmio_field(GPIO_MODER(port), 0x3u << (2u * pin), GPIO_MODE_AF << (2u * pin));
    uint32_t afr = pin < 8u ? GPIO_AFRL(port) : GPIO_AFRH(port);
    rig_mmio_field(afr, 0xFu << (4u * (pin % 8u)), 7u << (4u * (pin % 8u)));
}

/* From the data register into the receive queue while the queue has room. With the
 * queue full the byte stays in the register and the receive interrupt is masked until
 * the main loop has taken some (board_uart_service unmasks it): the next byte then
 * overruns in the USART (ORE, counted in rx_overruns; noise, framing and parity errors
 * in uart_errors) instead of being taken and thrown away. */
static void uart_drain(void)
{
    for (unsigned i = 0; i < 32u; i++) {
        uint32_t sr = rig_mmio_read(USART_SR(USART1));
        if (!(sr & (USART_SR_RXNE | USART_SR_ORE))) {
            return;
        }
        if ((sr & USART_SR_RXNE) && rig_ring_full(&board_rx)) {
            rig_mmio_clear(USART_CR1(USART1), USART_CR1_RXNEIE);
            return;
        }
        uint32_t data = rig_mmio_read(USART_DR(USART1)); /* reading SR then DR clears the errors */
        if (sr & USART_SR_ORE) {
            uart_overruns++;
        }
        if (sr & (USART_SR_ERRORS & ~USART_SR_ORE)) {
            uart_errors++;
        }
        if (sr & USART_SR_RXNE) {
            rig_ring_push(&board_rx, (uint8_t)data);
        }
    }
}

void board_usart1_handler(void)
{
    uart_drain();
    if ((rig_mmio_read(USART_CR1(USART1)) & USART_CR1_TXEIE) && (rig_mmio_read(USART_SR(USART1)) & USART_SR_TXE)) {
        rig_mmio_clear(USART_CR1(USART1), USART_CR1_TXEIE); /* only a wake-up: the main loop refills */
    }
}

void board_uart_service(void)
{
    uint32_t primask = rig_cpu_irq_save();
    uart_drain(); /* what the interrupt has not taken yet */
    if (!rig_ring_full(&board_rx)) {
        rig_mmio_set(USART_CR1(USART1), USART_CR1_RXNEIE); /* room again: let the interrupt take bytes */
    }
    rig_cpu_irq_restore(primask);
    while (tx_tail != tx_head && (rig_mmio_read(USART_SR(USART1)) & USART_SR_TXE)) {
        rig_mmio_write(USART_DR(USART1), tx_queue[tx_tail % TX_QUEUE]);
        tx_tail++;
    }
    if (tx_tail != tx_head) {
        rig_mmio_set(USART_CR1(USART1), USART_CR1_TXEIE); /* wake when the data register empties */
    }
}

bool board_uart_write(void *ctx, const uint8_t *frame, size_t length)
{
    (void)ctx;
    if (length > TX_QUEUE - (tx_head - tx_tail)) {
        return false; /* dropped whole: the host sees a sequence gap */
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
    if (!(rig_mmio_read(USART_SR(USART2)) & USART_SR_RXNE)) {
        return -1;
    }
    return (int)(rig_mmio_read(USART_DR(USART2)) & 0xFFu);
}

static void start_uarts(void)
{
    rig_mmio_set(RCC_AHB1ENR, RCC_AHB1ENR_GPIOA);
    rig_mmio_set(RCC_APB2ENR, RCC_APB2ENR_USART1);
    rig_mmio_set(RCC_APB1ENR, RCC_APB1ENR_USART2);
    (void)rig_mmio_read(RCC_APB1ENR);
    pin_af7(GPIOA, 9u); /* USART1 TX */
    pin_af7(GPIOA, 10u);
    pin_af7(GPIOA, 2u); /* USART2 TX */
    pin_af7(GPIOA, 3u);
    rig_mmio_write(USART_BRR(USART1), USART1_BRR);
    rig_mmio_write(USART_CR1(USART1), USART_CR1_UE | USART_CR1_TE | USART_CR1_RE | USART_CR1_RXNEIE);
    rig_mmio_write(USART_BRR(USART2), USART2_BRR);
    rig_mmio_write(USART_CR1(USART2), USART_CR1_UE | USART_CR1_TE | USART_CR1_RE);
    rig_mmio_write(NVIC_ISER(IRQ_USART1 / 32u), 1u << (IRQ_USART1 % 32u));
}

/* -- the main loop's pass ---------------------------------------------------------------- */

void board_wait_for_interrupt(void)
{
    uint32_t primask = rig_cpu_irq_save();
    if (rig_ring_empty(&board_rx) && !(rig_mmio_read(USART_SR(USART2)) & USART_SR_RXNE)) {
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
    watchdog_started = false;
    rig_reset_boot(&board_reset_record, hardware_reset_cause(), &diagnostics);
    if (!start_clock()) {
        board_fault_stop(RIG_RESET_EXCEPTION_WAIT); /* the drive is off; reset and try again */
        return;
    }
    if (!start_watchdog()) {
        board_fault_stop(RIG_RESET_EXCEPTION_WAIT);
        return;
    }
    start_microsecond_clock();
    start_cycle_counter();
    start_uarts();
}

uint32_t board_diagnostic_uart_errors(void)
{
    return uart_errors;
}

void board_diagnostics(rig_board_diagnostics *out)
{
    *out = diagnostics;
    out->uart_errors = uart_errors;
    out->rx_overruns = rig_ring_overruns(&board_rx) + uart_overruns;
    out->worst_loop_cycles = looptime.worst_cycles;
    out->worst_loop_us = looptime.worst_cycles / CYCLES_PER_US;
    out->worst_tick_cycles = looptime.worst_tick_cycles;
    out->worst_tick_us = looptime.worst_tick_cycles / CYCLES_PER_US;
}
