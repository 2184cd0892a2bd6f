/* The platform's own scheduling floor, for scripts/bench.py part (f): a minimal cyclictest.
 *
 * A SCHED_FIFO thread (priority 80 when permitted) sleeps to absolute deadlines every PERIOD ns
 * (CLOCK_MONOTONIC, clock_nanosleep TIMER_ABSTIME, memory locked) for SECONDS s and prints one JSON
 * line with the wake-up lateness (wake-up time - deadline) percentiles and counts above 0.1, 0.5,
 * 1 and 2 ms. Compiled code with no Python, no DDS: what it shows late, no node can be on time for.
 *
 * Run beside a real-time experiment (the bench's part (b)), one per CPU: EVENT_NS > 0 lists every
 * wake-up later than that as [deadline, lateness] (deadline in s of CLOCK_MONOTONIC, the clock the
 * nodes stamp their command gaps with), so a gap can be matched with what the platform did in the
 * same milliseconds; CPU >= 0 pins the thread to that CPU. SIGINT or SIGTERM end the run early
 * (the JSON line is still printed).
 *
 * usage: cyclictest SECONDS PERIOD_NS [EVENT_NS [CPU]]
 */
#define _GNU_SOURCE
#include <sched.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <sys/mman.h>
#include <time.h>

#define MAX_EVENTS 2000

static volatile sig_atomic_t stop_requested = 0;
static void on_stop(int sig) { (void)sig; stop_requested = 1; }

static long long to_ns(struct timespec t) { return (long long)t.tv_sec * 1000000000LL + t.tv_nsec; }

static int cmp_ll(const void *a, const void *b) {
    long long x = *(const long long *)a, y = *(const long long *)b;
    return (x > y) - (x < y);
}

int main(int argc, char **argv) {
    double seconds = argc > 1 ? atof(argv[1]) : 60.0;
    long period_ns = argc > 2 ? atol(argv[2]) : 1000000L;
    long long event_ns = argc > 3 ? atoll(argv[3]) : 0;
    int cpu = argc > 4 ? atoi(argv[4]) : -1;
    if (seconds <= 0 || period_ns <= 0 || event_ns < 0) {
        fprintf(stderr, "usage: cyclictest SECONDS PERIOD_NS [EVENT_NS [CPU]]\n");
        return 2;
    }
    signal(SIGINT, on_stop);
    signal(SIGTERM, on_stop);
    int pinned = 0;
    if (cpu >= 0) {
        cpu_set_t set;
        CPU_ZERO(&set);
        CPU_SET(cpu, &set);
        pinned = sched_setaffinity(0, sizeof(set), &set) == 0;
    }
    struct sched_param sp = {.sched_priority = 80};
    int fifo = sched_setscheduler(0, SCHED_FIFO, &sp) == 0;
    int locked = mlockall(MCL_CURRENT | MCL_FUTURE) == 0;
    long n = (long)(seconds * 1e9 / (double)period_ns);
    long long *late = malloc(sizeof(long long) * (size_t)n);
    long long *ev_at = malloc(sizeof(long long) * MAX_EVENTS);
    long long *ev_late = malloc(sizeof(long long) * MAX_EVENTS);
    if (late == NULL || ev_at == NULL || ev_late == NULL) return 1;
    long n_events = 0, dropped_events = 0;
    long over[4] = {0, 0, 0, 0};
    const long long bounds[4] = {100000LL, 500000LL, 1000000LL, 2000000LL};
    struct timespec next, now;
    clock_gettime(CLOCK_MONOTONIC, &next);
    long done = 0;
    for (long k = 0; k < n && !stop_requested; k++) {
        next.tv_nsec += period_ns;
        while (next.tv_nsec >= 1000000000L) {
            next.tv_nsec -= 1000000000L;
            next.tv_sec++;
        }
        /* a signal interrupts the sleep (EINTR); the wake-up then counts as on time or late as measured */
        clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &next, NULL);
        if (stop_requested) break;
        clock_gettime(CLOCK_MONOTONIC, &now);
        late[k] = to_ns(now) - to_ns(next);
        for (int i = 0; i < 4; i++) over[i] += late[k] > bounds[i];
        if (event_ns > 0 && late[k] > event_ns) {
            if (n_events < MAX_EVENTS) {
                ev_at[n_events] = to_ns(next);
                ev_late[n_events] = late[k];
                n_events++;
            } else {
                dropped_events++;
            }
        }
        done = k + 1;
    }
    if (done == 0) {
        printf("{\"wakeups\": 0}\n");
        return 0;
    }
    qsort(late, (size_t)done, sizeof(long long), cmp_ll);
    printf("{\"fifo\": %s, \"mlock\": %s, \"cpu\": %d, \"pinned\": %s, \"seconds\": %g, \"period_us\": %.1f, "
           "\"wakeups\": %ld, \"p50_us\": %.1f, \"p99_us\": %.1f, \"p999_us\": %.1f, \"max_us\": %.1f, "
           "\"over_100us\": %ld, \"over_500us\": %ld, \"over_1ms\": %ld, \"over_2ms\": %ld, "
           "\"event_threshold_us\": %.1f, \"events_dropped\": %ld, \"events\": [",
           fifo ? "true" : "false", locked ? "true" : "false", cpu, pinned ? "true" : "false",
           done * (double)period_ns / 1e9, period_ns / 1e3, done,
           late[done / 2] / 1e3, late[(long)(done * 0.99)] / 1e3, late[(long)(done * 0.999)] / 1e3,
           late[done - 1] / 1e3, over[0], over[1], over[2], over[3], event_ns / 1e3, dropped_events);
    for (long i = 0; i < n_events; i++)
        printf("%s[%.6f, %.1f]", i ? ", " : "", ev_at[i] / 1e9, ev_late[i] / 1e3);
    printf("]}\n");
    free(late);
    free(ev_at);
    free(ev_late);
    return 0;
}
