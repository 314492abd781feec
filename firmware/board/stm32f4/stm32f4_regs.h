/*
 * The STM32F405/407/446 registers this port uses, written for this project from the
 * reference manual RM0090 (memory map, section 2.3; RCC 7; GPIO 8; SYSCFG 9; EXTI 12;
 * timers 18; IWDG 21; USART 30; DAC 14) and the ARMv7-M architecture manual (SysTick,
 * NVIC, SCB, DWT). No vendor header: addresses and bits only, used through rig_mmio.h.
 */
#ifndef STM32F4_REGS_H
#define STM32F4_REGS_H

#include <stdint.h>

/* -- RCC (0x4002 3800) -------------------------------------------------------------- */
#define RCC_BASE 0x40023800u
#define RCC_CR (RCC_BASE + 0x00u)
#define RCC_PLLCFGR (RCC_BASE + 0x04u)
#define RCC_CFGR (RCC_BASE + 0x08u)
#define RCC_AHB1ENR (RCC_BASE + 0x30u)
#define RCC_APB1ENR (RCC_BASE + 0x40u)
#define RCC_APB2ENR (RCC_BASE + 0x44u)
#define RCC_CSR (RCC_BASE + 0x74u)
#define RCC_CR_HSION (1u << 0)
#define RCC_CR_HSIRDY (1u << 1)
#define RCC_CR_HSEON (1u << 16)
#define RCC_CR_HSERDY (1u << 17)
#define RCC_CR_PLLON (1u << 24)
#define RCC_CR_PLLRDY (1u << 25)
#define RCC_PLLCFGR_SRC_HSE (1u << 22)
#define RCC_CFGR_SW_PLL 0x2u
#define RCC_CFGR_SW_MASK 0x3u
#define RCC_CFGR_SWS_PLL (0x2u << 2)
#define RCC_CFGR_SWS_MASK (0x3u << 2)
#define RCC_CFGR_PPRE1_DIV4 (0x5u << 10)
#define RCC_CFGR_PPRE2_DIV2 (0x4u << 13)
#define RCC_CSR_RMVF (1u << 24)
#define RCC_CSR_BORRSTF (1u << 25)
#define RCC_CSR_PINRSTF (1u << 26)
#define RCC_CSR_PORRSTF (1u << 27)
#define RCC_CSR_SFTRSTF (1u << 28)
#define RCC_CSR_IWDGRSTF (1u << 29)
#define RCC_CSR_WWDGRSTF (1u << 30)
#define RCC_CSR_LPWRRSTF (1u << 31)
#define RCC_AHB1ENR_GPIOA (1u << 0)
#define RCC_AHB1ENR_GPIOB (1u << 1)
#define RCC_AHB1ENR_GPIOC (1u << 2)
#define RCC_APB1ENR_TIM2 (1u << 0)
#define RCC_APB1ENR_TIM3 (1u << 1)
#define RCC_APB1ENR_TIM4 (1u << 2)
#define RCC_APB1ENR_TIM5 (1u << 3)
#define RCC_APB1ENR_USART2 (1u << 17)
#define RCC_APB1ENR_DAC (1u << 29)
#define RCC_APB2ENR_USART1 (1u << 4)
#define RCC_APB2ENR_SYSCFG (1u << 14)

/* -- flash interface (0x4002 3C00) ---------------------------------------------------- */
#define FLASH_ACR 0x40023C00u
#define FLASH_ACR_LATENCY_MASK 0x7u
#define FLASH_ACR_PRFTEN (1u << 8)
#define FLASH_ACR_ICEN (1u << 9)
#define FLASH_ACR_DCEN (1u << 10)

/* -- GPIO (A 0x4002 0000, one port every 0x400) ---------------------------------------- */
#define GPIOA 0x40020000u
#define GPIOB 0x40020400u
#define GPIOC 0x40020800u
#define GPIO_MODER(p) ((p) + 0x00u)
#define GPIO_OTYPER(p) ((p) + 0x04u)
#define GPIO_OSPEEDR(p) ((p) + 0x08u)
#define GPIO_PUPDR(p) ((p) + 0x0Cu)
#define GPIO_IDR(p) ((p) + 0x10u)
#define GPIO_ODR(p) ((p) + 0x14u)
#define GPIO_BSRR(p) ((p) + 0x18u)
#define GPIO_AFRL(p) ((p) + 0x20u)
#define GPIO_AFRH(p) ((p) + 0x24u)
#define GPIO_MODE_INPUT 0u
#define GPIO_MODE_OUTPUT 1u
#define GPIO_MODE_AF 2u
#define GPIO_MODE_ANALOG 3u
#define GPIO_PULL_UP 1u
#define GPIO_BSRR_SET(pin) (1u << (pin))
#define GPIO_BSRR_RESET(pin) (1u << ((pin) + 16u))

/* -- SYSCFG (0x4001 3800), EXTI (0x4001 3C00) ------------------------------------------ */
#define SYSCFG_EXTICR(n) (0x40013808u + 4u * (n)) /* n = 0..3: EXTICR1..4, 4 bits per line */
#define SYSCFG_PORT_C 2u
#define EXTI_IMR 0x40013C00u
#define EXTI_RTSR 0x40013C08u
#define EXTI_FTSR 0x40013C0Cu
#define EXTI_SWIER 0x40013C10u
#define EXTI_PR 0x40013C14u

