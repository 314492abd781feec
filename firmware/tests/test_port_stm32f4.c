/*
 * The STM32F4 port's register logic against a fake register file (fake_mmio.h): what
 * QEMU's netduinoplus2 cannot run, because its RCC, GPIO, IWDG and DMA are stubs that
 * read 0 and its timers have no encoder, PWM or slave modes. The safety writes at reset
 * and in the fault handler, the clock tree's bounded waits, the IWDG's sequence and its
 * feeding, the reset cause from RCC_CSR, TIM5's calibration and its 64-bit extension, the
 * USART's receive interrupt, the one-shot wake-up, the encoder, the drive (step/dir with
 * its ramp and step count; built again with BOARD_DRIVE_ANALOG=1 for the DAC), the
 * inputs and the EXTI-latched switches. Host only.
 */
#include <setjmp.h>
#include <string.h>

#include "board.h"
#include "fake_mmio.h"
#include "stm32f4_regs.h"
#include "test_util.h"

#ifndef BOARD_DRIVE_ANALOG
#define BOARD_DRIVE_ANALOG 0
#endif

static jmp_buf waiting;
static unsigned waits;

void board_wait_for_reset(void)
{
    waits++;
    longjmp(waiting, 1);
}

static uint32_t note_at_first_bsrr;
static bool bsrr_written;

static void watch_bsrr(uint32_t address, uint32_t value)
{
    (void)value;
    if (address == GPIO_BSRR(GPIOB) && !bsrr_written) {
        bsrr_written = true;
        note_at_first_bsrr = board_reset_record.note;
    }
}

/* -- a chip whose clock comes up: RCC answers as the hardware does ------------------------ */

static bool rcc_locks;
static uint64_t cycles;   /* the CPU's time: 1000 cycles pass at each SysTick read */
static uint32_t tim5_hz;  /* TIM5's input clock */

static bool chip(uint32_t address, uint32_t *value)
{
    if (address == RCC_CR) {
        uint32_t cr = fake_mmio_get(RCC_CR) | RCC_CR_HSION | RCC_CR_HSIRDY;
        if (rcc_locks && (cr & RCC_CR_HSEON)) {
            cr |= RCC_CR_HSERDY;
        }
        if (rcc_locks && (cr & RCC_CR_PLLON)) {
            cr |= RCC_CR_PLLRDY;
        }
        *value = cr;
        return true;
    }
    if (address == RCC_CFGR) {
        uint32_t cfgr = fake_mmio_get(RCC_CFGR);
        *value = (cfgr & ~RCC_CFGR_SWS_MASK) | ((cfgr & RCC_CFGR_SW_MASK) << 2);
        return true;
    }
    if (address == SYST_CVR) { /* SysTick counts down */
        cycles += 1000u;
        *value = (uint32_t)(0u - cycles) & 0xFFFFFFu;
        return true;
    }
    if (address == TIM_CNT(TIM5)) {
        *value = (uint32_t)(cycles * tim5_hz / BOARD_CPU_HZ);
        return true;
    }
    return false;
}

static void boot_chip(uint32_t csr, uint32_t hz)
{
    fake_mmio_reset();
    fake_mmio_set(RCC_CSR, csr);
    rcc_locks = true;
    cycles = 0;
    tim5_hz = hz;
    fake_mmio_hooks(chip, NULL);
    waits = 0;
    if (setjmp(waiting) == 0) {
        board_init();
        board_hal_init();
    }
}

/* -- the safe state ----------------------------------------------------------------------- */

static void test_safe_outputs_at_reset(void)
{
    fake_mmio_reset();
    board_safe_outputs();
    long clock = fake_mmio_find_write(RCC_AHB1ENR, 0), latch = fake_mmio_find_write(GPIO_BSRR(GPIOB), 0),
         mode = fake_mmio_find_write(GPIO_MODER(GPIOB), 0);
    CHECK(clock >= 0 && clock < latch && latch < mode, "the port's clock, the output latch, then the pins as outputs");
    CHECK(fake_mmio_get(GPIO_BSRR(GPIOB))
              == (GPIO_BSRR_RESET(BOARD_PIN_ENABLE) | GPIO_BSRR_SET(BOARD_PIN_QUICK_STOP) | GPIO_BSRR_RESET(BOARD_PIN_CLAMP)),
          "enable low, quick stop high, clamp released");
    CHECK((fake_mmio_get(GPIO_MODER(GPIOB)) & 0x3Fu) == 0x15u, "PB0-PB2 outputs");
}

