/*
 * OpenMPI reference for `momad bench allreduce`: times MPI_Allreduce (MPI_SUM over floats) for
 * the same buffer sizes and prints one JSON object per size, in the same shape:
 *   {"bench":"mpi_allreduce","world_size":2,"bytes":67108864,"median_ms":...,
 *    "memcpy_median_ms":...,"gbps":...}
 *
 * Per iteration: every rank fills its buffer (not timed), MPI_Barrier (not timed), then one
 * MPI_Allreduce is timed; an iteration's time is the maximum over the ranks, the record holds
 * the median over the timed iterations after the warm-up ones. The memcpy column is a
 * single-threaded memcpy of the same size on rank 0, measured in the same run before the
 * all-reduces. The default is in place (MPI_IN_PLACE, OpenMPI's fastest variant here);
 * --separate uses distinct send and receive buffers. No scaling pass is timed (momad's
 * all-reduce includes its multiply by 1/global_samples).
 *
 * Build and run: see benches/README.md.
 *   usage: mpi_allreduce [--warmup W] [--iters N] [--separate] [BYTES...]
 */
#include <mpi.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static int cmp_double(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static double median(double *v, int n) {
    qsort(v, (size_t)n, sizeof(double), cmp_double);
    return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

static double memcpy_median_ms(size_t bytes, int warmup, int iters) {
    char *src = malloc(bytes), *dst = malloc(bytes);
    double *t = malloc(sizeof(double) * (size_t)iters);
    if (!src || !dst || !t) { fprintf(stderr, "mpi_allreduce: out of memory\n"); MPI_Abort(MPI_COMM_WORLD, 1); }
    memset(src, 1, bytes);
    memset(dst, 0, bytes);
    for (int i = 0; i < warmup; i++) memcpy(dst, src, bytes);
    for (int i = 0; i < iters; i++) {
        double t0 = MPI_Wtime();
        memcpy(dst, src, bytes);
        t[i] = (MPI_Wtime() - t0) * 1e3;
        __asm__ __volatile__("" : : "r"(dst) : "memory");
    }
    double m = median(t, iters);
    free(src); free(dst); free(t);
    return m;
}

int main(int argc, char **argv) {
    MPI_Init(&argc, &argv);
    int rank, world;
    MPI_Comm_rank(MPI_COMM_WORLD, &rank);
    MPI_Comm_size(MPI_COMM_WORLD, &world);

    int warmup = 3, iters = 20, separate = 0, nsizes = 0;
    size_t sizes[64];
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--warmup") && i + 1 < argc) warmup = atoi(argv[++i]);
        else if (!strcmp(argv[i], "--iters") && i + 1 < argc) iters = atoi(argv[++i]);
        else if (!strcmp(argv[i], "--separate")) separate = 1;
        else if (nsizes < 64) sizes[nsizes++] = (size_t)strtoull(argv[i], NULL, 10);
    }
    if (nsizes == 0) { sizes[0] = 1u << 20; sizes[1] = 64u << 20; sizes[2] = 256u << 20; nsizes = 3; }
    if (iters < 1) iters = 1;

    for (int s = 0; s < nsizes; s++) {
        size_t bytes = sizes[s], n = bytes / sizeof(float);
        double memcpy_ms = 0.0;
        if (rank == 0) memcpy_ms = memcpy_median_ms(bytes, warmup, iters);
        float *buf = malloc(n * sizeof(float));
        float *recv = separate ? malloc(n * sizeof(float)) : NULL;
        double *times = malloc(sizeof(double) * (size_t)iters);
        if (!buf || (separate && !recv) || !times) { fprintf(stderr, "mpi_allreduce: out of memory\n"); MPI_Abort(MPI_COMM_WORLD, 1); }

        for (int it = 0; it < warmup + iters; it++) {
            float base = (float)(it % 7);
            for (size_t i = 0; i < n; i++) buf[i] = (float)rank + 1.0f + base;
            MPI_Barrier(MPI_COMM_WORLD);
            double t0 = MPI_Wtime();
            if (separate) MPI_Allreduce(buf, recv, (int)n, MPI_FLOAT, MPI_SUM, MPI_COMM_WORLD);
            else MPI_Allreduce(MPI_IN_PLACE, buf, (int)n, MPI_FLOAT, MPI_SUM, MPI_COMM_WORLD);
            double mine = (MPI_Wtime() - t0) * 1e3, slowest = 0.0;
            MPI_Reduce(&mine, &slowest, 1, MPI_DOUBLE, MPI_MAX, 0, MPI_COMM_WORLD);
            const float *out = separate ? recv : buf;
            float want = 0.0f;
            for (int r = 0; r < world; r++) want += (float)r + 1.0f + base;
            if (out[0] != want || out[n / 2] != want || out[n - 1] != want) {
                fprintf(stderr, "mpi_allreduce: wrong sum at %zu bytes: %f, expected %f\n", bytes, out[n - 1], want);
                MPI_Abort(MPI_COMM_WORLD, 1);
            }
            if (rank == 0 && it >= warmup) times[it - warmup] = slowest;
        }
        if (rank == 0) {
            double med = median(times, iters);
            printf("{\"bench\":\"mpi_allreduce\",\"world_size\":%d,\"bytes\":%zu,\"median_ms\":%.6f,"
                   "\"memcpy_median_ms\":%.6f,\"gbps\":%.6f}\n",
                   world, bytes, med, memcpy_ms, (double)bytes / (med * 1e-3) / 1e9);
            fflush(stdout);
        }
        free(buf); free(recv); free(times);
    }
    MPI_Finalize();
    return 0;
}