/* -- general-purpose timers TIM2 (32 bit), TIM3, TIM4 (16 bit), TIM5 (32 bit) ----------- */
#define TIM2 0x40000000u
#define TIM3 0x40000400u
#define TIM4 0x40000800u
#define TIM5 0x40000C00u
#define TIM_CR1(t) ((t) + 0x00u)
#define TIM_CR2(t) ((t) + 0x04u)
#define TIM_SMCR(t) ((t) + 0x08u)
#define TIM_DIER(t) ((t) + 0x0Cu)
#define TIM_SR(t) ((t) + 0x10u)
#define TIM_EGR(t) ((t) + 0x14u)
#define TIM_CCMR1(t) ((t) + 0x18u)
#define TIM_CCER(t) ((t) + 0x20u)
#define TIM_CNT(t) ((t) + 0x24u)
#define TIM_PSC(t) ((t) + 0x28u)
#define TIM_ARR(t) ((t) + 0x2Cu)
#define TIM_CCR1(t) ((t) + 0x34u)
#define TIM_CR1_CEN (1u << 0)
#define TIM_CR1_ARPE (1u << 7)
#define TIM_CR2_MMS_UPDATE (0x2u << 4)   /* TRGO on each update event */
#define TIM_SMCR_SMS_ENCODER3 0x3u       /* count on both edges of TI1 and TI2 */
#define TIM_SMCR_SMS_EXTERNAL1 0x7u      /* count the rising edges of TRGI */
#define TIM_SMCR_TS_ITR2 (0x2u << 4)     /* TIM4's ITR2 is TIM3's TRGO (RM0090 18.3.15) */
#define TIM_EGR_UG (1u << 0)
#define TIM_CCMR1_CC1S_TI1 (0x1u << 0)
#define TIM_CCMR1_CC2S_TI2 (0x1u << 8)
#define TIM_CCMR1_IC1F_N8 (0x3u << 4)    /* input filter: 8 samples at f_CK_INT */
#define TIM_CCMR1_IC2F_N8 (0x3u << 12)
#define TIM_CCMR1_OC1M_PWM1 (0x6u << 4)
#define TIM_CCMR1_OC1PE (1u << 3)
#define TIM_CCER_CC1E (1u << 0)

/* -- IWDG (0x4000 3000) ---------------------------------------------------------------- */
#define IWDG_KR 0x40003000u
#define IWDG_PR 0x40003004u
#define IWDG_RLR 0x40003008u
#define IWDG_SR 0x4000300Cu
#define IWDG_KEY_START 0xCCCCu
#define IWDG_KEY_ACCESS 0x5555u
#define IWDG_KEY_RELOAD 0xAAAAu
#define IWDG_SR_PVU (1u << 0)
#define IWDG_SR_RVU (1u << 1)

/* -- USART1 (0x4001 1000, APB2), USART2 (0x4000 4400, APB1) ---------------------------- */
#define USART1 0x40011000u
#define USART2 0x40004400u
#define USART_SR(u) ((u) + 0x00u)
#define USART_DR(u) ((u) + 0x04u)
#define USART_BRR(u) ((u) + 0x08u)
#define USART_CR1(u) ((u) + 0x0Cu)
#define USART_SR_PE (1u << 0)
#define USART_SR_FE (1u << 1)
#define USART_SR_NF (1u << 2)
#define USART_SR_ORE (1u << 3)
#define USART_SR_RXNE (1u << 5)
#define USART_SR_TXE (1u << 7)
#define USART_SR_ERRORS (USART_SR_PE | USART_SR_FE | USART_SR_NF | USART_SR_ORE)
#define USART_CR1_RE (1u << 2)
#define USART_CR1_TE (1u << 3)
#define USART_CR1_RXNEIE (1u << 5)
#define USART_CR1_TXEIE (1u << 7)
#define USART_CR1_UE (1u << 13)

/* -- DAC (0x4000 7400) ----------------------------------------------------------------- */
#define DAC_CR 0x40007400u
#define DAC_DHR12R1 0x40007408u
#define DAC_CR_EN1 (1u << 0)

/* -- Cortex-M4 core peripherals ------------------------------------------------------- */
#define SYST_CSR 0xE000E010u
#define SYST_RVR 0xE000E014u
#define SYST_CVR 0xE000E018u
#define SYST_CSR_ENABLE_TICKINT_CPU 7u
#define NVIC_ISER(n) (0xE000E100u + 4u * (n))
#define NVIC_ICER(n) (0xE000E180u + 4u * (n))
#define SCB_AIRCR 0xE000ED0Cu
#define SCB_AIRCR_SYSRESETREQ 0x05FA0004u
#define SCB_DEMCR 0xE000EDFCu
#define SCB_DEMCR_TRCENA (1u << 24)
#define DWT_CTRL 0xE0001000u
#define DWT_CYCCNT 0xE0001004u
#define DWT_CTRL_CYCCNTENA (1u << 0)
#define DBGMCU_APB1_FZ 0xE0042008u
#define DBGMCU_IWDG_STOP (1u << 12)

/* -- interrupt numbers (RM0090 table 61) ------------------------------------------------ */
#define IRQ_EXTI0 6u
#define IRQ_EXTI1 7u
#define IRQ_USART1 37u
#define IRQ_USART2 38u
#define IRQ_EXTI15_10 40u

#endif
