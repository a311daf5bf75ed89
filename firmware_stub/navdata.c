#include "navdata.h"

#include <string.h>

#define NAV_MAX_GAP 16u

/* Byte-wise reads: the drone's kernel faults on unaligned wider loads. */
static uint16_t u16_at(const uint8_t *b, size_t word)
{
    return (uint16_t)(b[2 * word] | (b[2 * word + 1] << 8));
}

static int16_t s16_at(const uint8_t *b, size_t word)
{
    uint16_t u = u16_at(b, word);
    int16_t s;
    memcpy(&s, &u, sizeof s);
    return s;
}

static uint16_t swap16(uint16_t v)
{
    return (uint16_t)((v >> 8) | (v << 8));
}

void nav_parser_init(nav_parser *p)
{
    memset(p, 0, sizeof *p);
}

uint16_t nav_checksum(const uint8_t frame[NAV_FRAME_SIZE])
{
    uint32_t sum = 0;
    for (size_t w = 1; w <= 28; ++w) {
        sum += u16_at(frame, w);
    }
    return (uint16_t)sum;
}

void nav_decode(const uint8_t frame[NAV_FRAME_SIZE], nav_frame *out)
{
    out->seq = u16_at(frame, 1);
    for (size_t i = 0; i < 3; ++i) {
        out->acc[i] = u16_at(frame, 2 + i);
        out->gyro[i] = s16_at(frame, 5 + i);
    }
    out->temp_acc = u16_at(frame, 8);
    out->temp_gyro = u16_at(frame, 9);
    out->ultrasound = u16_at(frame, 10);
    for (size_t i = 0; i < 8; ++i) {
        out->echo[i] = u16_at(frame, 11 + i);
    }
    out->sum_echo = (uint32_t)u16_at(frame, 19) | ((uint32_t)u16_at(frame, 20) << 16);
    out->gradient = s16_at(frame, 21);
    out->echo_init = u16_at(frame, 22);
    /* words 23-24: a little-endian 32-bit value whose bytes 0 and 1 hold the BMP180's reading
     * MSB first, so those two are swapped back */
    out->pressure = (uint32_t)swap16(u16_at(frame, 23)) | ((uint32_t)u16_at(frame, 24) << 16);
    out->temp_pressure = swap16(u16_at(frame, 25));
    out->mag[1] = s16_at(frame, 26);   /* sent y, x, z */
    out->mag[0] = s16_at(frame, 27);
    out->mag[2] = s16_at(frame, 28);
}

/* Drop the held bytes before the next 0x3A (at least one byte). The callers repeat it while
 * the buffer does not open with the size word 0x3A 0x00, so a 0x3A followed by anything else
 * is dropped by the next call. */
static void resync(nav_parser *p)
{
    size_t i = 1;
    while (i < p->len && p->buf[i] != NAV_SIZE_WORD) {
        ++i;
    }
    p->skipped_bytes += (uint32_t)i;
    memmove(p->buf, p->buf + i, p->len - i);
    p->len -= i;
}

static int bad_start(const nav_parser *p)
{
    return (p->len >= 1 && p->buf[0] != NAV_SIZE_WORD) || (p->len >= 2 && p->buf[1] != 0);
}

int nav_parser_feed(nav_parser *p, const uint8_t *data, size_t n, size_t *used,
                    nav_frame *frame)
{
    for (size_t k = 0; k < n; ++k) {
        p->buf[p->len++] = data[k];
        while (bad_start(p)) {   /* the size word 0x3A 0x00 opens every frame */
            resync(p);
        }
        if (p->len < NAV_FRAME_SIZE) {
            continue;
        }
        if (nav_checksum(p->buf) == u16_at(p->buf, 29)) {
            nav_decode(p->buf, frame);
            p->frames++;
            p->len = 0;
            *used = k + 1;
            return 1;
        }
        p->bad_checksums++;
        do {
            resync(p);
        } while (bad_start(p));
    }
    *used = n;
    return 0;
}

void nav_seq_init(nav_seq *s)
{
    memset(s, 0, sizeof *s);
}

unsigned nav_seq_advance(nav_seq *s, uint16_t seq)
{
    uint16_t gap = (uint16_t)(seq - s->last);   /* modulo 2^16: 65535 -> 0 is a gap of 1 */
    if (!s->have) {   /* the first frame: one period */
        s->have = 1;
        s->last = seq;
        return 1u;
    }
    if (gap == 0) {
        s->repeats++;
        return 0;
    }
    s->last = seq;
    return gap <= NAV_MAX_GAP ? gap : 1u;
}

float nav_sonar_height(uint16_t ultrasound)
{
    return (float)((int)(ultrasound & 0x7FFFu) - NAV_SONAR_ZERO_COUNTS) * NAV_SONAR_M_PER_COUNT;
}

int nav_sonar_usable(uint16_t ultrasound)
{
    /* below 880 counts the height is negative: no surface is there, the reading is wrong */
    return (ultrasound & NAV_SONAR_NEW_ECHO) != 0
           && (int)(ultrasound & 0x7FFFu) >= NAV_SONAR_ZERO_COUNTS
           && (int)(ultrasound & 0x7FFFu) <= NAV_SONAR_MAX_COUNTS;
}
