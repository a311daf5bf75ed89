/*
 * The AR.Drone 2.0 HAL: the boards' protocols (/work/shared/target/ardrone2.md), on top of the
 * platform layer (platform.h), which alone knows the OS.
 *
 * - Motor board (default /dev/ttyO0, 115200 baud): the init handshake, then a speed packet
 *   every tick; the cut-out line (GPIO 176) read every tick.
 * - Navigation board (default /dev/ttyO1, 460800 baud): 0x02 stop, drain, 0x01 start, then at
 *   most FW_NAV_BYTES_PER_TICK bytes a tick, each read behind a poll with timeout 0.
 * - GPIO (default /dev/gpio): values written, never directions (the stock system leaves the
 *   pins as they must be; a direction of 0 would make an output an undriven input).
 * - Operator (standard input): polled with timeout 0, parsed by op_parse.
 */
#include <stdio.h>
#include <string.h>

#include "estimator.h"
#include "failsafe.h"
#include "fw_config.h"
#include "hal.h"
#include "motorboard.h"
#include "navdata.h"
#include "platform.h"

#define GPIO_MOTOR_SELECT_1 171   /* 171..174 select board motors 1..4 (outputs) */
#define GPIO_CUTOUT_RESET 175     /* resets the cut-out flip-flop (output) */
#define GPIO_CUTOUT 176           /* the cut-out line (input): 1 when the board cut the motors */
#define GPIO_NAVBOARD_RESET 177   /* high: the navboard runs (output) */

#define NAV_DRAIN_QUIET_MS 20     /* the drain ends after this long without a byte */
#define NAV_DRAIN_MAX_BYTES 8192  /* or after this many bytes */
#define OP_BYTES_PER_TICK 64
#define WRITE_TIMEOUT_MS 20

static int motor_fd = -1, nav_fd = -1, gpio_fd = -1;
static int stdin_open = 1;
static nav_parser parser;
static nav_seq seq;
static estimator est;
static unsigned stale_ticks = 0;
static int cut_tripped = 0;   /* the last reading of GPIO 176 */

static int gpio_set(int pin, int value)
{
    if (plat_gpio_write(gpio_fd, pin, value) < 0) {
        fprintf(stderr, "hal_ardrone2: GPIO %d <- %d failed: %s\n", pin, value, plat_error());
        return -1;
    }
    return 0;
}

static int gpio_select_all(int value)
{
    for (int m = 0; m < 4; ++m) {
        if (gpio_set(GPIO_MOTOR_SELECT_1 + m, value) < 0) {
            return -1;
        }
    }
    return 0;
}

static int motor_send(uint8_t b)
{
    return plat_write(motor_fd, &b, 1, WRITE_TIMEOUT_MS);
}

/* Exactly n reply bytes, each awaited with a poll timeout. */
static int motor_reply(uint8_t *b, size_t n)
{
    size_t got = 0;
    while (got < n) {
        if (plat_wait_readable(motor_fd, FW_REPLY_TIMEOUT_MS) != 1) {
            return -1;
        }
        long r = plat_read(motor_fd, b + got, n - got);
        if (r == -2) {
            continue;
        }
        if (r <= 0) {
            return -1;
        }
        got += (size_t)r;
    }
    return 0;
}

static int motor_command(uint8_t cmd, uint8_t *reply, size_t n, const char *what)
{
    if (motor_send(cmd) < 0 || motor_reply(reply, n) < 0) {
        fprintf(stderr, "hal_ardrone2: motor board: no reply to %s (0x%02x)\n", what, cmd);
        return -1;
    }
    return 0;
}

/* Sleep `ns` on the monotonic clock; 0, or HAL_STOPPED if a stop signal came. */
static int hold(plat_ns ns)
{
    plat_sleep_until(plat_now() + ns);
    return plat_stop_requested() ? HAL_STOPPED : HAL_OK;
}