static void test_fault_stop_switches_the_drive_off_before_anything_else(void)
{
    boot_chip(RCC_CSR_PORRSTF, 84000000u); /* the IWDG runs */
    memset((void *)&board_reset_record, 0, sizeof board_reset_record);
    bsrr_written = false;
    fake_mmio_hooks(NULL, watch_bsrr);
    fake_mmio_clear_log();
    waits = 0;
    if (setjmp(waiting) == 0) {
        board_fault_stop(4);
    }
    CHECK(waits == 1, "then it waits for the watchdog");
    CHECK(fake_mmio_log_length >= 2 && fake_mmio_log[0].write && fake_mmio_log[0].address == GPIO_BSRR(GPIOB)
              && fake_mmio_log[0].value == (GPIO_BSRR_RESET(BOARD_PIN_ENABLE) | GPIO_BSRR_SET(BOARD_PIN_QUICK_STOP)),
          "the first access: one store, enable off and quick stop on");
    CHECK(fake_mmio_log[1].address == TIM_CR1(TIM3) && fake_mmio_log[1].value == 0u, "then the step output stops");
    CHECK(note_at_first_bsrr == RIG_RESET_NOTE_NONE && board_reset_record.note == RIG_RESET_NOTE_FAULT
              && board_reset_record.exception == 4,
          "the note after the pins");
    CHECK(fake_mmio_writes(SCB_AIRCR) == 0 && fake_mmio_writes(IWDG_KR) == 0, "the IWDG runs: no reset request, no feed");
}

/* -- the clock tree -------------------------------------------------------------------------- */

static void test_the_clock_tree(void)
{
    boot_chip(RCC_CSR_PORRSTF, 84000000u);
    CHECK(waits == 0, "no fault");
    CHECK((fake_mmio_get(FLASH_ACR) & FLASH_ACR_LATENCY_MASK) == 5u, "5 flash wait states before 168 MHz");
    CHECK(fake_mmio_get(RCC_PLLCFGR) == (8u | (336u << 6) | (0u << 16) | RCC_PLLCFGR_SRC_HSE | (7u << 24)),
          "PLL: HSE / 8 * 336 / 2, USB / 7");
    CHECK((fake_mmio_get(RCC_CFGR) & RCC_CFGR_SW_MASK) == RCC_CFGR_SW_PLL, "SYSCLK from the PLL");
    CHECK(fake_mmio_find_write(FLASH_ACR, 0) < fake_mmio_find_write(RCC_CFGR, 1), "the wait states before the switch");

    fake_mmio_reset(); /* a crystal that never starts */
    fake_mmio_set(RCC_CSR, RCC_CSR_PORRSTF);
    rcc_locks = false;
    fake_mmio_hooks(chip, NULL);
    waits = 0;
    if (setjmp(waiting) == 0) {
        board_init();
    }
    CHECK(waits == 1 && fake_mmio_reads(RCC_CR) >= BOARD_WAIT_TRIES, "a bounded wait, then the fault path");
    CHECK(board_reset_record.exception == RIG_RESET_EXCEPTION_WAIT && fake_mmio_get(SCB_AIRCR) == SCB_AIRCR_SYSRESETREQ,
          "noted; no IWDG yet: a reset requested");
    CHECK((fake_mmio_get(GPIO_BSRR(GPIOB)) & GPIO_BSRR_RESET(BOARD_PIN_ENABLE)) != 0u, "the drive off");

    fake_mmio_reset(); /* QEMU: RCC is a stub that reads 0 */
    waits = 0;
    if (setjmp(waiting) == 0) {
        board_init();
    }
    CHECK(waits == 0 && fake_mmio_writes(RCC_PLLCFGR) == 0, "an all-zero RCC is taken as clocked as configured");
}

