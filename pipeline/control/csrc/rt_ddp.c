/* Box-constrained DDP MPC (rt_control.h; Python: pipeline/control/mpc.py, whose docstring states the
 * algorithm: Gauss-Newton iLQR on z = [x; u(i-1)], Tassa, Mansard & Todorov 2014's projected-Newton box
 * QP, Levenberg-Marquardt on Quu, backtracking line search). */
#include <math.h>
#include <string.h>

#include "rt_control.h"

/* ------------------------------------------------------------------------------------------ box QP */

/* H^{-1} of the n x n matrix H (row stride ld) restricted to idx[0..n) into Hinv (n x n) through its
 * Cholesky factor; 0 when H is not positive definite. */
static int factor_inv(const rt_real *H, int ld, const int *idx, int n, rt_real *Hinv) {
    rt_real L[RT_MAX_NU * RT_MAX_NU], Li[RT_MAX_NU * RT_MAX_NU];
    for (int i = 0; i < n; i++)
        for (int j = 0; j <= i; j++) {
            rt_real s = H[idx[i] * ld + idx[j]];
            for (int k = 0; k < j; k++) s -= L[i * n + k] * L[j * n + k];
            if (i == j) {
                if (!(s > 0)) return 0;
                L[i * n + i] = RT_SQRT(s);
            } else {
                L[i * n + j] = s / L[j * n + j];
            }
        }
    for (int j = 0; j < n; j++) /* Li = L^{-1}, lower triangular, column by column */
        for (int i = 0; i < n; i++) {
            if (i < j) { Li[i * n + j] = 0; continue; }
            rt_real s = i == j ? 1 : 0;
            for (int k = j; k < i; k++) s -= L[i * n + k] * Li[k * n + j];
            Li[i * n + j] = s / L[i * n + i];
        }
    for (int i = 0; i < n; i++) /* Hinv = Li^T Li */
        for (int j = 0; j < n; j++) {
            rt_real s = 0;
            for (int k = i > j ? i : j; k < n; k++) s += Li[k * n + i] * Li[k * n + j];
            Hinv[i * n + j] = s;
        }
    return 1;
}

typedef struct {
    int ok, n_free;
    int free_idx[RT_MAX_NU];
    rt_real Hinv[RT_MAX_NU * RT_MAX_NU]; /* of H[free][:, free], n_free x n_free (n_free > 0) */
} qp_result;

static rt_real quad_value(const rt_real *H, const rt_real *g, const rt_real *x, int n) {
    rt_real v = 0;
    for (int i = 0; i < n; i++) {
        rt_real hx = 0;
        for (int j = 0; j < n; j++) hx += H[i * n + j] * x[j];
        v += x[i] * g[i] + (rt_real)0.5 * x[i] * hx;
    }
    return v;
}

static rt_real clip(rt_real v, rt_real lo, rt_real hi) { return v < lo ? lo : (v > hi ? hi : v); }

/* free set of x: not at a bound with the gradient pushing outward; returns its size */
static int free_set(const rt_real *x, const rt_real *grad, const rt_real *lo, const rt_real *hi, int n, int *idx,
                    int *is_free) {
    int nf = 0;
    for (int i = 0; i < n; i++) {
        const int clamped = (x[i] == lo[i] && grad[i] > 0) || (x[i] == hi[i] && grad[i] < 0);
        is_free[i] = !clamped;
        if (!clamped) idx[nf++] = i;
    }
    return nf;
}

static void gradient(const rt_real *H, const rt_real *g, const rt_real *x, int n, rt_real *grad) {
    for (int i = 0; i < n; i++) {
        rt_real s = g[i];
        for (int j = 0; j < n; j++) s += H[i * n + j] * x[j];
        grad[i] = s;
    }
}

