/* An LD_PRELOAD shim that steps a process's wall clock, as an NTP step would.
 *
 * clock_gettime(CLOCK_REALTIME, CLOCK_REALTIME_COARSE), gettimeofday() and time() return the real
 * wall clock plus an offset in seconds (a decimal number, e.g. "5" or "-2.5") read from the file
 * named by $SKYNET_CLOCK_OFFSET_FILE, re-read at most once per second of the monotonic clock (so
 * a step takes effect within 1 s). The monotonic clocks are left alone: a process's timers keep
 * running; only what it believes the time of day is jumps. Every change of the offset is written
 * to stderr as "clockshim: offset OLD -> NEW s", so the jump is visible in the process's own log.
 *
 * Build: gcc -shared -fPIC -O2 -o clockshim.so clockshim.c -ldl
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <sys/time.h>
#include <time.h>

#define REREAD_NS 1000000000LL  /* re-read the offset file at most once per second */

typedef int (*clock_gettime_fn)(clockid_t, struct timespec *);
static clock_gettime_fn real_clock_gettime;
static pthread_mutex_t lock = PTHREAD_MUTEX_INITIALIZER;
static long long offset_ns;          /* current offset */
static long long next_read_ns = -1;  /* monotonic time of the next read of the file */

static void init_real(void) {
    if (!real_clock_gettime)
        real_clock_gettime = (clock_gettime_fn)dlsym(RTLD_NEXT, "clock_gettime");
}

static long long current_offset_ns(void) {
    struct timespec m;
    init_real();
    real_clock_gettime(CLOCK_MONOTONIC, &m);
    long long now = (long long)m.tv_sec * 1000000000LL + m.tv_nsec;
    pthread_mutex_lock(&lock);
    if (next_read_ns < 0 || now >= next_read_ns) {
        next_read_ns = now + REREAD_NS;
        const char *path = getenv("SKYNET_CLOCK_OFFSET_FILE");
        FILE *f = path ? fopen(path, "r") : NULL;
        double s;
        if (f) {
            if (fscanf(f, "%lf", &s) == 1) {
                long long n = (long long)(s * 1e9);
                if (n != offset_ns)
                    fprintf(stderr, "clockshim: offset %.3f -> %.3f s\n", offset_ns / 1e9, n / 1e9);
                offset_ns = n;
            }
            fclose(f);
        }
    }
    long long o = offset_ns;
    pthread_mutex_unlock(&lock);
    return o;
}

static void shift(struct timespec *ts, long long off) {
    long long t = (long long)ts->tv_sec * 1000000000LL + ts->tv_nsec + off;
    ts->tv_sec = (time_t)(t / 1000000000LL);
    ts->tv_nsec = (long)(t % 1000000000LL);
    if (ts->tv_nsec < 0) {
        ts->tv_nsec += 1000000000L;
        ts->tv_sec -= 1;
    }
}

int clock_gettime(clockid_t clk, struct timespec *ts) {
    init_real();
    int rc = real_clock_gettime(clk, ts);
    if (rc == 0 && (clk == CLOCK_REALTIME || clk == CLOCK_REALTIME_COARSE))
        shift(ts, current_offset_ns());
    return rc;
}

int gettimeofday(struct timeval *tv, void *tz) {
    struct timespec ts;
    (void)tz;
    if (clock_gettime(CLOCK_REALTIME, &ts) != 0)
        return -1;
    tv->tv_sec = ts.tv_sec;   /* glibc declares tv nonnull */
    tv->tv_usec = ts.tv_nsec / 1000;
    return 0;
}

time_t time(time_t *out) {
    struct timespec ts;
    clock_gettime(CLOCK_REALTIME, &ts);
    if (out)
        *out = ts.tv_sec;
    return ts.tv_sec;
}
