/* A control model: the nnss network or the CE 150 gray box, behind a line of input delay (rt_control.h;
 * Python: DelayedControlModel of pipeline/control/model.py). */
#include <string.h>

#include "rt_control.h"

int rt_model_base_nx(const rt_model *m) { return m->mlp ? m->mlp->nx : RT_CE150_NX; }
int rt_model_nu(const rt_model *m) { return m->mlp ? m->mlp->nu : RT_CE150_NU; }
int rt_model_nx(const rt_model *m) { return rt_model_base_nx(m) + m->delay * rt_model_nu(m); }

size_t rt_model_work_reals(const rt_model *m) {
    const size_t n = (size_t)rt_model_base_nx(m), nu = (size_t)rt_model_nu(m);
    const size_t base = m->mlp ? rt_mlp_work_reals(m->mlp) : rt_ce150_work_reals();
    const size_t step = base + n * n + n * nu;
    const size_t hess = m->mlp ? rt_mlp_hessian_work_reals(m->mlp) + (n + nu) * (n + nu) : 0;
    return step > hess ? step : hess;
}

static void base_step(const rt_model *m, const rt_real *x, const rt_real *u, rt_real *xn, rt_real *A, rt_real *B,
                      rt_real *work) {
    if (m->mlp)
        rt_mlp_step(m->mlp, x, u, xn, A, B, work);
    else
        rt_ce150_step(m->gray, x, u, xn, A, B, work);
}

void rt_model_step(const rt_model *m, const rt_real *z, const rt_real *u, rt_real *zn, rt_real *A, rt_real *B,
                   rt_real *work) {
    const int n = rt_model_base_nx(m), nu = rt_model_nu(m), d = m->delay, nz = n + d * nu;
    if (!d) {
        base_step(m, z, u, zn, A, B, work);
        return;
    }
    const rt_real *acting = z + n + (d - 1) * nu; /* the oldest input in flight acts now */
    const int jac = A != NULL && B != NULL;
    /* the base Jacobians go to the scratch after the base model's work, then into A's top-left */
    rt_real *A0 = work + (m->mlp ? rt_mlp_work_reals(m->mlp) : rt_ce150_work_reals()), *B0 = A0 + (size_t)n * n;
    base_step(m, z, acting, zn, jac ? A0 : NULL, jac ? B0 : NULL, work);
    for (int i = d - 1; i >= 1; i--) /* the line moves on */
        for (int j = 0; j < nu; j++) zn[n + i * nu + j] = z[n + (i - 1) * nu + j];
    for (int j = 0; j < nu; j++) zn[n + j] = u[j];
    if (!jac) return;
    memset(A, 0, sizeof(rt_real) * (size_t)nz * nz);
    memset(B, 0, sizeof(rt_real) * (size_t)nz * nu);
    for (int r = 0; r < n; r++) {
        for (int c = 0; c < n; c++) A[r * nz + c] = A0[r * n + c];
        for (int c = 0; c < nu; c++) A[r * nz + n + (d - 1) * nu + c] = B0[r * nu + c];
    }
    for (int j = 0; j < nu; j++) B[(n + j) * nu + j] = 1;
    for (int i = 1; i < d; i++)
        for (int j = 0; j < nu; j++) A[(n + i * nu + j) * nz + n + (i - 1) * nu + j] = 1;
}

int rt_model_has_hessian(const rt_model *m) { return m->mlp != NULL; }

void rt_model_hessian(const rt_model *m, const rt_real *z, const rt_real *u, const rt_real *lam, rt_real *H,
                      rt_real *work) {
    const int n = rt_model_base_nx(m), nu = rt_model_nu(m), d = m->delay, N = n + d * nu + nu;
    if (!m->mlp) { /* no curvature: the Gauss-Newton passes need none */
        memset(H, 0, sizeof(rt_real) * (size_t)N * N);
        return;
    }
    if (!d) {
        rt_mlp_hessian(m->mlp, z, u, lam, H, work);
        return;
    }
    rt_real *Hb = work + rt_mlp_hessian_work_reals(m->mlp);
    const int nb = n + nu;
    rt_mlp_hessian(m->mlp, z, z + n + (d - 1) * nu, lam, Hb, work);
    memset(H, 0, sizeof(rt_real) * (size_t)N * N);
    for (int a = 0; a < nb; a++) {
        const int ia = a < n ? a : n + (d - 1) * nu + (a - n);
        for (int c = 0; c < nb; c++) H[ia * N + (c < n ? c : n + (d - 1) * nu + (c - n))] = Hb[a * nb + c];
    }
}
