/*
 * CRC-32/ISO-HDLC (zlib's crc32): reflected polynomial 0xEDB88320, initial value and
 * final XOR 0xFFFFFFFF; check value rig_crc32("123456789") = 0xCBF43926.
 *
 * RIG_CRC32_TABLE picks the method at build time: 16 (default) a 16-entry table of
 * 64 bytes, two lookups per byte; 256 a 1 KiB table, one lookup per byte; 0 bitwise,
 * no table, eight shifts per byte. firmware/README.md has the measured sizes and
 * speeds behind the default.
 */
#ifndef RIG_CRC32_H
#define RIG_CRC32_H

#include <stddef.h>
#include <stdint.h>

#ifndef RIG_CRC32_TABLE
#define RIG_CRC32_TABLE 16
#endif

/* Continue a CRC over `length` more bytes: start with crc = 0 (the value of no data). */
uint32_t rig_crc32_update(uint32_t crc, const uint8_t *data, size_t length);

/* The CRC-32 of `length` bytes. */
uint32_t rig_crc32(const uint8_t *data, size_t length);

#endif
