/* The CE 150 nominal gray box over one sample (rt_control.h; Python: GrayBoxControlModel of
 * pipeline/control/model.py over CE150Nominal.step of pipeline/plants/ce150): RK4 in `substeps` steps with
 * the inelastic stops after each, the inputs saturated to [-1, 1], central-difference Jacobians. */
#include <math.h>
#include <string.h>

#include "rt_control.h"

enum { WM = 0, PSI = 1, DPSI = 2, WT = 3, DPHI = 4, PHI = 5 };

size_t rt_ce150_work_reals(void) { return (size_t)(2 * (RT_CE150_NX + RT_CE150_NU) + 1) * RT_CE150_NX; }

static rt_real clip1(rt_real v) { return v < -1 ? -1 : (v > 1 ? 1 : v); }

static void rhs(const rt_ce150 *p, const rt_real *x, rt_real um, rt_real ut, rt_real *d) {
    const rt_real wm = x[WM], psi = x[PSI], dpsi = x[DPSI], wt = x[WT], dphi = x[DPHI], phi = x[PHI];
    const rt_real dwm = (um - wm) / p->T_M;
    const rt_real awm = wm < 0 ? -wm : wm, awt = wt < 0 ? -wt : wt;
    d[WM] = dwm;
    d[PSI] = dpsi;
    d[DPSI] = ((p->a1 * awm + p->b1) * wm - p->B_psi * dpsi - p->tau_g * RT_COS(psi) + p->K_gy * RT_SIN(psi) * dphi * wm)
              / p->I;
    d[WT] = (ut - wt) / p->T_T;
    d[DPHI] = ((p->a2 * awt + p->b2) * wt - p->B_phi * dphi - p->K_r * (wm + p->T_d * dwm) - p->k_c * phi) / p->I_phi;
    d[PHI] = dphi;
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

void rt_ce150_step(const rt_ce150 *p, const rt_real *x, const rt_real *u, rt_real *xn, rt_real *A, rt_real *B,
                   rt_real *work) {
    (void)work;
    integrate(p, x, u, xn);
    if (A == NULL || B == NULL) return;
    enum { N = RT_CE150_NX + RT_CE150_NU };
    rt_real z[N], zp[N], fp[RT_CE150_NX], fm[RT_CE150_NX];
    memcpy(z, x, sizeof(rt_real) * RT_CE150_NX);
    memcpy(z + RT_CE150_NX, u, sizeof(rt_real) * RT_CE150_NU);
    for (int j = 0; j < N; j++) {
        const rt_real az = z[j] < 0 ? -z[j] : z[j], h = p->eps * (az > 1 ? az : 1);
        memcpy(zp, z, sizeof zp);
        zp[j] = z[j] + h;
        integrate(p, zp, zp + RT_CE150_NX, fp);
        zp[j] = z[j] - h;
        integrate(p, zp, zp + RT_CE150_NX, fm);
        for (int i = 0; i < RT_CE150_NX; i++) {
            const rt_real g = (fp[i] - fm[i]) / (2 * h);
            if (j < RT_CE150_NX)
                A[i * RT_CE150_NX + j] = g;
            else
                B[i * RT_CE150_NU + (j - RT_CE150_NX)] = g;
        }
    }
}
