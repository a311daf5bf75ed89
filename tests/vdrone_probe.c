/* A probe of the virtual drone's interposer: the system calls the contract names, made the way
 * a firmware makes them, with what they returned printed as one line of key=value. */
#include <fcntl.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <sys/ioctl.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

struct pin { int pin; int value; };

static double mono(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + ts.tv_nsec * 1e-9;
}

int main(int argc, char **argv)
{
    if (argc < 4) return 2;
    int gpio = open(argv[3], O_RDWR);
    int m = open(argv[1], O_RDWR | O_NOCTTY | O_NONBLOCK);
    int n = open(argv[2], O_RDWR | O_NOCTTY | O_NONBLOCK);
    if (gpio < 0 || m < 0 || n < 0) { perror("open"); return 1; }
    struct termios tio;
    tcgetattr(m, &tio); cfmakeraw(&tio); tio.c_cflag |= CLOCAL | CREAD; tcsetattr(m, TCSANOW, &tio);
    tcgetattr(n, &tio); cfmakeraw(&tio); tio.c_cflag |= CLOCAL | CREAD; tcsetattr(n, TCSANOW, &tio);
    double t0 = mono();
    struct pin p = { 175, 0 };
    int w = ioctl(gpio, _IOW('p', 2, struct pin), &p);
    struct timespec until;
    clock_gettime(CLOCK_MONOTONIC, &until);
    until.tv_sec += 2;
    clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &until, NULL);
    double t1 = mono();
    p.value = 1;
    ioctl(gpio, _IOW('p', 2, struct pin), &p);
    for (int k = 171; k <= 174; k++) { p.pin = k; p.value = k == 171 ? 0 : 1; ioctl(gpio, _IOW('p', 2, struct pin), &p); }
    unsigned char b = 0xE0, r[2] = {0, 0};
    write(m, &b, 1);
    struct pollfd pf = { m, POLLIN, 0 };
    double t2 = mono();
    int got = poll(&pf, 1, 50);
    double t3 = mono();
    int nr = got > 0 ? (int)read(m, r, 2) : 0;
    struct pin c = { 176, -1 };
    int rd = ioctl(gpio, _IOWR('p', 1, struct pin), &c);
    /* A poll with nothing to come waits its whole timeout, in virtual time. */
    struct pollfd pn = { n, POLLIN, 0 };
    unsigned char stop = 0x02;
    write(n, &stop, 1);
    double t4 = mono();
    char drain[4096];
    if (argc > 4)                      /* "naive": the loop of issue 10's item 3 */
        while (read(n, drain, sizeof drain) > 0) {}
    else
        while (poll(&pn, 1, 0) > 0 && read(n, drain, sizeof drain) > 0) {}
    int idle = poll(&pn, 1, 30);
    double t5 = mono();
    int fl = fcntl(n, F_GETFL);
    printf("write=%d slept=%.6f reply_poll=%d reply_wait=%.6f reply=%02x%02x n=%d cutout=%d rd=%d "
           "idle_poll=%d idle_wait=%.6f nonblock=%d\n", w, t1 - t0, got, t3 - t2, r[0], r[1], nr,
           c.value, rd, idle, t5 - t4, (fl & O_NONBLOCK) != 0);
    return 0;
}
