/* The LQI law on the EKF's estimate, host-in-the-loop timing (rt_control.h; Python: EKF and LQIController of
 * pipeline/control/lqi.py and make_controller of pipeline/control/closed_loop.py). */
#include <string.h>

#include "rt_control.h"

size_t rt_ekf_work_reals(const rt_model *base) {
    const size_t n = (size_t)rt_model_nx(base), nu = (size_t)rt_model_nu(base);
    return rt_model_work_reals(base) + 2 * n * n + n * nu + n;
}

void rt_ekf_predict(const rt_model *base, rt_real *x, rt_real *P, const rt_real *u, const rt_real *q_var,
                    rt_real *work) {
    const int n = rt_model_nx(base), nu = rt_model_nu(base);
    rt_real *A = work + rt_model_work_reals(base), *B = A + (size_t)n * n, *AP = B + (size_t)n * nu, *xn = AP + (size_t)n * n;
    rt_model_step(base, x, u, xn, A, B, work);
    memcpy(x, xn, sizeof(rt_real) * (size_t)n);
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) {
            rt_real s = 0;
            for (int k = 0; k < n; k++) s += A[i * n + k] * P[k * n + j];
            AP[i * n + j] = s;
        }
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) {
            rt_real s = i == j ? q_var[i] : 0;
            for (int k = 0; k < n; k++) s += AP[i * n + k] * A[j * n + k];
            P[i * n + j] = s;
        }
}

int rt_ekf_update(int n, int ny, const int *out_idx, const rt_real *r_var, rt_real *x, rt_real *P, const rt_real *y) {
    rt_real S[RT_MAX_NY * RT_MAX_NY], L[RT_MAX_NY * RT_MAX_NY], e[RT_MAX_NY];
    if (ny > RT_MAX_NY) return RT_E_ARGS;
    for (int a = 0; a < ny; a++)
        for (int b = 0; b < ny; b++) S[a * ny + b] = P[out_idx[a] * n + out_idx[b]] + (a == b ? r_var[a] : 0);
    for (int i = 0; i < ny; i++) /* Cholesky S = L L^T */
        for (int j = 0; j <= i; j++) {
            rt_real s = S[i * ny + j];
            for (int k = 0; k < j; k++) s -= L[i * ny + k] * L[j * ny + k];
            if (i == j) {
                if (!(s > 0)) return RT_E_ARGS;
                L[i * ny + i] = RT_SQRT(s);
            } else {
                L[i * ny + j] = s / L[j * ny + j];
            }
        }
    for (int a = 0; a < ny; a++) e[a] = y[a] - x[out_idx[a]];
    /* K = P[:, idx] S^-1, row by row: solve S k = P[i, idx] */
    rt_real Kall[RT_MAX_STATE * RT_MAX_NY];
    if (n > RT_MAX_STATE) return RT_E_ARGS;
    for (int i = 0; i < n; i++) {
        rt_real v[RT_MAX_NY];
        for (int a = 0; a < ny; a++) {
            rt_real s = P[i * n + out_idx[a]];
            for (int k = 0; k < a; k++) s -= L[a * ny + k] * v[k];
            v[a] = s / L[a * ny + a];
        }
        for (int a = ny - 1; a >= 0; a--) {
            rt_real s = v[a];
            for (int k = a + 1; k < ny; k++) s -= L[k * ny + a] * v[k];
            v[a] = s / L[a * ny + a];
        }
        for (int a = 0; a < ny; a++) Kall[i * ny + a] = v[a];
    }
    for (int i = 0; i < n; i++)
        for (int a = 0; a < ny; a++) x[i] += Kall[i * ny + a] * e[a];
    /* P <- P - K P[idx, :], symmetrised (computed from a copy of the rows P[idx, :]) */
    rt_real rows[RT_MAX_NY * RT_MAX_STATE];
    for (int a = 0; a < ny; a++) memcpy(rows + a * n, P + (size_t)out_idx[a] * n, sizeof(rt_real) * (size_t)n);
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) {
            rt_real s = 0;
            for (int a = 0; a < ny; a++) s += Kall[i * ny + a] * rows[a * n + j];
            P[i * n + j] -= s;
        }
    for (int i = 0; i < n; i++)
        for (int j = i + 1; j < n; j++) {
            const rt_real v = (rt_real)0.5 * (P[i * n + j] + P[j * n + i]);
            P[i * n + j] = P[j * n + i] = v;
        }
    return RT_OK;
}

