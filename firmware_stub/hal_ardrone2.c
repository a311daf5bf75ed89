/*
 * The AR.Drone 2.0 HAL: navigation board on /dev/ttyO1, motor board on /dev/ttyO0, GPIO through
 * /dev/gpio ioctls (protocol facts in README.md). The operator arms with 'a' and disarms with
 * any other key on standard input (the telnet session that started the firmware).
 *
 * Compiled and linked for the target in every build; it has not been run on a vehicle.
 */
#define _DEFAULT_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <stdio.h>
#include <string.h>
#include <sys/ioctl.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "estimator.h"
#include "fw_config.h"
#include "hal.h"
#include "loop.h"
#include "motorboard.h"
#include "navdata.h"

#define MOTOR_DEV "/dev/ttyO0"
#define NAV_DEV "/dev/ttyO1"
#define GPIO_DEV "/dev/gpio"

/* GPIO ioctls of magic 'p'; the kernel reads these structs, so their members look unused here */
/* cppcheck-suppress unusedStructMember */
struct gpio_direction { int pin; int mode; };
/* cppcheck-suppress unusedStructMember */
struct gpio_data { int pin; int value; };
#define GPIO_SET_DIRECTION _IOW('p', 0, struct gpio_direction)
#define GPIO_READ _IOWR('p', 1, struct gpio_data)
#define GPIO_WRITE _IOW('p', 2, struct gpio_data)
#define GPIO_OUTPUT_LOW 0   /* direction mode: output, driven low */
#define GPIO_MOTOR_SELECT_1 171   /* 171..174 select motors 1..4 */
#define GPIO_CUTOUT_RESET 175
#define GPIO_NAVBOARD_RESET 177

#define NAV_CMD_START 0x01u

static int motor_fd = -1, nav_fd = -1, gpio_fd = -1;
static nav_parser parser;
static estimator est;
static double last_frame = -1.0, started = 0.0;
static int arm_requested = 0;

static int gpio_set(int pin, int value)
{
    struct gpio_direction d = {pin, GPIO_OUTPUT_LOW};
    struct gpio_data v = {pin, value};
    if (ioctl(gpio_fd, GPIO_SET_DIRECTION, &d) < 0 || ioctl(gpio_fd, GPIO_WRITE, &v) < 0) {
        return -1;
    }
    return 0;
}

static void sleep_s(double s)
{
    struct timespec t = {(time_t)s, (long)((s - (double)(time_t)s) * 1e9)};
    while (nanosleep(&t, &t) < 0 && errno == EINTR) {
    }
}

static int open_serial(const char *dev, speed_t baud, int flags)
{
    int fd = open(dev, O_RDWR | O_NOCTTY | flags);
    struct termios t;
    if (fd < 0 || tcgetattr(fd, &t) < 0) {
        return -1;
    }
    cfmakeraw(&t);  /* no input or output processing */
    cfsetispeed(&t, baud);
    cfsetospeed(&t, baud);
    if (tcsetattr(fd, TCSANOW, &t) < 0) {
        close(fd);
        return -1;
    }
    return fd;
}

static int motor_send(const uint8_t *b, size_t n)
{
    return write(motor_fd, b, n) == (ssize_t)n ? 0 : -1;
}

static int motor_reply(uint8_t *b, size_t n)
{
    size_t got = 0;
    struct pollfd p = {motor_fd, POLLIN, 0};
    while (got < n && poll(&p, 1, 100) > 0) {
        ssize_t r = read(motor_fd, b + got, n - got);
        if (r <= 0) {
            break;
        }
        got += (size_t)r;
    }
    return got == n ? 0 : -1;
}

