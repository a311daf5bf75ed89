/*
 * The two mappings between the paper's model and the AR.Drone 2.0's boards, each in this one
 * place (firmware_stub/README.md, "Frames and motors", derives them).
 *
 * 1. The controller's body frame is the paper's: eq. (9) is written with z up, and its
 *    allocation (below eq. 11) makes a positive U2, U3, U4 a positive phi'', theta'', psi''.
 *    Body axes x forward, y left, z up (right-handed), Z-Y-X Euler angles, so
 *      +phi   = right wing down      +p = a right-wing-down roll rate,
 *      +theta = nose down            +q = a nose-down pitch rate,
 *      +psi   = nose left (counter-clockwise seen from above), +r likewise.
 *    The navboard's raw accelerometer and gyro axes are x forward, y left, z up (Paparazzi
 *    negates raw y and z to get its x-forward, y-right, z-down frame), so the raw axes are
 *    the controller's axes as they are: AF_AXIS_* below is the identity, with sign +1.
 *
 * 2. The paper's rotor numbering that U = A F implies in that frame (U2 = F1+F3-F2-F4 is a
 *    roll moment: 1, 3 left and 2, 4 right; U3 = F3+F4-F1-F2 a nose-down moment: 3, 4 rear;
 *    U4 = F1+F4-F2-F3 a nose-left moment: 1, 4 spin clockwise, their drag turning the body
 *    counter-clockwise):
 *      rotor 1 front-left CW, rotor 2 front-right CCW, rotor 3 rear-left CCW,
 *      rotor 4 rear-right CW.
 *    The board's numbering: 1 front-left CW, 2 front-right CCW, 3 rear-right CW,
 *    4 rear-left CCW. So board motor 1 = rotor 1, 2 = rotor 2, 3 = rotor 4, 4 = rotor 3.
 */
#ifndef AIRFRAME_H
#define AIRFRAME_H

#include <stdint.h>

/* Raw sensor axis i feeds controller axis i with sign AF_AXIS_SIGN_i. */
#define AF_AXIS_SIGN_X 1.0f
#define AF_AXIS_SIGN_Y 1.0f
#define AF_AXIS_SIGN_Z 1.0f

/* The board motor of the paper's rotor r is AF_BOARD_MOTOR_OF_ROTOR_r. */
#define AF_BOARD_MOTOR_OF_ROTOR_1 1
#define AF_BOARD_MOTOR_OF_ROTOR_2 2
#define AF_BOARD_MOTOR_OF_ROTOR_3 4
#define AF_BOARD_MOTOR_OF_ROTOR_4 3

/* The controller-frame vector of a raw three-axis reading (accelerometer or gyro), after
 * the raw offsets were removed. */
static inline void airframe_body_from_raw(const float raw[3], float body[3])
{
    body[0] = AF_AXIS_SIGN_X * raw[0];
    body[1] = AF_AXIS_SIGN_Y * raw[1];
    body[2] = AF_AXIS_SIGN_Z * raw[2];
}

/* Reorder per-rotor values (index rotor - 1) into the board's order (index motor - 1). */
static inline void airframe_to_board(const uint16_t rotor[4], uint16_t board[4])
{
    board[AF_BOARD_MOTOR_OF_ROTOR_1 - 1] = rotor[0];
    board[AF_BOARD_MOTOR_OF_ROTOR_2 - 1] = rotor[1];
    board[AF_BOARD_MOTOR_OF_ROTOR_3 - 1] = rotor[2];
    board[AF_BOARD_MOTOR_OF_ROTOR_4 - 1] = rotor[3];
}

#endif /* AIRFRAME_H */
