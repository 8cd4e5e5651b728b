/* The CE 150 nominal gray box over one sample (rt_control.h; Python: GrayBoxControlModel of
 * pipeline/control/model.py over CE150Nominal.step of pipeline/plants/ce150): RK4 in `substeps` steps with
 * the inelastic stops after each, the inputs saturated to [-1, 1]; the Jacobians of that map by RK4's
 * sensitivities of the analytic continuous-time ones. */
#include <math.h>
#include <string.h>

#include "rt_control.h"

enum { WM = 0, PSI = 1, DPSI = 2, WT = 3, DPHI = 4, PHI = 5 };

size_t rt_ce150_work_reals(void) { return 1; /* everything on the stack */ }

static rt_real clip1(rt_real v) { return v < -1 ? -1 : (v > 1 ? 1 : v); }

/* the right-hand side at x with sn = sin(psi), cs = cos(psi) given (the sensitivity pass needs them too) */
static void rhs_sc(const rt_ce150 *p, const rt_real *x, rt_real um, rt_real ut, rt_real sn, rt_real cs, rt_real *d) {
    const rt_real wm = x[WM], dpsi = x[DPSI], wt = x[WT], dphi = x[DPHI], phi = x[PHI];
    const rt_real dwm = (um - wm) / p->T_M;
    const rt_real awm = wm < 0 ? -wm : wm, awt = wt < 0 ? -wt : wt;
    d[WM] = dwm;
    d[PSI] = dpsi;
    d[DPSI] = ((p->a1 * awm + p->b1) * wm - p->B_psi * dpsi - p->tau_g * cs + p->K_gy * sn * dphi * wm) / p->I;
    d[WT] = (ut - wt) / p->T_T;
    d[DPHI] = ((p->a2 * awt + p->b2) * wt - p->B_phi * dphi - p->K_r * (wm + p->T_d * dwm) - p->k_c * phi) / p->I_phi;
    d[PHI] = dphi;
}

static void rhs(const rt_ce150 *p, const rt_real *x, rt_real um, rt_real ut, rt_real *d) {
    rhs_sc(p, x, um, ut, RT_SIN(x[PSI]), RT_COS(x[PSI]), d);
}

static void stop(rt_real *x, int ia, int iv, rt_real low, rt_real high) {
    if (x[ia] >= high) {
        x[ia] = high;
        if (x[iv] > 0) x[iv] = 0;
    } else if (x[ia] <= low) {
        x[ia] = low;
        if (x[iv] < 0) x[iv] = 0;
    }
}

static void integrate(const rt_ce150 *p, const rt_real *x0, const rt_real *u, rt_real *x) {
    const rt_real um = clip1(u[0]), ut = clip1(u[1]), h = p->ts / (rt_real)p->substeps;
    const rt_real half = (rt_real)0.5 * h, sixth = h / (rt_real)6;
    rt_real k1[RT_CE150_NX], k2[RT_CE150_NX], k3[RT_CE150_NX], k4[RT_CE150_NX], t[RT_CE150_NX];
    memcpy(x, x0, sizeof(rt_real) * RT_CE150_NX);
    for (int s = 0; s < p->substeps; s++) {
        rhs(p, x, um, ut, k1);
        for (int i = 0; i < RT_CE150_NX; i++) t[i] = x[i] + half * k1[i];
        rhs(p, t, um, ut, k2);
        for (int i = 0; i < RT_CE150_NX; i++) t[i] = x[i] + half * k2[i];
        rhs(p, t, um, ut, k3);
        for (int i = 0; i < RT_CE150_NX; i++) t[i] = x[i] + h * k3[i];
        rhs(p, t, um, ut, k4);
        for (int i = 0; i < RT_CE150_NX; i++) x[i] = x[i] + sixth * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]);
        stop(x, PSI, DPSI, p->psi_low, p->psi_high);
        stop(x, PHI, DPHI, p->phi_low, p->phi_high);
    }
}

enum { N = RT_CE150_NX, M = RT_CE150_NX + RT_CE150_NU };

/* One RK4 stage at x: the right-hand side k, and d = A S + B E (E selects the input columns of the
 * 6 x 8 sensitivity S) with A (6 x 6), B (6 x 2) the continuous-time Jacobians of rhs
 * (CE150Nominal.jacobians; the saturation's derivative 1 inside [-1, 1] and 0 outside). A has 14
 * non-zeros: only they are multiplied, in the dense product's order (its other terms add exact
 * zeros), so d is the dense product's to the last bit at a third of its work. */
