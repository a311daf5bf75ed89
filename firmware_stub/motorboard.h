/* The AR.Drone 2.0 motor board protocol: speed packets and the init sequence's bytes. */
#ifndef MOTORBOARD_H
#define MOTORBOARD_H

#include <stdint.h>

#define MB_PACKET_SIZE 5
#define MB_PWM_MAX 511u

/* Four 9-bit PWM values (motor 1..4; larger values are clamped to 511) as the 5-byte speed
 * command 001aaaaa aaaabbbb bbbbbccc ccccccdd ddddddd0. */
void mb_speed_packet(const uint16_t pwm[4], uint8_t out[MB_PACKET_SIZE]);

/* The PWM values a speed packet carries; -1 if its header bits are not 001 or its last bit is
 * not 0, else 0. */
int mb_parse_speed_packet(const uint8_t in[MB_PACKET_SIZE], uint16_t pwm[4]);

#define MB_CMD_QUERY 0xE0u      /* sent to one selected motor; it answers 0xE0 0x00 */
#define MB_CMD_MULTICAST 0xA0u  /* sent five times to all motors to start them */
#define MB_CMD_LED 0x60u        /* first byte of the 2-byte LED command */

#endif /* MOTORBOARD_H */
