/* The platform's own scheduling floor, for scripts/bench.py part (f): a minimal cyclictest.
 *
 * A SCHED_FIFO thread (priority 80 when permitted) sleeps to absolute deadlines every PERIOD ns
 * (CLOCK_MONOTONIC, clock_nanosleep TIMER_ABSTIME, memory locked) for SECONDS s and prints one JSON
 * line with the wake-up lateness (wake-up time - deadline) percentiles and counts above 0.1, 0.5,
 * 1 and 2 ms. Compiled code with no Python, no DDS: what it shows late, no node can be on time for.
 *
 * usage: cyclictest SECONDS PERIOD_NS
 */
#define _GNU_SOURCE
#include <sched.h>
#include <stdio.h>
#include <stdlib.h>
#include <sys/mman.h>
#include <time.h>

static long long to_ns(struct timespec t) { return (long long)t.tv_sec * 1000000000LL + t.tv_nsec; }

static int cmp_ll(const void *a, const void *b) {
    long long x = *(const long long *)a, y = *(const long long *)b;
    return (x > y) - (x < y);
}

int main(int argc, char **argv) {
    double seconds = argc > 1 ? atof(argv[1]) : 60.0;
    long period_ns = argc > 2 ? atol(argv[2]) : 1000000L;
    if (seconds <= 0 || period_ns <= 0) {
        fprintf(stderr, "usage: cyclictest SECONDS PERIOD_NS\n");
        return 2;
    }
    struct sched_param sp = {.sched_priority = 80};
    int fifo = sched_setscheduler(0, SCHED_FIFO, &sp) == 0;
    int locked = mlockall(MCL_CURRENT | MCL_FUTURE) == 0;
    long n = (long)(seconds * 1e9 / (double)period_ns);
    long long *late = malloc(sizeof(long long) * (size_t)n);
    if (late == NULL) return 1;
    long over[4] = {0, 0, 0, 0};
    const long long bounds[4] = {100000LL, 500000LL, 1000000LL, 2000000LL};
    struct timespec next, now;
    clock_gettime(CLOCK_MONOTONIC, &next);
    for (long k = 0; k < n; k++) {
        next.tv_nsec += period_ns;
        while (next.tv_nsec >= 1000000000L) {
            next.tv_nsec -= 1000000000L;
            next.tv_sec++;
        }
        clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &next, NULL);
        clock_gettime(CLOCK_MONOTONIC, &now);
        late[k] = to_ns(now) - to_ns(next);
        for (int i = 0; i < 4; i++) over[i] += late[k] > bounds[i];
    }
    qsort(late, (size_t)n, sizeof(long long), cmp_ll);
    printf("{\"fifo\": %s, \"mlock\": %s, \"seconds\": %g, \"period_us\": %.1f, \"wakeups\": %ld, "
           "\"p50_us\": %.1f, \"p99_us\": %.1f, \"p999_us\": %.1f, \"max_us\": %.1f, "
           "\"over_100us\": %ld, \"over_500us\": %ld, \"over_1ms\": %ld, \"over_2ms\": %ld}\n",
           fifo ? "true" : "false", locked ? "true" : "false", seconds, period_ns / 1e3, n,
           late[n / 2] / 1e3, late[(long)(n * 0.99)] / 1e3, late[(long)(n * 0.999)] / 1e3,
           late[n - 1] / 1e3, over[0], over[1], over[2], over[3]);
    free(late);
    return 0;
}