static void test_the_watchdog(void)
{
    boot_chip(RCC_CSR_PORRSTF, 84000000u);
    long start = fake_mmio_find_write(IWDG_KR, 0), access = fake_mmio_find_write(IWDG_KR, 1),
         pr = fake_mmio_find_write(IWDG_PR, 0), rlr = fake_mmio_find_write(IWDG_RLR, 0),
         reload = fake_mmio_find_write(IWDG_KR, 2);
    CHECK(start >= 0 && fake_mmio_log[start].value == IWDG_KEY_START && fake_mmio_log[access].value == IWDG_KEY_ACCESS
              && start < access && access < pr && pr < rlr && rlr < reload && fake_mmio_log[reload].value == IWDG_KEY_RELOAD,
          "start, unlock, prescaler, reload value, then a reload");
    CHECK(fake_mmio_get(IWDG_PR) == BOARD_IWDG_PR && fake_mmio_get(IWDG_RLR) == BOARD_IWDG_RELOAD, "about 50 ms");
    CHECK(fake_mmio_get(DBGMCU_APB1_FZ) & DBGMCU_IWDG_STOP, "frozen while a debugger halts the core");
    fake_mmio_clear_log();
    board_pass_begin();
    board_pass_end();
    CHECK(fake_mmio_writes(IWDG_KR) == 1 && fake_mmio_get(IWDG_KR) == IWDG_KEY_RELOAD, "fed once per pass");
}

static rig_board_diagnostics reset_by(uint32_t csr)
{
    boot_chip(csr, 84000000u);
    rig_board_diagnostics d;
    board_hal.board_diagnostics(NULL, &d);
    return d;
}

static void test_reset_cause_from_rcc_csr(void)
{
    memset((void *)&board_reset_record, 0, sizeof board_reset_record);
    rig_board_diagnostics d = reset_by(RCC_CSR_PORRSTF | RCC_CSR_PINRSTF);
    CHECK(d.reset_cause == RIG_RESET_POWER_ON && d.watchdog_resets == 0, "power-on");
    CHECK(fake_mmio_get(RCC_CSR) & RCC_CSR_RMVF, "the flags removed for the next reset");
    d = reset_by(RCC_CSR_IWDGRSTF | RCC_CSR_PINRSTF);
    CHECK(d.reset_cause == RIG_RESET_MCU_WATCHDOG && d.watchdog_resets == 1, "the IWDG (the pin flag comes with it)");
    d = reset_by(RCC_CSR_WWDGRSTF | RCC_CSR_PINRSTF);
    CHECK(d.reset_cause == RIG_RESET_MCU_WATCHDOG && d.watchdog_resets == 2, "the window watchdog");
    d = reset_by(RCC_CSR_SFTRSTF | RCC_CSR_PINRSTF);
    CHECK(d.reset_cause == RIG_RESET_SOFTWARE, "software");
    d = reset_by(RCC_CSR_PINRSTF);
    CHECK(d.reset_cause == RIG_RESET_PIN, "the reset pin alone");
    d = reset_by(RCC_CSR_BORRSTF | RCC_CSR_PINRSTF);
    CHECK(d.reset_cause == RIG_RESET_BROWN_OUT && d.watchdog_resets == 0, "brown-out");
}

/* -- the microsecond clock, the wake-up --------------------------------------------------------- */

static void test_tim5_is_calibrated_to_microseconds(void)
{
    boot_chip(RCC_CSR_PORRSTF, 84000000u);
    CHECK(fake_mmio_get(TIM_PSC(TIM5)) == 83u, "84 MHz on the chip: prescaler 83");
    boot_chip(RCC_CSR_PORRSTF, 1000000000u);
    CHECK(fake_mmio_get(TIM_PSC(TIM5)) == 999u, "1 GHz in QEMU's model: 999");
    boot_chip(RCC_CSR_PORRSTF, 0u);
    CHECK(fake_mmio_get(TIM_PSC(TIM5)) == 83u, "a counter that does not count: the nominal prescaler");
    CHECK(fake_mmio_get(TIM_CNT(TIM5)) == 0u && (fake_mmio_get(TIM_CR1(TIM5)) & TIM_CR1_CEN), "started from 0");
}

static uint32_t counter;

static bool counter_reads(uint32_t address, uint32_t *value)
{
    if (address == TIM_CNT(TIM5)) {
        *value = counter;
        return true;
    }
    return false;
}

static void test_the_clock_extends_to_64_bits(void)
{
    boot_chip(RCC_CSR_PORRSTF, 84000000u);
    fake_mmio_hooks(counter_reads, NULL);
    counter = 0xFFFFFFF0u;
    uint64_t before = board_now_us();
    counter = 0x10u;
    uint64_t after = board_now_us();
    CHECK(after - before == 0x20u && after >> 32 == 1u, "a wrap of TIM5 carries into the high word");
    counter = 0x20u;
    CHECK(board_now_us() - after == 0x10u, "and only once");
}