/* min 0.5 x^T H x + g^T x, lo <= x <= hi (Python: box_qp, the same steps and tolerances) */
static qp_result box_qp(const rt_real *H, const rt_real *g, const rt_real *lo, const rt_real *hi, const rt_real *x0,
                        int n, int max_iter, rt_real *x) {
    qp_result r;
    int all[RT_MAX_NU], is_free[RT_MAX_NU], old_free[RT_MAX_NU], have_old = 0;
    rt_real grad[RT_MAX_NU], gc[RT_MAX_NU], search[RT_MAX_NU], xc[RT_MAX_NU];
    for (int i = 0; i < n; i++) all[i] = i;
    r.ok = 1;
    if (factor_inv(H, n, all, n, r.Hinv)) {
        int inside = 1;
        for (int i = 0; i < n; i++) {
            rt_real s = 0;
            for (int j = 0; j < n; j++) s -= r.Hinv[i * n + j] * g[j];
            xc[i] = s;
            inside = inside && s >= lo[i] && s <= hi[i];
        }
        if (inside) {
            memcpy(x, xc, sizeof(rt_real) * (size_t)n);
            r.n_free = n;
            memcpy(r.free_idx, all, sizeof(int) * (size_t)n);
            return r;
        }
    }
    for (int i = 0; i < n; i++) x[i] = clip(x0[i], lo[i], hi[i]);
    rt_real value = quad_value(H, g, x, n), gmax = 0;
    for (int i = 0; i < n; i++) gmax = (g[i] < 0 ? -g[i] : g[i]) > gmax ? (g[i] < 0 ? -g[i] : g[i]) : gmax;
    r.n_free = 0;
    for (int it = 0; it < max_iter; it++) {
        gradient(H, g, x, n, grad);
        const int nf = free_set(x, grad, lo, hi, n, r.free_idx, is_free);
        if (!nf) break;
        int changed = !have_old;
        for (int i = 0; i < n && !changed; i++) changed = is_free[i] != old_free[i];
        if (changed) {
            if (!factor_inv(H, n, r.free_idx, nf, r.Hinv)) { r.ok = 0; r.n_free = nf; return r; }
            memcpy(old_free, is_free, sizeof(int) * (size_t)n);
            have_old = 1;
        }
        r.n_free = nf;
        rt_real gn = 0;
        for (int a = 0; a < nf; a++) gn += grad[r.free_idx[a]] * grad[r.free_idx[a]];
        if (RT_SQRT(gn) <= (rt_real)1e-13 * ((rt_real)1 + gmax)) break;
        for (int i = 0; i < n; i++) { /* the gradient with the free inputs at 0 */
            rt_real s = g[i];
            for (int j = 0; j < n; j++) s += is_free[j] ? 0 : H[i * n + j] * x[j];
            gc[i] = s;
        }
        rt_real slope = 0;
        for (int i = 0; i < n; i++) search[i] = 0;
        for (int a = 0; a < nf; a++) {
            rt_real s = 0;
            for (int b = 0; b < nf; b++) s -= r.Hinv[a * nf + b] * gc[r.free_idx[b]];
            search[r.free_idx[a]] = s - x[r.free_idx[a]];
        }
        for (int i = 0; i < n; i++) slope += search[i] * grad[i];
        if (slope >= 0) break;
        rt_real step = 1, vc;
        for (;;) {
            for (int i = 0; i < n; i++) xc[i] = clip(x[i] + step * search[i], lo[i], hi[i]);
            vc = quad_value(H, g, xc, n);
            if (vc - value <= (rt_real)0.1 * step * slope || step < (rt_real)1e-20) break;
            step *= (rt_real)0.6;
        }
        if (vc >= value) break;
        const rt_real improvement = value - vc;
        memcpy(x, xc, sizeof(rt_real) * (size_t)n);
        value = vc;
        if (improvement <= (rt_real)1e-15 * ((rt_real)1 + (value < 0 ? -value : value))) break;
    }
    gradient(H, g, x, n, grad);
    const int nf = free_set(x, grad, lo, hi, n, r.free_idx, is_free);
    r.n_free = nf;
    if (!nf) return r;
    int changed = !have_old;
    for (int i = 0; i < n && !changed; i++) changed = is_free[i] != old_free[i];
    if (changed && !factor_inv(H, n, r.free_idx, nf, r.Hinv)) r.ok = 0;
    return r;
}

