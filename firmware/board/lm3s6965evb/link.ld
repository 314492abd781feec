/*
 * Memory layout of the LM3S6965 (Stellaris LM3S6965 evaluation board, as QEMU's
 * lm3s6965evb emulates it): 256 KiB flash at 0, 64 KiB SRAM at 0x20000000. The vector
 * table comes first in flash; initialised data is copied from flash to RAM and .bss
 * zeroed by reset_handler (startup.c); .noinit (the reset record, rig_reset.h) is
 * neither: it keeps what it held before a reset. The stack grows down from the top of
 * RAM, with STACK_SIZE bytes reserved below it so that data, bss and stack are checked
 * to fit.
 */
MEMORY
{
    FLASH (rx)  : ORIGIN = 0x00000000, LENGTH = 256K
    SRAM  (rwx) : ORIGIN = 0x20000000, LENGTH = 64K
}

STACK_SIZE = 2048;

ENTRY(reset_handler)

SECTIONS
{
    .text :
    {
        KEEP(*(.vectors))
        *(.text .text.*)
        *(.rodata .rodata.*)
        . = ALIGN(4);
    } > FLASH

    .ARM.exidx : { *(.ARM.exidx* .gnu.linkonce.armexidx.*) } > FLASH

    .data :
    {
        . = ALIGN(4);
        _data_start = .;
        *(.data .data.*)
        . = ALIGN(4);
        _data_end = .;
    } > SRAM AT > FLASH
    _data_load = LOADADDR(.data);

    .noinit (NOLOAD) :
    {
        . = ALIGN(4);
        *(.noinit .noinit.*)
        . = ALIGN(4);
    } > SRAM

    .bss (NOLOAD) :
    {
        . = ALIGN(4);
        _bss_start = .;
        *(.bss .bss.* COMMON)
        . = ALIGN(4);
        _bss_end = .;
    } > SRAM

    .stack (NOLOAD) :
    {
        . = ALIGN(8);
        . = . + STACK_SIZE;
    } > SRAM

    _stack_top = ORIGIN(SRAM) + LENGTH(SRAM);
    ASSERT(_bss_end + STACK_SIZE <= _stack_top, "data, bss and stack do not fit in SRAM")
}
