/* Runs pipeline/flight/recurrence.c on fixed arrays and prints every output, one number per line
 * (%.17g), so a build for another CPU (aarch64 under qemu) can be compared with this machine's
 * (tests/test_flight_kernel.py). Two members, two records of 40 steps, nx = 6, H = 5, ny = 2,
 * the input at every step; the activation's code is the first argument (1 sigmoid, 2 tanh). */
#include <stdio.h>
#include <stdlib.h>

int rec_forward(int K, int B, int M, int nx, int H, int code, int per_step, const double *pre, const double *x0,
                const double *P, const double *A, const double *C, const double *U, double *X, double *acts);
int rec_adjoint(int K, int B, int M, int nx, int H, int ny, int code, const double *acts, const double *g_out,
                const double *P, const double *A, const double *C, double *deltas, double *lam_all, double *lam);

enum { K = 2, B = 2, M = 40, NX = 6, H = 5, NY = 2 };

static double lcg(unsigned long *s) {             /* uniform in [-0.5, 0.5), the same on every CPU */
    *s = *s * 6364136223846793005UL + 1442695040888963407UL;
    return (double)(*s >> 11) / 9007199254740992.0 - 0.5;
}

static void fill(double *a, size_t n, double scale, unsigned long *s) {
    for (size_t i = 0; i < n; i++) a[i] = scale * lcg(s);
}

static void dump(const double *a, size_t n) {
    for (size_t i = 0; i < n; i++) printf("%.17g\n", a[i]);
}

int main(int argc, char **argv) {
    int code = argc > 1 ? atoi(argv[1]) : 1;
    static double pre[K * B * M * H], x0[K * B * NX], P[K * NX * H], A[K * NX * NX], C[K * H * NX];
    static double U[K * B * M * NX], X[K * B * (M + 1) * NX], acts[K * B * M * H], g[K * B * M * NY];
    static double deltas[K * B * M * H], lam_all[K * B * M * NX], lam[K * B * NX];
    unsigned long s = 12345;
    fill(pre, sizeof pre / sizeof *pre, 2.0, &s);
    fill(x0, sizeof x0 / sizeof *x0, 1.0, &s);
    fill(P, sizeof P / sizeof *P, 1.0, &s);
    fill(A, sizeof A / sizeof *A, 0.6, &s);
    fill(C, sizeof C / sizeof *C, 1.0, &s);
    fill(U, sizeof U / sizeof *U, 0.2, &s);
    fill(g, sizeof g / sizeof *g, 1.0, &s);
    if (rec_forward(K, B, M, NX, H, code, 1, pre, x0, P, A, C, U, X, acts)) return 2;
    if (rec_adjoint(K, B, M, NX, H, NY, code, acts, g, P, A, C, deltas, lam_all, lam)) return 3;
    dump(X, sizeof X / sizeof *X);
    dump(deltas, sizeof deltas / sizeof *deltas);
    dump(lam, sizeof lam / sizeof *lam);
    return 0;
}
