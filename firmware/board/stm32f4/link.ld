/*
 * Memory layout of the STM32F405/407 (QEMU's netduinoplus2): 1 MiB flash at 0x08000000
 * (aliased at 0 when booting from flash), 128 KiB SRAM at 0x20000000 (the 64 KiB CCM is
 * not used). Vector table first in flash; .data copied and .bss zeroed by
 * reset_handler; .noinit (the reset record) kept across resets; STACK_SIZE reserved at
 * the top of RAM and checked at link time.
 */
MEMORY
{
    FLASH (rx)  : ORIGIN = 0x08000000, LENGTH = 1024K
    SRAM  (rwx) : ORIGIN = 0x20000000, LENGTH = 128K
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