/* The motor board's init handshake (ardrone2.md, "Motors"). */
static int motors_init(void)
{
    uint8_t reply[2];
    int rc;
    if (gpio_set(GPIO_CUTOUT_RESET, 0) < 0) {   /* reset the cut-out flip-flop: ~2 s low */
        return HAL_DEVICE_ERROR;
    }
    if ((rc = hold(FW_CUTOUT_RESET_NS)) != HAL_OK) {
        return rc;
    }
    if (gpio_set(GPIO_CUTOUT_RESET, 1) < 0 || gpio_select_all(1) < 0) {
        return HAL_DEVICE_ERROR;
    }
    for (int m = 0; m < 4; ++m) {               /* address each motor in turn */
        if (gpio_set(GPIO_MOTOR_SELECT_1 + m, 0) < 0) {
            return HAL_DEVICE_ERROR;
        }
        if (motor_command(MB_CMD_QUERY, reply, 2, "the query") < 0) {
            return HAL_DEVICE_ERROR;
        }
        if (reply[0] != MB_CMD_QUERY || reply[1] != 0x00) {
            fprintf(stderr, "hal_ardrone2: motor %d answers 0x%02x 0x%02x to 0xe0, not 0xe0 0x00\n",
                    m + 1, reply[0], reply[1]);
            return HAL_DEVICE_ERROR;
        }
        if (motor_command((uint8_t)(m + 1), reply, 1, "its number") < 0
            || gpio_set(GPIO_MOTOR_SELECT_1 + m, 1) < 0) {
            return HAL_DEVICE_ERROR;
        }
    }
    if (gpio_select_all(0) < 0) {                /* all selected: multicast */
        return HAL_DEVICE_ERROR;
    }
    for (int i = 0; i < 5; ++i) {
        if (motor_command(MB_CMD_MULTICAST, reply, 1, "the multicast start") < 0) {
            return HAL_DEVICE_ERROR;
        }
    }
    if (gpio_set(GPIO_CUTOUT_RESET, 0) < 0 || gpio_set(GPIO_CUTOUT_RESET, 1) < 0) {
        return HAL_DEVICE_ERROR;
    }
    return HAL_OK;
}

/* Stop the stream and drop what it had sent; bounded in bytes, each wait a poll. */
static int navboard_stop_and_drain(void)
{
    uint8_t cmd = NAV_CMD_STOP, buf[256];
    long total = 0;
    if (plat_write(nav_fd, &cmd, 1, WRITE_TIMEOUT_MS) < 0) {
        return -1;
    }
    while (total < NAV_DRAIN_MAX_BYTES && plat_wait_readable(nav_fd, NAV_DRAIN_QUIET_MS) == 1) {
        long r = plat_read(nav_fd, buf, sizeof buf);
        if (r == -2) {
            continue;
        }
        if (r <= 0) {
            return -1;
        }
        total += r;
    }
    return 0;
}

static void close_all(void)
{
    plat_close(motor_fd);
    plat_close(nav_fd);
    plat_close(gpio_fd);
    motor_fd = nav_fd = gpio_fd = -1;
}

static int ard_open(hal *h, const hal_devices *d)
{
    uint8_t start = NAV_CMD_START;
    int lock, rc;
    (void)h;
    lock = plat_lock(d->lock);
    if (lock != 0) {
        fprintf(stderr, lock > 0 ? "asmc-firmware: another instance holds %s\n"
                                 : "asmc-firmware: cannot lock %s\n", d->lock);
        return lock > 0 ? HAL_BUSY : HAL_DEVICE_ERROR;
    }
    if ((gpio_fd = plat_gpio_open(d->gpio)) < 0
        || (motor_fd = plat_serial_open(d->motors, 115200)) < 0
        || (nav_fd = plat_serial_open(d->navboard, 460800)) < 0) {
        const char *which = gpio_fd < 0 ? d->gpio : motor_fd < 0 ? d->motors : d->navboard;
        fprintf(stderr, "hal_ardrone2: cannot open %s: %s\n", which, plat_error());
        close_all();
        return HAL_DEVICE_ERROR;
    }
    stdin_open = 1;
    nav_parser_init(&parser);
    nav_seq_init(&seq);
    estimator_init(&est);
    stale_ticks = 0;
    cut_tripped = 0;
    if (gpio_set(GPIO_NAVBOARD_RESET, 1) < 0) {   /* high: running (never a low pulse) */
        close_all();
        return HAL_DEVICE_ERROR;
    }
    if (navboard_stop_and_drain() < 0) {
        fprintf(stderr, "hal_ardrone2: navboard on %s: cannot stop and drain it\n", d->navboard);
        close_all();
        return HAL_DEVICE_ERROR;
    }
    if ((rc = motors_init()) != HAL_OK) {
        close_all();
        return rc;
    }
    if (plat_write(nav_fd, &start, 1, WRITE_TIMEOUT_MS) < 0) {
        fprintf(stderr, "hal_ardrone2: navboard on %s: cannot start it\n", d->navboard);
        close_all();
        return HAL_DEVICE_ERROR;
    }
    fprintf(stderr, "hal_ardrone2: motor board ready, navboard streaming; calibrating for %d "
            "frames, keep the vehicle still\n", FW_CALIBRATION_SAMPLES);
    return HAL_OK;
}

/* The navboard bytes of one tick, at most FW_NAV_BYTES_PER_TICK, each read behind a poll with
 * timeout 0: a stream that never pauses cannot hold the loop even if O_NONBLOCK is ignored.
 * Returns the fresh frames seen, or -1 on a device error. */
