/* Host benchmark of the firmware core: the worst time per 1 kHz tick under the heaviest load
 * the protocol allows (telemetry at 1 kHz, three COIL_COMMAND frames per tick: 1 kHz control
 * of three joints, bench/bench_firmware.py prints it). One tick = tj_board_receive of that
 * tick's bytes + tj_board_tick, timed with CLOCK_MONOTONIC. The same tick sequence runs R
 * times (it is deterministic); each tick's time is its minimum over the runs, so a tick the
 * shared machine preempted in one run is timed by another: the worst of these minima is the
 * core's own worst tick. The raw maximum (preemption included) is printed too. */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "tj_board.h"

static size_t out_bytes;

static void sink(void *ctx, const uint8_t *d, size_t n)
{
    (void)ctx;
    (void)d;
    out_bytes += n;
}

static int cmp(const void *a, const void *b)
{
    long x = *(const long *)a, y = *(const long *)b;
    return (x > y) - (x < y);
}

int main(int argc, char **argv)
{
    long n = argc > 1 ? atol(argv[1]) : 200000;
    long *ns = malloc(sizeof(long) * (size_t)n); /* the bench's, not the core's */
    if (ns == NULL) {
        return 1;
    }
    int runs = argc > 2 ? atoi(argv[2]) : 5;
    static tj_board b;
    long raw_max = 0;
    for (long i = 0; i < n; i++) {
        ns[i] = -1;
    }
    for (int r = 0; r < runs; r++) {
        tj_board_params prm = {1, 13500, 1000, 391, {2048, 2048, 2048}, 0, 0, 0};
        tj_sensors s;
        memset(&s, 0, sizeof s);
        s.hall[0] = s.hall[1] = s.hall[2] = 2048;
        out_bytes = 0;
        tj_board_init(&b, &prm, sink, NULL);
        tj_board_boot(&b, &s);
        tj_sequencer tx;
        memset(&tx, 0, sizeof tx);
        uint8_t frame[3 * TJ_MAX_FRAME], p[TJ_MAX_PAYLOAD];
        tj_config c = {1000, 100, 12000, 32767, 0};
        size_t len = tj_sequencer_frame(&tx, frame, TJ_MSG_CONFIG, p, tj_pack_config(p, &c));
        tj_board_receive(&b, frame, len);
        tj_drive d;
        for (long i = 0; i < n; i++) {
            size_t m = 0;
            for (int k = 0; k < 3; k++) {
                tj_coil_command cc = {7, 0, {(int16_t)(i % 9000), (int16_t)-(i % 7000), 3000}};
                m += tj_sequencer_frame(&tx, frame + m, TJ_MSG_COIL_COMMAND, p,
                                        tj_pack_coil(p, &cc));
            }
            s.hall[1] = (uint16_t)(2048 + (i % 800) - 400); /* crosses the stop now and then */
            struct timespec t0, t1;
            clock_gettime(CLOCK_MONOTONIC, &t0);
            tj_board_receive(&b, frame, m);
            tj_board_tick(&b, &s, &d);
            clock_gettime(CLOCK_MONOTONIC, &t1);
            long dt = (t1.tv_sec - t0.tv_sec) * 1000000000L + (t1.tv_nsec - t0.tv_nsec);
            raw_max = dt > raw_max ? dt : raw_max;
            ns[i] = (ns[i] < 0 || dt < ns[i]) ? dt : ns[i];
        }

    }
    double sum = 0;
    for (long i = 0; i < n; i++) {
        sum += (double)ns[i];
    }
    qsort(ns, (size_t)n, sizeof(long), cmp);
    printf("ticks %ld commands %lu telemetry %lu bytes_out %zu\n", n,
           (unsigned long)b.counters.commands, (unsigned long)b.counters.telemetry_sent,
           out_bytes);
    printf("per tick ns (min of %d runs): mean %.0f median %ld p99.9 %ld max %ld; raw max %ld\n",
           runs, sum / (double)n, ns[n / 2], ns[n - n / 1000 - 1], ns[n - 1], raw_max);
    free(ns);
    return b.counters.commands == (uint32_t)(3 * n) ? 0 : 1; /* of the last run */
}
