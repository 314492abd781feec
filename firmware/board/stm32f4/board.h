/*
 * The STM32F4 port (STM32F405/407/446: Nucleo-F446RE, STM32F4-Discovery and the like;
 * QEMU's netduinoplus2 is an F405): the worked example of firmware/docs/, every
 * peripheral a cart needs, registers from RM0090 (stm32f4_regs.h), no vendor HAL.
 *
 * Clock: 168 MHz from an 8 MHz HSE through the PLL (every wait bounded; a clock that
 * does not start is a fault: the drive stays off and the watchdog resets the board).
 * The microsecond clock is TIM5 (32 bits, extended to 64), its prescaler calibrated
 * against SysTick at start-up (84 MHz on the chip, 1 GHz in QEMU's model); SysTick is
 * the main loop's one-shot wake-up. USART1 (PA9/PA10) at 1 Mbaud carries the protocol,
 * its receive interrupt filling a ring; USART2 (PA2/PA3) is the stand-in's test panel.
 *
 * Pendulum encoder: TIM2 in encoder mode (PA0/PA1, 32 bits). Drive, chosen in board.mk
 * (DRIVE=stepdir, the default, or DRIVE=analog): step/dir, TIM3 CH1 PWM on PA6 as the
 * step output (ramped), PA7 the direction, TIM4 counting the steps in hardware
 * (slave of TIM3's update); or analog, DAC1 on PA4 (+-10 V through an external amplifier,
 * 0 V = stop) with the cart's encoder on TIM4 (PB6/PB7, 16 bits extended to 32).
 * Safety lines: PB0 drive enable (high = enabled; pull-down at the drive), PB1 quick stop
 * (high = stop), PB2 clamp/brake (high = engaged); inputs PB10 drive ready (low = ready,
 * pull-up: a cut wire reads not ready), PB12 encoder error (high = error), PC13 e-stop,
 * PC0/PC1 end switches min/max (high = pressed / at the limit: normally-closed contacts
 * to ground with pull-ups), the switches also on EXTI (both edges latched, so that a
 * press shorter than a poll still counts). The IWDG (about 50 ms) is fed once per
 * complete main-loop pass.
 */
#ifndef BOARD_H
#define BOARD_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "rig_device.h"
#include "rig_reset.h"
#include "rig_ring.h"

#define BOARD_HSE_HZ 8000000u
#define BOARD_PLL_M 8u
#define BOARD_PLL_N 336u
#define BOARD_PLL_P 2u
#define BOARD_PLL_Q 7u
#define BOARD_CPU_HZ (BOARD_HSE_HZ / BOARD_PLL_M * BOARD_PLL_N / BOARD_PLL_P)
#define BOARD_APB1_HZ (BOARD_CPU_HZ / 4u)
#define BOARD_APB2_HZ (BOARD_CPU_HZ / 2u)
#define BOARD_TIM_APB1_HZ (2u * BOARD_APB1_HZ) /* timers on a divided APB run at twice it */
#define BOARD_FLASH_WAIT_STATES 5u            /* 168 MHz at 2.7-3.6 V (RM0090 table 10) */
#define BOARD_UART_BAUD 1000000u
#define BOARD_WAIT_TRIES 100000u              /* every hardware wait gives up after this many reads */

/* IWDG: LSI (about 32 kHz, 17-47 kHz over parts and temperature) / 8, reload 200 */
#define BOARD_IWDG_PR 1u
#define BOARD_IWDG_RELOAD 199u
#define BOARD_LSI_HZ 32000u

/* the pendulum encoder and the cart */
#define BOARD_ENCODER_COUNTS_PER_TURN 4096u /* a 1024-line encoder, both edges of both channels */
#define BOARD_STEPS_PER_M 40000u            /* step/dir: e.g. a 40 mm pulley, 1600 microsteps a turn */
#define BOARD_STEP_ACCEL_UM_S2 5000000u     /* step/dir: the ramp, 5 m/s^2 */
#define BOARD_STEP_STOP_UM_S2 20000000u     /* step/dir: the quick stop's ramp, 20 m/s^2 */
#define BOARD_STEP_TICK_HZ 1000000u         /* TIM3 counts microseconds */
#define BOARD_ANALOG_FULL_SCALE_UM_S 1500000 /* analog: 10 V of the amplifier */
#define BOARD_CART_COUNTS_PER_M 50000u       /* analog: the cart's encoder on TIM4 */
#define BOARD_MAX_VELOCITY_UM_S 1500000

/* pins: GPIOB 0, 1, 2 out; GPIOB 10, 12 and GPIOC 0, 1, 13 in */
#define BOARD_PIN_ENABLE 0u
#define BOARD_PIN_QUICK_STOP 1u
#define BOARD_PIN_CLAMP 2u
#define BOARD_PIN_READY 10u
#define BOARD_PIN_ENCODER_ERROR 12u
#define BOARD_PIN_END_MIN 0u
#define BOARD_PIN_END_MAX 1u
#define BOARD_PIN_ESTOP 13u

extern volatile rig_reset_record board_reset_record;

/* The first instructions after reset: the safety lines as outputs, the drive disabled,
 * the quick stop on (registers only: before .data and .bss exist). */
void board_safe_outputs(void);

/* A fault handler's work: drive off (enable, quick stop, the step output stopped), note,
 * then wait for the IWDG (board_wait_for_reset). */
void board_fault_stop(uint32_t exception);
void board_wait_for_reset(void);

/* Clock, microsecond clock, watchdog, UARTs; false only in a test that stops the fault path. */
void board_init(void);
uint64_t board_now_us(void);

extern rig_ring board_rx;
void board_uart_service(void);
bool board_uart_write(void *ctx, const uint8_t *frame, size_t length);
int board_panel_read(void);
void board_wake_at(uint64_t deadline_us);
void board_wait_for_interrupt(void);
void board_pass_begin(void);
void board_pass_end(void);
/* This pass ran a balance-loop tick (rig_device_ticked): its time counts for worst_tick_*. */
void board_pass_ticked(void);

/* The peripherals of a cart (hal.c): configured by board_hal_init, kept up by
 * board_hal_service once per main-loop pass (the step ramp, the 16-bit counters). */
void board_hal_init(void);
void board_hal_service(uint64_t now_us);

/* Board internals the HAL and the tests share. */
uint32_t board_diagnostic_uart_errors(void);
void board_diagnostics(rig_board_diagnostics *out);
uint32_t board_step_prescaler(void);

extern const rig_hal board_hal;
extern const rig_device_config board_config;

void board_systick_handler(void);
void board_usart1_handler(void);
void board_exti_handler(void);

#endif