rt_real rt_polyval(const rt_real *c, int n, rt_real s) {
    rt_real v = 0;
    for (int k = 0; k < n; k++) v = v * s + c[k];
    return v;
}

void rt_schedule_weights(const rt_real *grid, int g, rt_real s, int *i, int *j, rt_real *w) {
    if (g == 1) { *i = *j = 0, *w = 0; return; }
    s = s < grid[0] ? grid[0] : (s > grid[g - 1] ? grid[g - 1] : s);
    int k = 0; /* searchsorted(grid, s) - 1, clamped to [0, g - 2] */
    while (k < g && grid[k] < s) k++;
    k -= 1;
    k = k < 0 ? 0 : (k > g - 2 ? g - 2 : k);
    *i = k, *j = k + 1, *w = (s - grid[k]) / (grid[k + 1] - grid[k]);
}

void rt_lqi_law(const rt_lqi *c, rt_real *z, const rt_real *x_hat, const rt_real *ref, rt_real *u_out) {
    const int nx = c->nx, nu = c->nu, ny = c->ny, nk = nx + ny;
    int i, j;
    rt_real w;
    rt_schedule_weights(c->grid, c->n_points, ref[c->sched], &i, &j, &w);
    rt_real xd[RT_MAX_STATE], u[RT_MAX_NU];
    for (int a = 0; a < nx; a++) xd[a] = (1 - w) * c->x0[i * nx + a] + w * c->x0[j * nx + a];
    for (int o = 0; o < ny; o++) xd[c->out_idx[o]] = ref[o];
    for (int r = 0; r < nu; r++) {
        rt_real v = (1 - w) * c->u0[i * nu + r] + w * c->u0[j * nu + r];
        const rt_real *Ki = c->K + ((size_t)i * nu + r) * nk, *Kj = c->K + ((size_t)j * nu + r) * nk;
        for (int a = 0; a < nx; a++) v -= ((1 - w) * Ki[a] + w * Kj[a]) * (x_hat[a] - xd[a]);
        for (int o = 0; o < ny; o++) v -= ((1 - w) * Ki[nx + o] + w * Kj[nx + o]) * z[o];
        u[r] = v;
    }
    for (int o = 0; o < ny; o++) { /* conditional integration */
        const rt_real dz = c->ts * (ref[o] - x_hat[c->out_idx[o]]);
        int pushes = 0;
        for (int r = 0; r < nu; r++) {
            const rt_real *Ki = c->K + ((size_t)i * nu + r) * nk, *Kj = c->K + ((size_t)j * nu + r) * nk;
            const rt_real grow = -((1 - w) * Ki[nx + o] + w * Kj[nx + o]) * dz;
            pushes |= (u[r] > c->u_high[r] && grow > 0) || (u[r] < c->u_low[r] && grow < 0);
        }
        if (!pushes) z[o] += dz;
    }
    for (int r = 0; r < nu; r++) u_out[r] = u[r] < c->u_low[r] ? c->u_low[r] : (u[r] > c->u_high[r] ? c->u_high[r] : u[r]);
}

void rt_lqi_loop_reset(rt_lqi_loop *s, const rt_real *x_start, const rt_real *p0_var, int n) {
    memset(s, 0, sizeof *s);
    memcpy(s->x, x_start, sizeof(rt_real) * (size_t)n);
    for (int i = 0; i < n; i++) s->P[i * n + i] = p0_var[i];
}

int rt_lqi_loop_step(const rt_lqi *c, const rt_model *base, const rt_ekf_noise *nz, rt_lqi_loop *s, const rt_real *y,
                     const rt_real *ref, rt_real *u, rt_real *work) {
    const int n = rt_model_nx(base), nu = rt_model_nu(base), d = c->delay;
    if (s->started) rt_ekf_predict(base, s->x, s->P, s->given + d * nu, nz->q_var, work); /* the input that acted */
    const int st = rt_ekf_update(n, c->ny, c->out_idx, nz->r_var, s->x, s->P, y);
    if (st != RT_OK) return st;
    rt_real xe[RT_MAX_STATE];
    memcpy(xe, s->x, sizeof(rt_real) * (size_t)n);
    memcpy(xe + n, s->given, sizeof(rt_real) * (size_t)(d * nu)); /* the inputs in flight, newest first */
    rt_lqi_law(c, s->z, xe, ref, u);
    memmove(s->given + nu, s->given, sizeof(rt_real) * (size_t)(d * nu));
    memcpy(s->given, u, sizeof(rt_real) * (size_t)nu);
    s->started = 1;
    return RT_OK;
}