/* ------------------------------------------------------------------------------------------ DDP */

typedef struct {
    rt_real *model, *A, *B, *x_new, *u_new, *k, *k_new, *K, *K_new, *Vz, *Vzz, *Qz, *Qzz, *Quz, *Qu, *Quu,
        *VxxA, *VxxB, *tmp, *lz, *dz, *Hs;
} ddp_ws;

static size_t model_work(const rt_model *m) { return rt_model_work_reals(m); }

static size_t carve(const rt_model *m, const rt_ddp_settings *s, rt_real *base, ddp_ws *w) {
    const size_t nx = (size_t)rt_model_nx(m), nu = (size_t)rt_model_nu(m), n = nx + nu, H = (size_t)s->horizon;
    size_t off = 0;
#define TAKE(field, count)                              \
    do {                                                \
        if (w) w->field = base + off;                   \
        off += (count);                                 \
    } while (0)
    TAKE(model, model_work(m));
    TAKE(A, H * nx * nx);
    TAKE(B, H * nx * nu);
    TAKE(x_new, (H + 1) * nx);
    TAKE(u_new, H * nu);
    TAKE(k, H * nu);
    TAKE(k_new, H * nu);
    TAKE(K, H * nu * n);
    TAKE(K_new, H * nu * n);
    TAKE(Vz, n);
    TAKE(Vzz, n * n);
    TAKE(Qz, n);
    TAKE(Qzz, n * n);
    TAKE(Quz, nu * n);
    TAKE(Qu, nu);
    TAKE(Quu, nu * nu);
    TAKE(VxxA, nx * nx);
    TAKE(VxxB, nx * nu);
    TAKE(tmp, n * n);
    TAKE(lz, n);
    TAKE(dz, n);
    TAKE(Hs, n * n);
#undef TAKE
    return off;
}

size_t rt_ddp_work_reals(const rt_model *m, const rt_ddp_settings *s) { return carve(m, s, NULL, NULL); }

static int all_finite(const rt_real *v, size_t n) {
    for (size_t i = 0; i < n; i++)
        if (!isfinite(v[i])) return 0;
    return 1;
}

typedef struct {
    const rt_model *m;
    const rt_ddp_settings *s;
    const rt_real *y_ref, *u_ref, *u_prev, *P, *zt;
    int nx, nu, ny, H;
} problem;

static rt_real cost_of(const problem *p, const rt_real *x, const rt_real *u, rt_real *tmp) {
    const int nx = p->nx, nu = p->nu, H = p->H, n = nx + nu;
    if (!all_finite(x, (size_t)(H + 1) * nx)) return (rt_real)INFINITY;
    rt_real J = 0;
    for (int i = 1; i <= H; i++)
        for (int o = 0; o < p->ny; o++) {
            const rt_real e = x[i * nx + p->s->out_idx[o]] - p->y_ref[(i - 1) * p->ny + o];
            J += p->s->q[o] * e * e;
        }
    for (int i = 0; i < H; i++)
        for (int j = 0; j < nu; j++) {
            const rt_real a = u[i * nu + j] - p->u_ref[i * nu + j];
            const rt_real d = u[i * nu + j] - (i ? u[(i - 1) * nu + j] : p->u_prev[j]);
            J += p->s->r[j] * a * a + p->s->r_du[j] * d * d;
        }
    if (p->P) {
        for (int a = 0; a < nx; a++) tmp[a] = x[H * nx + a] - p->zt[a];
        for (int a = 0; a < nu; a++) tmp[nx + a] = u[(H - 1) * nu + a] - p->zt[nx + a];
        for (int a = 0; a < n; a++) {
            rt_real s = 0;
            for (int b = 0; b < n; b++) s += p->P[a * n + b] * tmp[b];
            J += tmp[a] * s;
        }
    }
    return J;
}

/* the first rollout, linearised on the way: A(i), B(i) come from the model steps that give x (a model's
 * next state is the same to the last bit with and without its Jacobians), so no second pass over them */
