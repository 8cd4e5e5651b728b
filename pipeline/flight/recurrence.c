/* The two loops of the flight networks' free run and its adjoint (pipeline/flight/bptt.py, whose
 * module docstring states the recurrence), for one hidden layer, float64, row-major arrays:
 *
 *   a(m)   = g(pre(m) + X(m) P)                 g: sigmoid (code 1) or tanh (code 2)
 *   X(m+1) = X(m) A + a(m) C + U(m)
 *
 * K members (a training's restarts), each with its own P (nx, H), A (nx, nx), C (H, nx); B records
 * of M steps. rec_forward writes X (K, B, M+1, nx) and a (K, B, M, H) from pre (K, B, M, H), X(0)
 * (K, B, nx) and U (K, B, M, nx), or U (K, nx) the same at every step when per_step is 0.
 *
 * rec_adjoint runs the adjoint backwards from lam = 0: lam[:ny] += g_out(m); lam_all(m) = lam;
 * delta(m) = (lam C^T) * g'(a(m)); lam = lam A^T + delta(m) P^T, and writes delta (K, B, M, H),
 * lam_all (K, B, M, nx) and the final lam (K, B, nx), the adjoint of X(0). The weight gradients
 * are products over whole records, done by the caller.
 *
 * Plain IEEE arithmetic (built without -ffast-math): the results equal numpy's loops to rounding.
 * Both return 0, or 1 when nx or H exceed MAXDIM (the caller then keeps numpy's loops). */
#include <math.h>
#include <stddef.h>
#include <string.h>

#define MAXDIM 256

static inline double activation(double z, int code) { return code == 1 ? 1.0 / (1.0 + exp(-z)) : tanh(z); }

int rec_forward(int K, int B, int M, int nx, int H, int code, int per_step, const double *pre, const double *x0,
                const double *P, const double *A, const double *C, const double *U, double *X, double *acts) {
    if (nx > MAXDIM || H > MAXDIM) return 1;
    for (int k = 0; k < K; k++) {
        const double *Pk = P + (size_t)k * nx * H, *Ak = A + (size_t)k * nx * nx, *Ck = C + (size_t)k * H * nx;
        for (int b = 0; b < B; b++) {
            size_t kb = (size_t)k * B + b;
            double *Xb = X + kb * (size_t)(M + 1) * nx;
            memcpy(Xb, x0 + kb * nx, sizeof(double) * nx);
            for (int m = 0; m < M; m++) {
                const double *x = Xb + (size_t)m * nx;
                double *next = Xb + (size_t)(m + 1) * nx;
                const double *p = pre + (kb * M + m) * H;
                double *a = acts + (kb * M + m) * H;
                memcpy(a, p, sizeof(double) * H);
                for (int i = 0; i < nx; i++) {
                    const double xi = x[i], *row = Pk + (size_t)i * H;
                    for (int h = 0; h < H; h++) a[h] += xi * row[h];
                }
                for (int h = 0; h < H; h++) a[h] = activation(a[h], code);
                memcpy(next, per_step ? U + (kb * M + m) * nx : U + (size_t)k * nx, sizeof(double) * nx);
                for (int i = 0; i < nx; i++) {
                    const double xi = x[i], *row = Ak + (size_t)i * nx;
                    for (int j = 0; j < nx; j++) next[j] += xi * row[j];
                }
                for (int h = 0; h < H; h++) {
                    const double ah = a[h], *row = Ck + (size_t)h * nx;
                    for (int j = 0; j < nx; j++) next[j] += ah * row[j];
                }
            }
        }
    }
    return 0;
}

int rec_adjoint(int K, int B, int M, int nx, int H, int ny, int code, const double *acts, const double *g_out,
                const double *P, const double *A, const double *C, double *deltas, double *lam_all, double *lam) {
    if (nx > MAXDIM || H > MAXDIM || ny > nx) return 1;
    double prev[MAXDIM];
    for (int k = 0; k < K; k++) {
        const double *Pk = P + (size_t)k * nx * H, *Ak = A + (size_t)k * nx * nx, *Ck = C + (size_t)k * H * nx;
        for (int b = 0; b < B; b++) {
            size_t kb = (size_t)k * B + b;
            double *l = lam + kb * nx;
            memset(l, 0, sizeof(double) * nx);
            for (int m = M - 1; m >= 0; m--) {
                const double *g = g_out + (kb * M + m) * ny, *a = acts + (kb * M + m) * H;
                double *dz = deltas + (kb * M + m) * H;
                for (int i = 0; i < ny; i++) l[i] += g[i];          /* the adjoint of X(m+1), now complete */
                memcpy(lam_all + (kb * M + m) * nx, l, sizeof(double) * nx);
                for (int h = 0; h < H; h++) {
                    const double *row = Ck + (size_t)h * nx;
                    double s = 0.0;
                    for (int j = 0; j < nx; j++) s += l[j] * row[j];
                    dz[h] = s * (code == 1 ? a[h] * (1.0 - a[h]) : 1.0 - a[h] * a[h]);
                }
                for (int i = 0; i < nx; i++) {
                    const double *ra = Ak + (size_t)i * nx, *rp = Pk + (size_t)i * H;
                    double s = 0.0;
                    for (int j = 0; j < nx; j++) s += l[j] * ra[j];
                    for (int h = 0; h < H; h++) s += dz[h] * rp[h];
                    prev[i] = s;
                }
                memcpy(l, prev, sizeof(double) * nx);            /* the adjoint of X(m) */
            }
        }
    }
    return 0;
}
