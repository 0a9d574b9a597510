/* Example of the C tick: replay a CSV of states, forces and times through bs_tick_step, write the torques.
 *
 *     ./bs_tick_example IN.csv OUT.csv [MODE [MU [REPEATS [TIMES]]]]
 *
 * IN.csv: a header line, then one row per tick: t, q0 .. q{NQ-1}, v0 .. v{NQ-1}, fx, fy (SI units; the contact force
 * on the robot in the paper plane; "nan" is read as a lost sample).  OUT.csv: a header line, then one row per tick:
 * t, tau0 .. tau{NACT-1}, mode, status, qp_status (the codes of bs_tick.h), every number printed with 17 digits.
 * MODE is the initial mode (sliding, stopping, standing; default sliding), MU the initial friction estimate
 * (default nan: mu_0).  The replay runs REPEATS times (default 1), each after a reset; the first is written.
 * Standard output gets one JSON line with the time of bs_tick_step per tick over all repeats (clock_gettime,
 * CLOCK_MONOTONIC): {"ticks": ..., "median_us": ..., "p99_us": ..., "max_us": ...}; with TIMES, every tick's time
 * (us, one a line, in order) is written there too.
 * Hand-written (biped_slide/controller/tick_main.c), written by biped-slide codegen --controller as main.c.
 */
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "bs_tick.h"

#define NCOL (1 + 2 * BS_NQ + 2)

static int compare(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return x < y ? -1 : (x > y ? 1 : 0);
}

static int parse_row(char *line, double *row)
{
    char *p = line, *end;
    int k;
    for (k = 0; k < NCOL; ++k) {
        row[k] = strtod(p, &end);
        if (end == p) return -1;
        p = end;
        while (*p == ' ' || *p == '\t') ++p;
        if (k < NCOL - 1) {
            if (*p != ',') return -1;
            ++p;
        }
    }
    return 0;
}

int main(int argc, char **argv)
{
    FILE *in, *out;
    char line[8192];
    double *rows = NULL, *times;
    long n = 0, cap = 0, r, k, total;
    int mode = BS_SLIDING, repeats = 1, rep, i;
    double mu = NAN;
    bs_tick *s;
    bs_tick_record rec;
    if (argc < 3) {
        fprintf(stderr, "usage: %s IN.csv OUT.csv [MODE [MU [REPEATS [TIMES]]]]\n", argv[0]);
        return 2;
    }
    if (argc > 3) {
        for (mode = 0; mode < BS_N_MODES && strcmp(argv[3], bs_mode_name(mode)); ++mode) {}
        if (mode == BS_N_MODES) {
            fprintf(stderr, "%s: unknown mode %s (sliding, stopping, standing)\n", argv[0], argv[3]);
            return 2;
        }
    }
    if (argc > 4) mu = strtod(argv[4], NULL);
    if (argc > 5) repeats = atoi(argv[5]);
    if (repeats < 1) repeats = 1;
    in = fopen(argv[1], "r");
    if (!in) {
        fprintf(stderr, "%s: cannot read %s\n", argv[0], argv[1]);
        return 2;
    }
    if (!fgets(line, sizeof line, in)) {
        fprintf(stderr, "%s: %s is empty\n", argv[0], argv[1]);
        return 2;
    }
    while (fgets(line, sizeof line, in)) {
        if (line[0] == '\n' || line[0] == '\0') continue;
        if (n == cap) {
            cap = cap ? 2 * cap : 1024;
            rows = realloc(rows, sizeof(double) * NCOL * (size_t)cap);
            if (!rows) return 3;
        }
        if (parse_row(line, rows + NCOL * n) != 0) {
            fprintf(stderr, "%s: row %ld of %s does not have %d numbers\n", argv[0], n + 1, argv[1], NCOL);
            return 2;
        }
        ++n;
    }
    fclose(in);
    out = fopen(argv[2], "w");
    if (!out) {
        fprintf(stderr, "%s: cannot write %s\n", argv[0], argv[2]);
        return 2;
    }
    fprintf(out, "t");
    for (i = 0; i < BS_NACT; ++i) fprintf(out, ",tau%d", i);
    fprintf(out, ",mode,status,qp_status\n");
    s = bs_tick_create(&bs_tick_default_params);
    times = malloc(sizeof(double) * (size_t)(n * repeats + 1));
    if (!s || !times) return 3;
    total = 0;
    for (rep = 0; rep < repeats; ++rep) {
        bs_tick_reset(s, mode, mu);
        for (r = 0; r < n; ++r) {
            const double *row = rows + NCOL * r;
            double tau[BS_NACT];
            struct timespec a, b;
            int rc;
            clock_gettime(CLOCK_MONOTONIC, &a);
            rc = bs_tick_step(s, row + 1, row + 1 + BS_NQ, row + 1 + 2 * BS_NQ, row[0], tau, &rec);
            clock_gettime(CLOCK_MONOTONIC, &b);
            times[total++] = (double)(b.tv_sec - a.tv_sec) * 1e6 + (double)(b.tv_nsec - a.tv_nsec) * 1e-3;
            if (rep == 0) {
                fprintf(out, "%.17g", row[0]);
                for (k = 0; k < BS_NACT; ++k) fprintf(out, ",%.17g", tau[k]);
                fprintf(out, ",%d,%d,%d\n", (int)rec.mode, rc, (int)rec.qp_status);
            }
        }
    }
    fclose(out);
    bs_tick_destroy(s);
    if (argc > 6) {
        FILE *tf = fopen(argv[6], "w");
        if (!tf) {
            fprintf(stderr, "%s: cannot write %s\n", argv[0], argv[6]);
            return 2;
        }
        for (r = 0; r < total; ++r) fprintf(tf, "%.4f\n", times[r]);
        fclose(tf);
    }
    qsort(times, (size_t)total, sizeof(double), compare);
    if (total > 0)
        printf("{\"ticks\": %ld, \"median_us\": %.4f, \"p99_us\": %.4f, \"max_us\": %.4f}\n", total,
               total % 2 ? times[total / 2] : 0.5 * (times[total / 2 - 1] + times[total / 2]),
               times[(long)floor(0.99 * (double)(total - 1))], times[total - 1]);
    free(times);
    free(rows);
    return 0;
}