static rt_real rollout_linearise(const problem *p, const rt_real *x0, const rt_real *u, rt_real *x, ddp_ws *w) {
    const int nx = p->nx, nu = p->nu;
    memcpy(x, x0, sizeof(rt_real) * (size_t)nx);
    for (int i = 0; i < p->H; i++)
        rt_model_step(p->m, x + i * nx, u + i * nu, x + (i + 1) * nx, w->A + (size_t)i * nx * nx,
                      w->B + (size_t)i * nx * nu, w->model);
    return cost_of(p, x, u, w->tmp);
}

static void linearise(const problem *p, const rt_real *x, const rt_real *u, ddp_ws *w) {
    const int nx = p->nx, nu = p->nu;
    for (int i = 0; i < p->H; i++)
        rt_model_step(p->m, x + i * nx, u + i * nu, w->x_new + (i + 1) * nx, w->A + (size_t)i * nx * nx,
                      w->B + (size_t)i * nx * nu, w->model);
}

/* the backward pass into k_new, K_new; 0 when a free block of Quu + mu I is not positive definite */
static int backward(const problem *p, const rt_real *x, const rt_real *u, rt_real mu, int second, ddp_ws *w,
                    rt_real *dV) {
    const int nx = p->nx, nu = p->nu, n = nx + nu, H = p->H, ny = p->ny;
    const rt_ddp_settings *s = p->s;
    rt_real *Vz = w->Vz, *Vzz = w->Vzz;
    memset(Vz, 0, sizeof(rt_real) * (size_t)n);
    memset(Vzz, 0, sizeof(rt_real) * (size_t)n * n);
    for (int o = 0; o < ny; o++) {
        const int c = s->out_idx[o];
        Vz[c] += 2 * s->q[o] * (x[H * nx + c] - p->y_ref[(H - 1) * ny + o]);
        Vzz[c * n + c] += 2 * s->q[o];
    }
    if (p->P) {
        rt_real *ez = w->tmp;
        for (int a = 0; a < nx; a++) ez[a] = x[H * nx + a] - p->zt[a];
        for (int a = 0; a < nu; a++) ez[nx + a] = u[(H - 1) * nu + a] - p->zt[nx + a];
        for (int a = 0; a < n; a++) {
            rt_real t = 0;
            for (int b = 0; b < n; b++) t += p->P[a * n + b] * ez[b];
            Vz[a] += 2 * t;
            for (int b = 0; b < n; b++) Vzz[a * n + b] += 2 * p->P[a * n + b];
        }
    }
    rt_real dV1 = 0, dV2 = 0;
    for (int i = H - 1; i >= 0; i--) {
        const rt_real *A = w->A + (size_t)i * nx * nx, *B = w->B + (size_t)i * nx * nu, *ui = u + i * nu;
        const rt_real *up = i ? u + (i - 1) * nu : p->u_prev;
        rt_real *lz = w->lz, *Qz = w->Qz, *Qzz = w->Qzz, *Quz = w->Quz, *Qu = w->Qu, *Quu = w->Quu;
        rt_real lu[RT_MAX_NU], lo[RT_MAX_NU], hi[RT_MAX_NU], reg[RT_MAX_NU * RT_MAX_NU], ki[RT_MAX_NU];
        /* the stage cost's derivatives */
        memset(lz, 0, sizeof(rt_real) * (size_t)n);
        if (i > 0)
            for (int o = 0; o < ny; o++) {
                const int c = s->out_idx[o];
                lz[c] += 2 * s->q[o] * (x[i * nx + c] - p->y_ref[(i - 1) * ny + o]);
            }
        for (int j = 0; j < nu; j++) {
            const rt_real d = ui[j] - up[j];
            lz[nx + j] = -2 * s->r_du[j] * d;
            lu[j] = 2 * s->r[j] * (ui[j] - p->u_ref[i * nu + j]) + 2 * s->r_du[j] * d;
        }
        /* VxxA = Vxx A, VxxB = Vxx B. A and B are sparse (the delay line is a shift and B feeds only
         * its first inputs; the CE 150's Jacobian has 14 non-zeros of 36): where it fits, only their
         * non-zeros are multiplied, each sum still taken over b in increasing order, so VxxA, VxxB and
         * Qz are the dense loops' to the last bit (their other terms add exact zeros). Quz's two sums
         * and Vzz's one triangle are the dense results to rounding (tests/test_control_cmpc.py holds
         * the C to NumPy's DDP at 1e-9). An A more than half full (the network's) takes the dense
         * loops: with indices they ran 1.5x slower there (benchmarks/mpc.py) */
        int nzc[RT_MAX_STATE * RT_MAX_STATE], nzn[RT_MAX_STATE], nzr[RT_MAX_STATE * RT_MAX_STATE], nzm[RT_MAX_STATE];
        rt_real nzv[RT_MAX_STATE * RT_MAX_STATE]; /* per column c of A: its non-zeros' rows and values */
        int bzr[RT_MAX_NU * RT_MAX_STATE], bzm[RT_MAX_NU]; /* per column j of B: its non-zeros' rows */
        int sparse = nx <= RT_MAX_STATE, nnz = 0;
        if (sparse) {
            for (int j = 0; j < nu; j++) {
                bzm[j] = 0;
                for (int b = 0; b < nx; b++)
                    if (B[b * nu + j] != 0) bzr[j * RT_MAX_STATE + bzm[j]++] = b;
            }
            for (int c = 0; c < nx; c++) nzm[c] = 0;
            for (int b = 0; b < nx; b++) {
                nzn[b] = 0;
                for (int c = 0; c < nx; c++)
                    if (A[b * nx + c] != 0) {
                        nnz++;
                        nzc[b * RT_MAX_STATE + nzn[b]++] = c;
                        nzr[c * RT_MAX_STATE + nzm[c]] = b;
                        nzv[c * RT_MAX_STATE + nzm[c]++] = A[b * nx + c];
                    }
            }
            sparse = 2 * nnz <= nx * nx; /* a dense A (the network's) takes the dense loops: they vectorise */
        }
        for (int a = 0; a < nx; a++) {
            const rt_real *Vrow = Vzz + (size_t)a * n;
            rt_real *row = w->VxxA + a * nx;
            if (sparse) {
                for (int c = 0; c < nx; c++) {
                    const int *rows = nzr + c * RT_MAX_STATE;
                    const rt_real *vals = nzv + c * RT_MAX_STATE;
                    rt_real t = 0;
                    for (int q = 0; q < nzm[c]; q++) t += Vrow[rows[q]] * vals[q];
                    row[c] = t;
                }
            } else {
                for (int c = 0; c < nx; c++) {
                    rt_real t = 0;
                    for (int b = 0; b < nx; b++) t += Vrow[b] * A[b * nx + c];
                    row[c] = t;
                }
            }
            for (int c = 0; c < nu; c++) {
                rt_real t = 0;
                if (sparse)
                    for (int q = 0; q < bzm[c]; q++) t += Vrow[bzr[c * RT_MAX_STATE + q]] * B[bzr[c * RT_MAX_STATE + q] * nu + c];
                else
                    for (int b = 0; b < nx; b++) t += Vrow[b] * B[b * nu + c];
                w->VxxB[a * nu + c] = t;
            }
        }
        /* Qz = lz + [A^T vx; 0], Qzz = Lzz + [[A^T Vxx A, 0], [0, 0]] (A^T Vxx A over A's non-zeros,
         * in the same order of b). Qzz is symmetric: only its upper triangle (c >= a) is formed, and
         * only that triangle is read below */
        memset(Qzz, 0, sizeof(rt_real) * (size_t)n * n);
        for (int a = 0; a < nx; a++) {
            rt_real t = lz[a];
            if (sparse)
                for (int q = 0; q < nzm[a]; q++) t += nzv[a * RT_MAX_STATE + q] * Vz[nzr[a * RT_MAX_STATE + q]];
            else
                for (int b = 0; b < nx; b++) t += A[b * nx + a] * Vz[b];
            Qz[a] = t;
        }
        if (sparse) {
            for (int b = 0; b < nx; b++) {
                const rt_real *VA = w->VxxA + b * nx;
                const int *cols = nzc + b * RT_MAX_STATE;
                for (int q = 0; q < nzn[b]; q++) {
                    const int a = cols[q];
                    const rt_real Aba = A[b * nx + a];
                    rt_real *Qrow = Qzz + a * n;
                    for (int c = a; c < nx; c++) Qrow[c] += Aba * VA[c];
                }
            }
        } else {
            for (int a = 0; a < nx; a++)
                for (int c = a; c < nx; c++) {
                    rt_real v = 0;
                    for (int b = 0; b < nx; b++) v += A[b * nx + a] * w->VxxA[b * nx + c];
                    Qzz[a * n + c] = v;
                }
        }
        if (i > 0)
            for (int o = 0; o < ny; o++) Qzz[s->out_idx[o] * n + s->out_idx[o]] += 2 * s->q[o];
        for (int j = 0; j < nu; j++) Qz[nx + j] = lz[nx + j], Qzz[(nx + j) * n + nx + j] = 2 * s->r_du[j];
        /* Qu = lu + B^T vx + vp; Quu = Luu + B^T Vxx B + B^T Vxp + Vpx B + Vpp;
         * Quz = [B^T Vxx A + Vpx A, -2 diag(r_du)] */
        for (int j = 0; j < nu; j++) {
            rt_real t = lu[j] + Vz[nx + j];
            for (int b = 0; b < nx; b++) t += B[b * nu + j] * Vz[b];
            Qu[j] = t;
            for (int c = 0; c < nu; c++) {
                rt_real v = (j == c ? 2 * (s->r[j] + s->r_du[j]) : 0) + Vzz[(nx + j) * n + nx + c];
                for (int b = 0; b < nx; b++)
                    v += B[b * nu + j] * w->VxxB[b * nu + c] + B[b * nu + j] * Vzz[b * n + nx + c] +
                         Vzz[(nx + j) * n + b] * B[b * nu + c];
                Quu[j * nu + c] = v;
            }
            for (int c = 0; c < nx; c++) {
                rt_real v = 0;
                if (sparse) { /* the two sums over B's and A's non-zeros (the dense sum to rounding) */
                    for (int q = 0; q < bzm[j]; q++) {
                        const int b = bzr[j * RT_MAX_STATE + q];
                        v += B[b * nu + j] * w->VxxA[b * nx + c];
                    }
                    for (int q = 0; q < nzm[c]; q++)
                        v += Vzz[(nx + j) * n + nzr[c * RT_MAX_STATE + q]] * nzv[c * RT_MAX_STATE + q];
                } else
                    for (int b = 0; b < nx; b++)
                        v += B[b * nu + j] * w->VxxA[b * nx + c] + Vzz[(nx + j) * n + b] * A[b * nx + c];
                Quz[j * n + c] = v;
            }
            for (int c = 0; c < nu; c++) Quz[j * n + nx + c] = j == c ? -2 * s->r_du[j] : 0;
        }
        if (second) { /* + the dynamics' curvature, weighted by V_x(i+1) */
            rt_real *Hs = w->Hs;
            rt_model_hessian(p->m, x + i * nx, ui, Vz, Hs, w->model);
            for (int a = 0; a < nx; a++)
                for (int c = 0; c < nx; c++) Qzz[a * n + c] += Hs[a * n + c];
            for (int j = 0; j < nu; j++) {
                for (int c = 0; c < nu; c++) Quu[j * nu + c] += Hs[(nx + j) * n + nx + c];
                for (int c = 0; c < nx; c++) Quz[j * n + c] += Hs[(nx + j) * n + c];
            }
        }
        /* the box QP on the regularised Quu */
        for (int j = 0; j < nu; j++) {
            lo[j] = s->u_low[j] - ui[j], hi[j] = s->u_high[j] - ui[j];
            for (int c = 0; c < nu; c++) reg[j * nu + c] = Quu[j * nu + c] + (j == c ? mu : 0);
        }
        const qp_result qp = box_qp(reg, Qu, lo, hi, w->k + i * nu, nu, s->qp_max_iter, ki);
        if (!qp.ok) return 0;
        rt_real *K = w->K_new + (size_t)i * nu * n;
        memset(K, 0, sizeof(rt_real) * (size_t)nu * n);
        for (int a = 0; a < qp.n_free; a++)
            for (int c = 0; c < n; c++) {
                rt_real v = 0;
                for (int b = 0; b < qp.n_free; b++) v -= qp.Hinv[a * qp.n_free + b] * Quz[qp.free_idx[b] * n + c];
                K[qp.free_idx[a] * n + c] = v;
            }
        memcpy(w->k_new + i * nu, ki, sizeof(rt_real) * (size_t)nu);
        rt_real Quuk[RT_MAX_NU];
        for (int j = 0; j < nu; j++) {
            rt_real t = 0;
            for (int c = 0; c < nu; c++) t += Quu[j * nu + c] * ki[c];
            Quuk[j] = t;
            dV1 += ki[j] * Qu[j];
            dV2 += (rt_real)0.5 * ki[j] * t;
        }
        /* Vz = Qz + K^T Quu k + K^T Qu + Quz^T k */
        for (int a = 0; a < n; a++) {
            rt_real t = Qz[a];
            for (int j = 0; j < nu; j++) t += K[j * n + a] * (Quuk[j] + Qu[j]) + Quz[j * n + a] * ki[j];
            Vz[a] = t;
        }
        /* Vzz = Qzz + K^T (Quu K + Quz) + Quz^T K; tmp = M = Quu K + Quz (nu x n) */
        rt_real *M = w->tmp;
        for (int j = 0; j < nu; j++)
            for (int c = 0; c < n; c++) {
                rt_real t = Quz[j * n + c];
                for (int b = 0; b < nu; b++) t += Quu[j * nu + b] * K[b * n + c];
                M[j * n + c] = t;
            }
        /* the upper triangle, input by input (contiguous rows), then mirrored: Vzz is symmetric */
        for (int a = 0; a < n; a++) memcpy(Vzz + a * n + a, Qzz + a * n + a, sizeof(rt_real) * (size_t)(n - a));
        for (int j = 0; j < nu; j++) {
            const rt_real *Kj = K + j * n, *Mj = M + j * n, *Qj = Quz + j * n;
            for (int a = 0; a < n; a++) {
                const rt_real ka = Kj[a], qa = Qj[a];
                rt_real *row = Vzz + a * n;
                for (int c = a; c < n; c++) row[c] += ka * Mj[c] + qa * Kj[c];
            }
        }
        for (int a = 0; a < n; a++)
            for (int c = a + 1; c < n; c++) Vzz[c * n + a] = Vzz[a * n + c];
    }
    dV[0] = dV1, dV[1] = dV2;
    return 1;
}