static void stage(const rt_ce150 *p, const rt_real *x, const rt_real *u, const rt_real *S, rt_real *k, rt_real *d) {
    const rt_real wm = x[WM], psi = x[PSI], wt = x[WT], dphi = x[DPHI];
    const rt_real sm = (u[0] < 0 ? -u[0] : u[0]) <= 1 ? 1 : 0, st = (u[1] < 0 ? -u[1] : u[1]) <= 1 ? 1 : 0;
    const rt_real s = RT_SIN(psi), c = RT_COS(psi), awm = wm < 0 ? -wm : wm, awt = wt < 0 ? -wt : wt;
    rhs_sc(p, x, clip1(u[0]), clip1(u[1]), s, c, k);
    const rt_real a00 = -1 / p->T_M, b00 = sm / p->T_M;
    const rt_real a20 = (2 * p->a1 * awm + p->b1 + p->K_gy * s * dphi) / p->I;
    const rt_real a21 = (p->tau_g * s + p->K_gy * c * dphi * wm) / p->I;
    const rt_real a22 = -p->B_psi / p->I, a24 = p->K_gy * s * wm / p->I;
    const rt_real a33 = -1 / p->T_T, b31 = st / p->T_T;
    const rt_real a40 = -p->K_r * (1 - p->T_d / p->T_M) / p->I_phi, a43 = (2 * p->a2 * awt + p->b2) / p->I_phi;
    const rt_real a44 = -p->B_phi / p->I_phi, a45 = -p->k_c / p->I_phi;
    const rt_real b40 = -p->K_r * p->T_d * sm / (p->T_M * p->I_phi);
    const rt_real *S0 = S, *S1 = S + M, *S2 = S + 2 * M, *S3 = S + 3 * M, *S4 = S + 4 * M, *S5 = S + 5 * M;
    for (int j = 0; j < M; j++) {
        const int in = j >= N;
        rt_real v0 = in && j == N ? b00 : 0, v2 = 0, v3 = in && j == N + 1 ? b31 : 0, v4 = in && j == N ? b40 : 0;
        v0 += a00 * S0[j];
        v2 += a20 * S0[j];
        v2 += a21 * S1[j];
        v2 += a22 * S2[j];
        v2 += a24 * S4[j];
        v3 += a33 * S3[j];
        v4 += a40 * S0[j];
        v4 += a43 * S3[j];
        v4 += a44 * S4[j];
        v4 += a45 * S5[j];
        d[0 * M + j] = v0;
        d[1 * M + j] = 0 + S2[j];
        d[2 * M + j] = v2;
        d[3 * M + j] = v3;
        d[4 * M + j] = v4;
        d[5 * M + j] = 0 + S4[j];
    }
}

static void stop_sens(rt_real *x, rt_real *S, int ia, int iv, rt_real low, rt_real high) {
    if (x[ia] >= high || x[ia] <= low) {
        const int outward = x[ia] >= high ? x[iv] > 0 : x[iv] < 0;
        x[ia] = x[ia] >= high ? high : low;
        memset(S + ia * M, 0, sizeof(rt_real) * M);
        if (outward) {
            x[iv] = 0;
            memset(S + iv * M, 0, sizeof(rt_real) * M);
        }
    }
}

void rt_ce150_step(const rt_ce150 *p, const rt_real *x, const rt_real *u, rt_real *xn, rt_real *A, rt_real *B,
                   rt_real *work) {
    (void)work;
    if (A == NULL || B == NULL) {
        integrate(p, x, u, xn);
        return;
    }
    /* RK4's sensitivities S = d x / d [x0, u] (GrayBoxControlModel.f_and_jacobians) carried beside the
       state through the same steps: the state they end on is the step's */
    const rt_real h = p->ts / (rt_real)p->substeps, coef[3] = {(rt_real)0.5 * h, (rt_real)0.5 * h, h};
    rt_real xs[N], S[N * M], xi[N], Si[N * M], k[4][N], d[4][N * M];
    memcpy(xs, x, sizeof xs);
    memset(S, 0, sizeof S);
    for (int i = 0; i < N; i++) S[i * M + i] = 1;
    for (int s = 0; s < p->substeps; s++) {
        memcpy(xi, xs, sizeof xi);
        memcpy(Si, S, sizeof Si);
        for (int st = 0; st < 4; st++) {
            stage(p, xi, u, Si, k[st], d[st]);
            if (st < 3) {
                for (int i = 0; i < N; i++) xi[i] = xs[i] + coef[st] * k[st][i];
                for (int i = 0; i < N * M; i++) Si[i] = S[i] + coef[st] * d[st][i];
            }
        }
        const rt_real sixth = h / (rt_real)6;
        for (int i = 0; i < N; i++) xs[i] = xs[i] + sixth * (k[0][i] + 2 * k[1][i] + 2 * k[2][i] + k[3][i]);
        for (int i = 0; i < N * M; i++) S[i] = S[i] + sixth * (d[0][i] + 2 * d[1][i] + 2 * d[2][i] + d[3][i]);
        stop_sens(xs, S, PSI, DPSI, p->psi_low, p->psi_high);
        stop_sens(xs, S, PHI, DPHI, p->phi_low, p->phi_high);
    }
    memcpy(xn, xs, sizeof xs);
    for (int i = 0; i < N; i++) {
        for (int j = 0; j < N; j++) A[i * N + j] = S[i * M + j];
        for (int j = 0; j < RT_CE150_NU; j++) B[i * RT_CE150_NU + j] = S[i * M + N + j];
    }
}