static void test_wake_up_at_the_deadline(void)
{
    boot_chip(RCC_CSR_PORRSTF, 84000000u);
    fake_mmio_hooks(counter_reads, NULL);
    counter = 0x10000000u; /* later than anything the boot read */
    uint64_t now = board_now_us();
    board_wake_at(now + 250u);
    CHECK(fake_mmio_get(SYST_RVR) == 250u * 168u - 1u && fake_mmio_get(SYST_CSR) == 7u, "SysTick armed for the deadline");
    board_wake_at(now + 100000u);
    CHECK(fake_mmio_get(SYST_RVR) == RIG_INPUT_PERIOD_US * 168u - 1u, "at most the input period");
}

/* -- the UART ------------------------------------------------------------------------------------ */

static unsigned rx_left;

static bool uart_bytes(uint32_t address, uint32_t *value)
{
    if (address == USART_SR(USART1)) {
        *value = rx_left == 0u ? 0u : rx_left == 3u ? USART_SR_RXNE | USART_SR_FE : USART_SR_RXNE;
        return true;
    }
    if (address == USART_DR(USART1)) {
        *value = rx_left != 0u ? 0x40u + rx_left-- : 0u;
        return true;
    }
    return false;
}

static void test_the_receive_interrupt_queues_bytes_and_counts_errors(void)
{
    boot_chip(RCC_CSR_PORRSTF, 84000000u);
    CHECK(fake_mmio_get(USART_BRR(USART1)) == 84u, "1 Mbaud at 84 MHz: BRR 5.25");
    CHECK((fake_mmio_get(USART_CR1(USART1)) & (USART_CR1_UE | USART_CR1_RXNEIE)) == (USART_CR1_UE | USART_CR1_RXNEIE),
          "enabled with its receive interrupt");
    fake_mmio_hooks(uart_bytes, NULL);
    rx_left = 5;
    board_usart1_handler();
    uint8_t b[8];
    unsigned n = 0;
    while (n < 8 && rig_ring_pop(&board_rx, &b[n])) {
        n++;
    }
    CHECK(n == 5 && b[0] == 0x45 && b[4] == 0x41, "every byte, in order");
    CHECK(board_diagnostic_uart_errors() == 1, "the one with a framing error counted");
}

static unsigned held; /* bytes the fake USART still has: the first with an overrun flagged */

static bool usart_holding(uint32_t address, uint32_t *value)
{
    if (address == USART_SR(USART1)) {
        *value = held == 0u ? 0u : held == 2u ? USART_SR_RXNE | USART_SR_ORE : USART_SR_RXNE;
        return true;
    }
    if (address == USART_DR(USART1)) {
        *value = held != 0u ? 0x60u + held-- : 0u;
        return true;
    }
    return false;
}

static void test_a_full_receive_queue_leaves_the_byte_in_the_usart(void)
{
    boot_chip(RCC_CSR_PORRSTF, 84000000u);
    uint8_t byte;
    while (rig_ring_pop(&board_rx, &byte)) {
    }
    while (!rig_ring_full(&board_rx)) {
        rig_ring_push(&board_rx, 0xEE);
    }
    fake_mmio_hooks(usart_holding, NULL);
    held = 2;
    fake_mmio_clear_log();
    board_usart1_handler();
    CHECK(fake_mmio_reads(USART_DR(USART1)) == 0 && held == 2u, "the queue full: the byte left in the register");
    CHECK(!(fake_mmio_get(USART_CR1(USART1)) & USART_CR1_RXNEIE), "and the receive interrupt masked");
    for (int i = 0; i < 3; i++) {
        rig_ring_pop(&board_rx, &byte);
    }
    board_uart_service();
    CHECK(held == 0u && (fake_mmio_get(USART_CR1(USART1)) & USART_CR1_RXNEIE), "room made: both taken, the interrupt on again");
    rig_board_diagnostics d;
    board_diagnostics(&d);
    CHECK(d.rx_overruns == 1u && d.uart_errors == 1u, "ORE counted as an overrun (and the earlier framing error kept)");
    while (rig_ring_pop(&board_rx, &byte)) {
    }
}

/* -- the cart's peripherals ----------------------------------------------------------------------- */