static rt_real policy_rollout(const problem *p, const rt_real *x0, const rt_real *x_bar, const rt_real *u_bar,
                              rt_real alpha, ddp_ws *w) {
    const int nx = p->nx, nu = p->nu, n = nx + nu;
    rt_real *x = w->x_new, *u = w->u_new, *dz = w->dz;
    memcpy(x, x0, sizeof(rt_real) * (size_t)nx);
    memset(dz, 0, sizeof(rt_real) * (size_t)n);
    for (int i = 0; i < p->H; i++) {
        const rt_real *K = w->K + (size_t)i * nu * n;
        for (int a = 0; a < nx; a++) dz[a] = x[i * nx + a] - x_bar[i * nx + a];
        for (int j = 0; j < nu; j++) {
            rt_real t = 0;
            for (int c = 0; c < n; c++) t += K[j * n + c] * dz[c];
            u[i * nu + j] = clip(u_bar[i * nu + j] + alpha * w->k[i * nu + j] + t, p->s->u_low[j], p->s->u_high[j]);
        }
        for (int j = 0; j < nu; j++) dz[nx + j] = u[i * nu + j] - u_bar[i * nu + j];
        rt_model_step(p->m, x + i * nx, u + i * nu, x + (i + 1) * nx, NULL, NULL, w->model);
    }
    return cost_of(p, x, u, w->tmp);
}

