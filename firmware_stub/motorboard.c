#include "motorboard.h"

void mb_speed_packet(const uint16_t pwm[4], uint8_t out[MB_PACKET_SIZE])
{
    /* 40 bits: header 001 in bits 39..37, motor 1 in 36..28, ..., motor 4 in 9..1, bit 0 zero */
    uint64_t bits = (uint64_t)1u << 37;
    for (int m = 0; m < 4; ++m) {
        /* a value with any bit beyond the 9-bit field set saturates at 511 */
        uint64_t v = (pwm[m] & ~MB_PWM_MAX) != 0u ? MB_PWM_MAX : pwm[m];
        bits |= v << (28 - 9 * m);
    }
    for (int i = 0; i < MB_PACKET_SIZE; ++i) {
        out[i] = (uint8_t)(bits >> (32 - 8 * i));
    }
}

int mb_parse_speed_packet(const uint8_t in[MB_PACKET_SIZE], uint16_t pwm[4])
{
    uint64_t bits = 0;
    for (int i = 0; i < MB_PACKET_SIZE; ++i) {
        bits = (bits << 8) | in[i];
    }
    if ((bits >> 37) != 1u || (bits & 1u) != 0u) {
        return -1;
    }
    for (int m = 0; m < 4; ++m) {
        pwm[m] = (uint16_t)((bits >> (28 - 9 * m)) & MB_PWM_MAX);
    }
    return 0;
}