/* The motor board's init sequence. */
static int motors_init(void)
{
    uint8_t reply[2];
    if (gpio_set(GPIO_CUTOUT_RESET, 0) < 0) {   /* reset the cut-out flip-flop */
        return -1;
    }
    sleep_s(2.0);
    gpio_set(GPIO_CUTOUT_RESET, 1);
    for (int m = 0; m < 4; ++m) {
        gpio_set(GPIO_MOTOR_SELECT_1 + m, 1);
    }
    for (int m = 0; m < 4; ++m) {
        uint8_t query = MB_CMD_QUERY, id = (uint8_t)(m + 1);
        gpio_set(GPIO_MOTOR_SELECT_1 + m, 0);
        if (motor_send(&query, 1) < 0 || motor_reply(reply, 2) < 0 || reply[0] != MB_CMD_QUERY) {
            fprintf(stderr, "hal_ardrone2: motor %d does not answer\n", m + 1);
            return -1;
        }
        if (motor_send(&id, 1) < 0 || motor_reply(reply, 1) < 0) {
            return -1;
        }
        gpio_set(GPIO_MOTOR_SELECT_1 + m, 1);
    }
    for (int m = 0; m < 4; ++m) {
        gpio_set(GPIO_MOTOR_SELECT_1 + m, 0);
    }
    for (int i = 0; i < 5; ++i) {
        uint8_t multicast = MB_CMD_MULTICAST;
        motor_send(&multicast, 1);
    }
    gpio_set(GPIO_CUTOUT_RESET, 0);
    gpio_set(GPIO_CUTOUT_RESET, 1);
    return 0;
}

static int ard_open(hal *h)
{
    uint8_t start = NAV_CMD_START;
    (void)h;
    gpio_fd = open(GPIO_DEV, O_RDWR);
    motor_fd = open_serial(MOTOR_DEV, B115200, 0);
    nav_fd = open_serial(NAV_DEV, B460800, O_NONBLOCK);
    if (gpio_fd < 0 || motor_fd < 0 || nav_fd < 0) {
        fprintf(stderr, "hal_ardrone2: cannot open %s, %s or %s: %s\n", GPIO_DEV, MOTOR_DEV,
                NAV_DEV, strerror(errno));
        return -1;
    }
    gpio_set(GPIO_NAVBOARD_RESET, 1);
    if (motors_init() < 0 || write(nav_fd, &start, 1) != 1) {
        return -1;
    }
    fcntl(STDIN_FILENO, F_SETFL, fcntl(STDIN_FILENO, F_GETFL) | O_NONBLOCK);
    nav_parser_init(&parser);
    estimator_init(&est);
    started = loop_now();
    return 0;
}

static int ard_read(hal *h, hal_inputs *in)
{
    uint8_t buf[256], key;
    ssize_t n;
    (void)h;
    while ((n = read(nav_fd, buf, sizeof buf)) > 0) {   /* every byte the navboard has sent */
        size_t off = 0, used;
        nav_frame f;
        while (off < (size_t)n && nav_parser_feed(&parser, buf + off, (size_t)n - off, &used, &f)) {
            double now = loop_now();
            float dt = last_frame < 0 ? 0.005f : (float)(now - last_frame);
            estimator_update(&est, &f, dt);
            last_frame = now;
            off += used;
        }
    }
    while (read(STDIN_FILENO, &key, 1) == 1) {
        arm_requested = key == 'a';
    }
    const double y[FW_N_MEASUREMENT] = {est.z, est.phi, est.theta, est.psi,
                                        est.dz, est.dphi, est.dtheta, est.dpsi};
    memcpy(in->y, y, sizeof y);
    memset(in->ref, 0, sizeof in->ref);
    in->ref[0] = FW_HOVER_ALTITUDE_M;
    in->arm = arm_requested;
    in->ready = est.calibrated >= FW_CALIBRATION_SAMPLES;
    in->nav_age = loop_now() - (last_frame < 0 ? started : last_frame);
    return 1;
}

static int ard_write(hal *h, const hal_outputs *out)
{
    uint8_t packet[MB_PACKET_SIZE];
    (void)h;
    mb_speed_packet(out->pwm, packet);   /* sent every tick: the board stops without them */
    return motor_send(packet, sizeof packet);
}

static void ard_close(hal *h)
{
    const uint16_t zero[4] = {0, 0, 0, 0};
    hal_outputs stop;
    memset(&stop, 0, sizeof stop);
    memcpy(stop.pwm, zero, sizeof zero);
    if (motor_fd >= 0) {
        ard_write(h, &stop);
        close(motor_fd);
    }
    if (nav_fd >= 0) {
        close(nav_fd);
    }
    if (gpio_fd >= 0) {
        close(gpio_fd);
    }
}

hal hal_ardrone2 = {"ardrone2", 1, ard_open, ard_read, ard_write, ard_close};