/* ---- the scheduled polynomial controllers (PolynomialController of pipeline/control/polynomial.py) ---- */

void rt_poly_reset(rt_poly_state *s) { memset(s, 0, sizeof *s); }

static rt_wide polyval_wide(const rt_wide *c, int n, rt_wide s) {
    rt_wide v = 0;
    for (int k = 0; k < n; k++) v = v * s + c[k];
    return v;
}

/* s clamped to the schedule's grid */
static rt_wide on_grid(const rt_poly *c, rt_wide s) {
    return s < c->grid[0] ? c->grid[0] : (s > c->grid[c->n_points - 1] ? c->grid[c->n_points - 1] : s);
}

void rt_poly_step(const rt_poly *c, rt_poly_state *s, const rt_real *y, const rt_real *ref, rt_real *u_out) {
    const int G = c->n_points, L = c->n_loops, n = c->n_coef, nu = c->nu;
    const rt_wide sv = (rt_wide)y[c->sched];
    rt_wide w = 0, ff[RT_MAX_NU], u[RT_MAX_NU];
    int i = 0, j = 0;
    const rt_wide sc = on_grid(c, sv);
    if (G > 1) { /* rt_schedule_weights in double: searchsorted(grid, s) - 1, clamped to [0, G - 2] */
        int k = 0;
        while (k < G && c->grid[k] < sc) k++;
        k -= 1;
        k = k < 0 ? 0 : (k > G - 2 ? G - 2 : k);
        i = k, j = k + 1, w = (sc - c->grid[k]) / (c->grid[k + 1] - c->grid[k]);
    }
    const rt_wide fc = c->ff_ref ? on_grid(c, (rt_wide)ref[c->sched]) : sc; /* the feedforward's angle */
    for (int r = 0; r < nu; r++) ff[r] = polyval_wide(c->ff + r * c->ff_n, c->ff_n, fc); /* feedforward */
    for (int l = 0; l < L; l++) { /* the reference-rate feedforward: part of the feedforward (anti-windup) */
        const rt_wide r_now = (rt_wide)ref[c->loop_out[l]];
        if (s->started && c->rate_ff[l] != 0) ff[c->loop_in[l]] += c->rate_ff[l] * (r_now - s->r_prev[l]) / c->ts;
        s->r_prev[l] = r_now;
    }
    s->started = 1;
    for (int r = 0; r < nu; r++) u[r] = ff[r];
    for (int l = 0; l < L; l++) {
        const rt_wide *pi = c->p + ((size_t)l * G + i) * n, *pj = c->p + ((size_t)l * G + j) * n;
        const rt_wide *qi = c->q + ((size_t)l * G + i) * n, *qj = c->q + ((size_t)l * G + j) * n;
        rt_wide *e = s->e + l * RT_MAX_COEF, *ufb = s->ufb + l * RT_MAX_COEF;
        const int o = c->loop_out[l];
        for (int k = n - 1; k > 0; k--) e[k] = e[k - 1];
        e[0] = (rt_wide)ref[o] - (rt_wide)y[o];
        rt_wide fb = 0;
        for (int k = 0; k < n; k++) fb += ((1 - w) * qi[k] + w * qj[k]) * e[k];
        for (int k = 1; k < n; k++) fb -= ((1 - w) * pi[k] + w * pj[k]) * ufb[k - 1];
        u[c->loop_in[l]] += fb;
    }
    for (int r = 0; r < nu; r++) u[r] = u[r] < c->u_low[r] ? c->u_low[r] : (u[r] > c->u_high[r] ? c->u_high[r] : u[r]);
    for (int l = 0; l < L; l++) { /* anti-windup: the feedback that was applied */
        rt_wide *ufb = s->ufb + l * RT_MAX_COEF;
        for (int k = n - 1; k > 0; k--) ufb[k] = ufb[k - 1];
        ufb[0] = u[c->loop_in[l]] - ff[c->loop_in[l]];
    }
    for (int r = 0; r < nu; r++) u_out[r] = (rt_real)u[r];
}

int rt_lqi_loop_run(const rt_lqi *c, const rt_model *base, const rt_ekf_noise *nz, rt_lqi_loop *s, int steps,
                    const rt_real *Y, const rt_real *REF, rt_real *U, rt_real *work) {
    for (int k = 0; k < steps; k++) {
        const int st = rt_lqi_loop_step(c, base, nz, s, Y + k * c->ny, REF + k * c->ny, U + k * c->nu, work);
        if (st != RT_OK) return st;
    }
    return RT_OK;
}
