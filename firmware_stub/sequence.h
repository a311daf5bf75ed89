/*
 * The operator's commands and the flight sequence of the drone HAL. No OS calls.
 *
 * Operator channel (standard input, a FIFO on the drone): a `d` byte anywhere disarms at once,
 * never dropped nor limited (`disarm`, `dd`, `aaaaaaaad` all disarm). `a` arms and `l` lands
 * only as a whole token: delimited by space, '\n', '\r', or the end of the input (the end of
 * the bytes read when no byte follows on the next tick, or the end of file), so `echo a`,
 * `echo -n a` and `printf 'a\r\n'` arm and `disarm`, `land`, `abort` never arm. Any other
 * token is ignored and counted (the HAL reports the count at most once a second).
 *
 * Flight: after the arm (and once the biases are calibrated) the altitude reference ramps
 * from the measured altitude up to the target at FW_CLIMB_RATE, level, with the heading
 * measured at that moment. 'l' ramps it down at FW_LAND_RATE to FW_LAND_FLOOR_M (below the
 * ground, so that the vehicle settles), and the vehicle disarms once on the ground: a sonar
 * height below FW_GROUND_M for FW_GROUND_TICKS ticks, or FW_LAND_TIMEOUT_TICKS ticks after the
 * reference reached its floor.
 */
#ifndef SEQUENCE_H
#define SEQUENCE_H

#include <stddef.h>
#include <stdint.h>

#define OP_ARM 'a'
#define OP_DISARM 'd'
#define OP_LAND 'l'
#define OP_MAX_COMMANDS 8   /* commands kept per tick; more `a`/`l` are dropped (and counted);
                               a `d` clears the list and always has a place */

typedef struct {
    char commands[OP_MAX_COMMANDS];   /* OP_* in the order they came */
    int count;
    int ignored;                      /* tokens that were not a command (and dropped ones) */
    uint8_t first_ignored;            /* the first byte of the first of them */
} op_commands;

/* The token being read, across ticks. */
typedef struct {
    uint64_t len;       /* bytes in it so far (64 bits: no input wraps it) */
    uint8_t first;      /* its first byte; `d` once one came: it disarmed, and is nothing else */
} op_parser;

void op_parser_init(op_parser *p);

/* Parse the operator bytes of a tick, appending to `out` (call op_clear first each tick). */
void op_parse(op_parser *p, const uint8_t *bytes, size_t n, op_commands *out);
/* No byte came on this tick (or the input ended): the token being read is complete. */
void op_end_of_input(op_parser *p, op_commands *out);
void op_clear(op_commands *out);

enum { FLIGHT_IDLE = 0, FLIGHT_CLIMB, FLIGHT_HOLD, FLIGHT_LAND };

typedef struct {
    int phase;
    double target;          /* m, the altitude to climb to (--alt) */
    double dt;              /* s, the control tick */
    double z_ref, psi_ref;
    unsigned ground_ticks;  /* consecutive ticks on the ground while landing */
    unsigned floor_ticks;   /* ticks since the landing reference reached its floor */
} flight;

void flight_init(flight *f, double target_m, double dt);

/* Back to idle (disarmed, or armed and waiting for the measurement). */
void flight_reset(flight *f);

/* Start the climb from the measured altitude z and heading psi. */
void flight_start(flight *f, double z, double psi);

/* Start the landing (from a climb or a hold). */
void flight_land(flight *f);

/* One tick of a started flight: the reference (z, phi, theta, psi, their rates, then their
 * second derivatives). Returns 1 when a landing has ended on the ground: disarm. */
int flight_step(flight *f, int sonar_valid, double sonar_m, double ref[12]);

#endif /* SEQUENCE_H */