static int read_navboard(void)
{
    uint8_t buf[FW_NAV_BYTES_PER_TICK];
    size_t budget = sizeof buf;
    int fresh = 0;
    while (budget > 0 && plat_wait_readable(nav_fd, 0) == 1) {
        long n = plat_read(nav_fd, buf, budget);
        size_t off = 0, used;
        nav_frame f;
        if (n == -2) {
            break;
        }
        if (n <= 0) {
            return -1;
        }
        budget -= (size_t)n;
        while (off < (size_t)n && nav_parser_feed(&parser, buf + off, (size_t)n - off, &used, &f)) {
            unsigned periods = nav_seq_advance(&seq, f.seq);
            off += used;
            if (periods == 0) {   /* repeats the previous sequence number: stale, dropped */
                continue;
            }
            estimator_update(&est, &f, FW_NAV_PERIOD_S * (float)periods);
            ++fresh;
        }
    }
    return fresh;
}

static void read_operator(op_commands *ops)
{
    uint8_t buf[OP_BYTES_PER_TICK];
    op_clear(ops);
    if (!stdin_open || plat_wait_readable(PLAT_STDIN, 0) != 1) {
        return;
    }
    long n = plat_read(PLAT_STDIN, buf, sizeof buf);
    if (n == -2) {
        return;
    }
    if (n <= 0) {   /* end of file: no operator any more (the motors stay as they are) */
        stdin_open = 0;
        fprintf(stderr, "hal_ardrone2: standard input closed; no more operator commands\n");
        return;
    }
    op_parse(buf, (size_t)n, ops);
    if (ops->ignored > 0) {
        fprintf(stderr, "hal_ardrone2: ignored %d byte(s) on standard input, the first 0x%02x; "
                "a arms, d disarms, l lands\n", ops->ignored, ops->first_ignored);
    }
}

static int ard_read(hal *h, hal_inputs *in)
{
    int cut = 0, fresh;
    (void)h;
    if ((fresh = read_navboard()) < 0) {
        fprintf(stderr, "hal_ardrone2: navboard read failed: %s\n", plat_error());
        return -1;
    }
    stale_ticks = fresh > 0 ? 0 : stale_ticks + 1;
    if (plat_gpio_read(gpio_fd, GPIO_CUTOUT, &cut) < 0) {
        fprintf(stderr, "hal_ardrone2: GPIO %d read failed: %s\n", GPIO_CUTOUT, plat_error());
        return -1;
    }
    read_operator(&in->ops);
    const double y[FW_N_MEASUREMENT] = {est.z, est.phi, est.theta, est.psi,
                                        est.dz, est.dphi, est.dtheta, est.dpsi};
    memcpy(in->y, y, sizeof y);
    in->has_reference = 0;
    in->ready = est.calibrated >= FW_CALIBRATION_SAMPLES;
    in->stale_ticks = stale_ticks;
    in->acc_tilt_frames = est.acc_tilt_frames;
    cut_tripped = cut != 0;
    in->faults = cut ? FW_STATUS_CUTOUT : 0u;
    in->sonar_valid = est.sonar_valid;
    in->sonar_m = est.sonar_m;
    return 1;
}

static int ard_write(hal *h, const hal_outputs *out)
{
    uint8_t packet[MB_PACKET_SIZE];
    (void)h;
    mb_speed_packet(out->pwm, packet);   /* sent every tick: the board stops without them */
    return plat_write(motor_fd, packet, sizeof packet, WRITE_TIMEOUT_MS);
}

/* A fresh arm after the cut-out tripped: reset its flip-flop (175 low, then high, as at the
 * end of the init), or the line would stay tripped until a restart. If a motor is still
 * blocked, 176 trips again and the failsafe stops the motors again. */
static int ard_armed(hal *h, uint32_t *faults)
{
    int cut = 0;
    (void)h;
    if (!cut_tripped) {
        return 0;
    }
    fprintf(stderr, "hal_ardrone2: resetting the cut-out flip-flop (GPIO %d)\n", GPIO_CUTOUT_RESET);
    if (gpio_set(GPIO_CUTOUT_RESET, 0) < 0 || gpio_set(GPIO_CUTOUT_RESET, 1) < 0
        || plat_gpio_read(gpio_fd, GPIO_CUTOUT, &cut) < 0) {
        return -1;
    }
    cut_tripped = cut != 0;
    *faults = (*faults & ~FW_STATUS_CUTOUT) | (cut ? FW_STATUS_CUTOUT : 0u);
    return 0;
}

static void ard_close(hal *h)
{
    hal_outputs stop;
    memset(&stop, 0, sizeof stop);
    if (motor_fd >= 0) {
        (void)ard_write(h, &stop);
    }
    close_all();
}

hal hal_ardrone2 = {"ardrone2", 1, ard_open, ard_read, ard_write, ard_close, ard_armed};
