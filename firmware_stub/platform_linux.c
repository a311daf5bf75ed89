/*
 * The platform on Linux (the AR.Drone 2.0's 2.6.32 and the host). The only file of the
 * firmware that includes an OS header. Syscalls: open, close, read, write, ioctl (termios and
 * the GPIO driver), poll, flock, clock_gettime, clock_nanosleep, rt_sigaction.
 */
#define _DEFAULT_SOURCE
#include "platform.h"

#include "hal.h"

#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <string.h>
#include <sys/file.h>
#include <sys/ioctl.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

/* The GPIO driver's ioctls, magic 'p' (/work/shared/target/ardrone2.md). The kernel reads
 * these structs, so their members look unused here. */
/* cppcheck-suppress unusedStructMember */
struct gpio_direction { int pin; int mode; };
/* cppcheck-suppress unusedStructMember */
struct gpio_data { int pin; int value; };
#define GPIO_SET_DIRECTION _IOW('p', 0, struct gpio_direction)
#define GPIO_READ _IOWR('p', 1, struct gpio_data)
#define GPIO_WRITE _IOW('p', 2, struct gpio_data)

static volatile sig_atomic_t stop_flag = 0;

plat_ns plat_now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (plat_ns)t.tv_sec * PLAT_NS_PER_S + (plat_ns)t.tv_nsec;
}

void plat_sleep_until(plat_ns deadline)
{
    struct timespec t;
    t.tv_sec = (time_t)(deadline / PLAT_NS_PER_S);
    t.tv_nsec = (long)(deadline % PLAT_NS_PER_S);
    while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &t, NULL) == EINTR && !stop_flag) {
    }
}

int plat_serial_open(const char *path, long baud)
{
    /* O_NONBLOCK: the open itself must not wait for a carrier; reads are behind poll anyway,
     * and the navboard's port ignores the flag (Paparazzi), which the reads do not rely on */
    int fd = open(path, O_RDWR | O_NOCTTY | O_NONBLOCK);
    struct termios t;
    speed_t speed = baud == 460800 ? B460800 : B115200;
    if (fd < 0) {
        return -1;
    }
    if (tcgetattr(fd, &t) < 0) {   /* opened, but not a terminal (e.g. /dev/null) */
        int e = errno;
        close(fd);
        errno = e;
        return -2;
    }
    cfmakeraw(&t);                  /* no input or output processing, 8 bits */
    t.c_cflag |= CLOCAL | CREAD;    /* ignore the modem lines; enable the receiver */
    t.c_cc[VMIN] = 1;
    t.c_cc[VTIME] = 0;
    if (cfsetispeed(&t, speed) < 0 || cfsetospeed(&t, speed) < 0
        || tcsetattr(fd, TCSANOW, &t) < 0) {
        int e = errno;
        close(fd);
        errno = e;
        return -2;
    }
    return fd;
}

int plat_wait_readable(int fd, int timeout_ms)
{
    struct pollfd p;
    int r;
    p.fd = fd;
    p.events = POLLIN;
    p.revents = 0;
    do {
        r = poll(&p, 1, timeout_ms);
    } while (r < 0 && errno == EINTR && !stop_flag);
    if (r < 0) {
        return -1;
    }
    if (r == 0) {
        return 0;
    }
    return (p.revents & (POLLIN | POLLHUP)) ? 1 : -1;
}

long plat_read(int fd, uint8_t *buf, size_t n)
{
    ssize_t r = read(fd, buf, n);
    if (r < 0) {
        return (errno == EAGAIN || errno == EINTR) ? -2 : -1;
    }
    return (long)r;
}

int plat_write(int fd, const uint8_t *buf, size_t n, int timeout_ms)
{
    size_t done = 0;
    while (done < n) {
        ssize_t r = write(fd, buf + done, n - done);
        if (r > 0) {
            done += (size_t)r;
            continue;
        }
        if (r < 0 && errno != EAGAIN && errno != EINTR) {
            return -1;
        }
        struct pollfd p;
        p.fd = fd;
        p.events = POLLOUT;
        p.revents = 0;
        if (timeout_ms <= 0 || poll(&p, 1, timeout_ms) <= 0) {
            return -1;
        }
        timeout_ms = 0;   /* one wait per write: a port that stays full is an error */
    }
    return 0;
}

void plat_close(int fd)
{
    if (fd >= 0) {
        close(fd);
    }
}

int plat_gpio_open(const char *path)
{
    return open(path, O_RDWR);
}

int plat_gpio_direction(int fd, int pin, int mode)
{
    struct gpio_direction d;
    d.pin = pin;
    d.mode = mode;
    return ioctl(fd, GPIO_SET_DIRECTION, &d) < 0 ? -1 : 0;
}

int plat_gpio_write(int fd, int pin, int value)
{
    struct gpio_data d;
    d.pin = pin;
    d.value = value;
    return ioctl(fd, GPIO_WRITE, &d) < 0 ? -1 : 0;
}

int plat_gpio_read(int fd, int pin, int *value)
{
    struct gpio_data d;
    d.pin = pin;
    d.value = 0;
    if (ioctl(fd, GPIO_READ, &d) < 0) {
        return -1;
    }
    *value = d.value;
    return 0;
}

int plat_lock(const char *path)
{
    /* the descriptor stays open (and the lock held) until the process ends */
    int fd = open(path, O_RDWR | O_CREAT, 0644);
    if (fd < 0) {
        return -1;
    }
    if (flock(fd, LOCK_EX | LOCK_NB) < 0) {
        int busy = errno == EWOULDBLOCK;
        close(fd);
        return busy ? 1 : -1;
    }
    return 0;
}

static void on_stop(int sig)
{
    (void)sig;
    stop_flag = 1;
}

void plat_catch_stop_signals(void)
{
    struct sigaction a;
    memset(&a, 0, sizeof a);
    a.sa_handler = on_stop;   /* no SA_RESTART: a wait returns at once */
    sigemptyset(&a.sa_mask);
    /* SIGHUP (the telnet session that started it ends), SIGQUIT and SIGPIPE (a reader of
     * stderr or of the log went away) would kill the process with the last speed packet
     * still non-zero; like SIGTERM they stop the loop, which sends zeros and exits */
    const int sigs[] = {SIGTERM, SIGINT, SIGHUP, SIGQUIT, SIGPIPE};
    for (size_t i = 0; i < sizeof sigs / sizeof sigs[0]; ++i) {
        sigaction(sigs[i], &a, NULL);
    }
}

int plat_stop_requested(void)
{
    return stop_flag != 0;
}

const char *plat_error(void)
{
    return strerror(errno);
}

/* The HALs of a Linux build: the drone's boards by default, the simulation frames for PIL. */
hal *const plat_hals[] = {&hal_ardrone2, &hal_sim, NULL};
