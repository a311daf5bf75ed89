/*
 * The AR.Drone 2.0 navigation board stream (/dev/ttyO1): 60-byte frames of 16-bit
 * little-endian words at about 200 Hz. Word 0 is the size 0x3A; the last word is the sum of
 * words 1..28 (bytes 2..57), modulo 2^16. Layout in firmware_stub/README.md.
 *
 * The parser takes bytes as they come, checks every candidate frame's checksum, and on a bad
 * one resynchronizes on the next 0x3A 0x00 inside the bytes it already holds.
 */
#ifndef NAVDATA_H
#define NAVDATA_H

#include <stddef.h>
#include <stdint.h>

#define NAV_FRAME_SIZE 60
#define NAV_SIZE_WORD 0x3Au

typedef struct {
    uint16_t seq;
    uint16_t acc[3];        /* raw accelerometer x, y, z */
    int16_t gyro[3];        /* raw gyro x, y, z */
    uint16_t temp_acc;
    uint16_t temp_gyro;
    uint16_t ultrasound;    /* bit 15: echo valid; bits 14..0: first echo */
    uint32_t pressure;      /* byte order restored */
    uint16_t temp_pressure;
    int16_t mag[3];         /* x, y, z (sent y, x, z) */
} nav_frame;

typedef struct {
    uint8_t buf[NAV_FRAME_SIZE];
    size_t len;
    uint32_t frames;         /* good frames */
    uint32_t bad_checksums;  /* candidate frames refused */
    uint32_t skipped_bytes;  /* bytes dropped while looking for a frame start */
} nav_parser;

void nav_parser_init(nav_parser *p);

/* Consumes bytes from data[0..n) until a frame is complete. Returns 1 with *frame filled and
 * *used the bytes consumed, or 0 with *used = n when the bytes end before a frame does. */
int nav_parser_feed(nav_parser *p, const uint8_t *data, size_t n, size_t *used,
                    nav_frame *frame);

/* The checksum word a 60-byte frame must end with. */
uint16_t nav_checksum(const uint8_t frame[NAV_FRAME_SIZE]);

/* Decode a frame whose size word and checksum are known to be right. */
void nav_decode(const uint8_t frame[NAV_FRAME_SIZE], nav_frame *out);

#endif /* NAVDATA_H */