static void raise_mu(const rt_ddp_settings *s, rt_real *mu, rt_real *dmu) {
    *dmu = *dmu * s->mu_factor > s->mu_factor ? *dmu * s->mu_factor : s->mu_factor;
    *mu = *mu * *dmu > s->mu_min ? *mu * *dmu : s->mu_min;
}

rt_ddp_result rt_ddp_solve(const rt_model *m, const rt_ddp_settings *s, const rt_real *x0, const rt_real *y_ref,
                           const rt_real *u_ref, const rt_real *u_prev, const rt_real *P_T, const rt_real *z_T,
                           rt_real *u, rt_real *x, rt_real *work) {
    rt_ddp_result res = {0, 0, 0, RT_OK};
    const int nx = rt_model_nx(m), nu = rt_model_nu(m), H = s->horizon, n = nx + nu;
    if (nu > RT_MAX_NU || H < 1 || s->ny < 1) { res.status = RT_E_ARGS; return res; }
    ddp_ws w;
    carve(m, s, work, &w);
    const problem p = {m, s, y_ref, u_ref, u_prev, P_T, z_T, nx, nu, s->ny, H};
    for (int i = 0; i < H; i++)
        for (int j = 0; j < nu; j++) u[i * nu + j] = clip(u[i * nu + j], s->u_low[j], s->u_high[j]);
    rt_real cost = rollout_linearise(&p, x0, u, x, &w);
    res.cost = cost;
    if (!isfinite(cost)) { res.status = RT_E_NONFINITE_START; return res; }
    memset(w.k, 0, sizeof(rt_real) * (size_t)H * nu);
    rt_real mu = s->mu0, dmu = 1, dV[2];
    int it;
    for (it = 1; it <= s->max_iter; it++) {
        res.iterations = it;
        rt_real cost_new = 0;
        int accepted = 0, done = 0;
        for (int second = s->second_order && rt_model_has_hessian(m) ? 1 : 0; second >= 0 && !accepted; second--) {
            /* Newton first, Gauss-Newton where it fails */
            if (!backward(&p, x, u, mu, second, &w, dV)) continue;
            memcpy(w.k, w.k_new, sizeof(rt_real) * (size_t)H * nu);
            memcpy(w.K, w.K_new, sizeof(rt_real) * (size_t)H * nu * n);
            if (-(dV[0] + dV[1]) <= s->tol * cost) { done = 1; break; }
            rt_real alpha = 1;
            for (int t = 0; t < s->ls_steps; t++) {
                cost_new = policy_rollout(&p, x0, x, u, alpha, &w);
                const rt_real predicted = -(alpha * dV[0] + alpha * alpha * dV[1]);
                if (cost_new < cost && cost - cost_new >= s->ls_accept * predicted) { accepted = 1; break; }
                alpha *= s->ls_factor;
            }
        }
        if (done) { res.converged = 1; break; }
        if (!accepted) {
            raise_mu(s, &mu, &dmu);
            if (mu > s->mu_max) break;
            continue;
        }
        dmu = dmu / s->mu_factor < 1 / s->mu_factor ? dmu / s->mu_factor : 1 / s->mu_factor;
        mu = mu * dmu > s->mu_min ? mu * dmu : 0;
        const rt_real decrease = cost - cost_new;
        memcpy(x, w.x_new, sizeof(rt_real) * (size_t)(H + 1) * nx);
        memcpy(u, w.u_new, sizeof(rt_real) * (size_t)H * nu);
        cost = cost_new;
        if (decrease < s->tol * (cost + decrease)) { res.converged = 1; break; }
        if (it < s->max_iter) linearise(&p, x, u, &w); /* for the next iteration only (the real-time one has none) */
    }
    res.cost = cost;
    return res;
}
