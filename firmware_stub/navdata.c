#include "navdata.h"

#include <string.h>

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

void nav_parser_init(nav_parser *p)
{
    memset(p, 0, sizeof *p);
}

uint16_t nav_checksum(const uint8_t frame[NAV_FRAME_SIZE])
{
    uint32_t sum = 0;
    for (size_t w = 1; w < NAV_FRAME_SIZE / 2 - 1; ++w) {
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
    /* words 22, 23: the 32-bit pressure with its two halves swapped */
    out->pressure = ((uint32_t)u16_at(frame, 22) << 16) | u16_at(frame, 23);
    out->temp_pressure = u16_at(frame, 24);
    out->mag[1] = s16_at(frame, 25);
    out->mag[0] = s16_at(frame, 26);
    out->mag[2] = s16_at(frame, 27);
}

/* Drop the held bytes up to the next position that could start a frame. */
static void resync(nav_parser *p)
{
    size_t i = 1;
    while (i < p->len && !(p->buf[i] == NAV_SIZE_WORD && (i + 1 == p->len || p->buf[i + 1] == 0))) {
        ++i;
    }
    p->skipped_bytes += (uint32_t)i;
    memmove(p->buf, p->buf + i, p->len - i);
    p->len -= i;
}

int nav_parser_feed(nav_parser *p, const uint8_t *data, size_t n, size_t *used,
                    nav_frame *frame)
{
    for (size_t k = 0; k < n; ++k) {
        p->buf[p->len++] = data[k];
        /* the size word 0x3A 0x00 opens every frame */
        while ((p->len >= 1 && p->buf[0] != NAV_SIZE_WORD) || (p->len >= 2 && p->buf[1] != 0)) {
            resync(p);
        }
        if (p->len < NAV_FRAME_SIZE) {
            continue;
        }
        if (nav_checksum(p->buf) == u16_at(p->buf, NAV_FRAME_SIZE / 2 - 1)) {
            nav_decode(p->buf, frame);
            p->frames++;
            p->len = 0;
            *used = k + 1;
            return 1;
        }
        p->bad_checksums++;
        do {
            resync(p);
        } while ((p->len >= 1 && p->buf[0] != NAV_SIZE_WORD) || (p->len >= 2 && p->buf[1] != 0));
    }
    *used = n;
    return 0;
}
