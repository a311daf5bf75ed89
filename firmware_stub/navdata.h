/*
 * The AR.Drone 2.0 navigation board stream (/dev/ttyO1): 60-byte frames of 16-bit
 * little-endian words at about 200 Hz. Word 0 is the size 0x3A; word 29 is the sum of words
 * 1..28 modulo 2^16. The layout, word by word, is in /work/shared/target/ardrone2.md and in
 * firmware_stub/README.md.
 *
 * The parser takes bytes as they come, checks every candidate frame's checksum, and on a bad
 * one resynchronizes on the next 0x3A 0x00 inside the bytes it already holds. No OS calls.
 */
#ifndef NAVDATA_H
#define NAVDATA_H

#include <stddef.h>
#include <stdint.h>

#define NAV_FRAME_SIZE 60
#define NAV_SIZE_WORD 0x3Au
#define NAV_CMD_START 0x01u         /* start streaming */
#define NAV_CMD_STOP 0x02u          /* stop streaming */
#define NAV_CMD_CALIBRATE 0x17u     /* barometer calibration (22-byte reply; not used) */

/* Sonar (word 10): bit 15 is set when the word carries a new echo; Paparazzi's conversion
 * height = ((raw & 0x7FFF) - 880) * 0.00047 m, used below about 2.2 m. */
#define NAV_SONAR_NEW_ECHO 0x8000u
#define NAV_SONAR_ZERO_COUNTS 880
#define NAV_SONAR_M_PER_COUNT 0.00047f
/* The last raw range below 2.2 m: 880 + 4680 counts read 2.19960 m, one more 2.20007 m. Compared
 * in counts, the limit is exact; in metres no count converts to 2.2 m itself. */
#define NAV_SONAR_MAX_COUNTS (NAV_SONAR_ZERO_COUNTS + 4680)

typedef struct {
    uint16_t seq;            /* word 1 */
    uint16_t acc[3];         /* words 2-4: raw accelerometer x, y, z (unsigned) */
    int16_t gyro[3];         /* words 5-7: raw gyro x, y, z (signed) */
    uint16_t temp_acc;       /* word 8 */
    uint16_t temp_gyro;      /* word 9 */
    uint16_t ultrasound;     /* word 10: bit 15 new echo, bits 0-14 raw range */
    uint16_t echo[8];        /* words 11-18: start, end, association, distance, curve time,
                                curve value, curve ref, number of echoes */
    uint32_t sum_echo;       /* words 19-20 */
    int16_t gradient;        /* word 21 */
    uint16_t echo_init;      /* word 22 */
    uint32_t pressure;       /* words 23-24, bytes 0 and 1 swapped back (BMP180 MSB first) */
    uint16_t temp_pressure;  /* word 25, its two bytes swapped back */
    int16_t mag[3];          /* x, y, z (sent as y, x, z in words 26, 27, 28) */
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

/* Sequence numbers: a frame repeating the previous number is stale and dropped; the number
 * wraps from 65535 to 0, which is not a fault. */
typedef struct {
    uint16_t last;
    int have;
    uint32_t repeats;        /* frames dropped for repeating the previous number */
} nav_seq;

void nav_seq_init(nav_seq *s);

/* 0 if the frame repeats the previous sequence number (drop it); else the number of frame
 * periods since the previous fresh frame (1 normally, more when frames were lost; 1 after a
 * jump back or of more than 16; 1 for the first frame). */
unsigned nav_seq_advance(nav_seq *s, uint16_t seq);

/* Sonar height (m) of an ultrasound word, by Paparazzi's conversion. */
float nav_sonar_height(uint16_t ultrasound);

/* 1 if the word carries a new echo whose height is within the range where it is used. */
int nav_sonar_usable(uint16_t ultrasound);

#endif /* NAVDATA_H */