static void test_the_encoder(void)
{
    boot_chip(RCC_CSR_PORRSTF, 84000000u);
    CHECK(fake_mmio_get(TIM_SMCR(TIM2)) == TIM_SMCR_SMS_ENCODER3 && fake_mmio_get(TIM_ARR(TIM2)) == 0xFFFFFFFFu,
          "TIM2 in encoder mode, 32 bits");
    fake_mmio_set(TIM_CNT(TIM2), 0xFFFFFFFFu);
    rig_sensors s;
    board_hal.read_sensors(NULL, &s);
    CHECK(s.encoder_counts == -1, "counts below zero are negative (int32 wrap)");
}

static void test_inputs_and_latched_switches(void)
{
    boot_chip(RCC_CSR_PORRSTF, 84000000u);
    CHECK(board_hal.drive_ready(NULL) && !board_hal.encoder_error(NULL), "lines low: ready, no error");
    fake_mmio_set(GPIO_IDR(GPIOB), (1u << BOARD_PIN_READY) | (1u << BOARD_PIN_ENCODER_ERROR));
    CHECK(!board_hal.drive_ready(NULL) && board_hal.encoder_error(NULL), "high (pulled up: a cut wire): not ready, error");
    CHECK(!board_hal.estop_pressed(NULL), "the e-stop not pressed");
    fake_mmio_set(EXTI_PR, 1u << BOARD_PIN_ESTOP); /* a press and release between two polls */
    board_exti_handler();
    CHECK(fake_mmio_get(EXTI_PR) == 1u << BOARD_PIN_ESTOP, "the pending bit cleared by writing it");
    CHECK(board_hal.estop_pressed(NULL), "the latched edge counts once");
    CHECK(!board_hal.estop_pressed(NULL), "and only once");
    fake_mmio_set(GPIO_IDR(GPIOC), 1u << BOARD_PIN_END_MAX);
    CHECK(board_hal.end_switch_max(NULL) && !board_hal.end_switch_min(NULL), "a switch held: its level");
    CHECK((fake_mmio_get(EXTI_RTSR) & fake_mmio_get(EXTI_FTSR) & fake_mmio_get(EXTI_IMR))
              == ((1u << 0) | (1u << 1) | (1u << 13)),
          "both edges of PC0, PC1, PC13 on EXTI");
    CHECK((fake_mmio_get(SYSCFG_EXTICR(0)) & 0xFFu) == 0x22u && ((fake_mmio_get(SYSCFG_EXTICR(3)) >> 4) & 0xFu) == 2u,
          "routed from port C");
}

static uint16_t tim4;
static uint32_t clock_us;

static bool cart_reads(uint32_t address, uint32_t *value)
{
    if (address == TIM_CNT(TIM4)) {
        *value = tim4;
        return true;
    }
    if (address == TIM_CNT(TIM5)) {
        *value = clock_us;
        return true;
    }
    return false;
}

#if !BOARD_DRIVE_ANALOG
static void test_step_dir_ramps_counts_and_reverses_at_rest(void)
{
    boot_chip(RCC_CSR_PORRSTF, 84000000u);
    fake_mmio_hooks(cart_reads, NULL);
    tim4 = 0;
    clock_us = 0;
    board_now_us();
    board_hal_service(0);
    CHECK(fake_mmio_get(TIM_PSC(TIM3)) == 83u && fake_mmio_get(TIM_SMCR(TIM4)) == (TIM_SMCR_TS_ITR2 | TIM_SMCR_SMS_EXTERNAL1),
          "TIM3 at 1 MHz, TIM4 counting its updates");
    board_hal.set_drive_velocity(NULL, 200000);
    clock_us = 10000;
    board_hal_service(10000);
    rig_sensors s;
    board_hal.read_sensors(NULL, &s);
    CHECK(s.cart_velocity_um_s == 50000, "the ramp: 5 m/s^2 for 10 ms is 0.05 m/s");
    CHECK(fake_mmio_get(TIM_ARR(TIM3)) == 1000000u / 2000u - 1u && fake_mmio_get(TIM_CCR1(TIM3)) == 250u,
          "0.05 m/s at 40000 steps/m: 2 kHz, a half-period pulse");
    CHECK(fake_mmio_get(GPIO_BSRR(GPIOA)) == 0u || fake_mmio_get(GPIO_BSRR(GPIOA)) == GPIO_BSRR_SET(7u),
          "towards +x: the direction pin high");
    tim4 = 400; /* 400 steps issued */
    board_hal.read_sensors(NULL, &s);
    CHECK(s.cart_position_um == 400 * 25, "400 steps of 25 um");
    clock_us = 50000;
    board_hal_service(50000);
    board_hal.read_sensors(NULL, &s);
    CHECK(s.cart_velocity_um_s == 200000, "at the target after 40 ms");
    board_hal.set_drive_velocity(NULL, -100000);
    clock_us = 60000;
    board_hal_service(60000);
    board_hal.read_sensors(NULL, &s);
    CHECK(s.cart_velocity_um_s == 150000, "a reversal slows down first");
    for (uint32_t t = 70000; t <= 200000; t += 10000) {
        clock_us = t;
        board_hal_service(t);
    }
    board_hal.read_sensors(NULL, &s);
    CHECK(s.cart_velocity_um_s == -100000 && fake_mmio_get(GPIO_BSRR(GPIOA)) == GPIO_BSRR_RESET(7u),
          "through zero to -0.1 m/s, the direction pin low");
    int32_t x = s.cart_position_um;
    tim4 = 500; /* 100 more steps, now towards -x */
    board_hal.read_sensors(NULL, &s);
    CHECK(s.cart_position_um == x - 100 * 25, "steps after the reversal count backwards");
    board_hal.set_quick_stop(NULL, true);
    clock_us = 205000;
    board_hal_service(205000);
    board_hal.read_sensors(NULL, &s);
    CHECK(s.cart_velocity_um_s == 0 && fake_mmio_get(TIM_CR1(TIM3)) == 0u, "the quick stop ramps at 20 m/s^2: stopped");
    CHECK(fake_mmio_get(GPIO_BSRR(GPIOB)) == GPIO_BSRR_SET(BOARD_PIN_QUICK_STOP), "and raises its line");
}
#else
static void test_analog_drive_writes_the_dac(void)
{
    boot_chip(RCC_CSR_PORRSTF, 84000000u);
    fake_mmio_hooks(cart_reads, NULL);
    CHECK(fake_mmio_get(DAC_DHR12R1) == 2048u && (fake_mmio_get(DAC_CR) & DAC_CR_EN1), "0 V at start");
    board_hal.set_drive_velocity(NULL, BOARD_ANALOG_FULL_SCALE_UM_S);
    CHECK(fake_mmio_get(DAC_DHR12R1) == 4095u, "full scale: +10 V");
    board_hal.set_drive_velocity(NULL, -BOARD_ANALOG_FULL_SCALE_UM_S / 2);
    CHECK(fake_mmio_get(DAC_DHR12R1) == 2048u - 1023u, "half negative");
    board_hal.set_quick_stop(NULL, true);
    CHECK(fake_mmio_get(DAC_DHR12R1) == 2048u, "the quick stop: 0 V at once");
    board_hal.set_drive_velocity(NULL, 500000);
    CHECK(fake_mmio_get(DAC_DHR12R1) == 2048u, "and no velocity while it lasts");
    tim4 = 0xFFFFu; /* the cart's encoder one count below zero */
    rig_sensors s;
    board_hal.read_sensors(NULL, &s);
    CHECK(s.cart_position_um == -20 && s.cart_velocity_um_s == RIG_VELOCITY_NONE, "16-bit encoder, extended, both ways");
}
#endif

int main(void)
{
    test_safe_outputs_at_reset();
    test_fault_stop_switches_the_drive_off_before_anything_else();
    test_the_clock_tree();
    test_the_watchdog();
    test_reset_cause_from_rcc_csr();
    test_tim5_is_calibrated_to_microseconds();
    test_the_clock_extends_to_64_bits();
    test_wake_up_at_the_deadline();
    test_the_receive_interrupt_queues_bytes_and_counts_errors();
    test_a_full_receive_queue_leaves_the_byte_in_the_usart();
    test_the_encoder();
    test_inputs_and_latched_switches();
#if !BOARD_DRIVE_ANALOG
    test_step_dir_ramps_counts_and_reverses_at_rest();
#else
    test_analog_drive_writes_the_dac();
#endif
    return test_summary(BOARD_DRIVE_ANALOG ? "test_port_stm32f4 (analog drive)" : "test_port_stm32f4 (step/dir)");
}
