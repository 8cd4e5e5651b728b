/* The MPC on the EKF's estimate, host-in-the-loop timing (rt_control.h; Python: the "mpc" branch of
 * make_controller in pipeline/control/closed_loop.py and BoxDDP.step of pipeline/control/mpc.py). */
#include <string.h>

#include "rt_control.h"

size_t rt_mpc_loop_work_reals(const rt_model *base, const rt_model *delayed, const rt_ddp_settings *s) {
    const size_t a = rt_ekf_work_reals(base), b = rt_ddp_work_reals(delayed, s);
    return a > b ? a : b;
}

void rt_mpc_loop_reset(rt_mpc_loop *s, const rt_real *x_start, const rt_real *p0_var, int n) {
    memset(s, 0, sizeof *s);
    memcpy(s->x, x_start, sizeof(rt_real) * (size_t)n);
    for (int i = 0; i < n; i++) s->P[i * n + i] = p0_var[i];
}

int rt_mpc_loop_step(const rt_mpc *c, const rt_model *base, const rt_model *delayed, const rt_ekf_noise *nz,
                     rt_mpc_loop *s, const rt_real *y, const rt_real *ref, rt_real *u, rt_real *work) {
    const rt_ddp_settings *ds = c->ddp;
    const int n = rt_model_nx(base), nu = rt_model_nu(base), d = delayed->delay, nx = n + d * nu, H = ds->horizon;
    const int ny = ds->ny, G = c->n_points;
    if (nx > RT_MAX_STATE || H > RT_MAX_H || nu > RT_MAX_NU || ny > RT_MAX_NY) return RT_E_ARGS;
    if (s->started) rt_ekf_predict(base, s->x, s->P, s->given + d * nu, nz->q_var, work);
    const int st = rt_ekf_update(n, ny, ds->out_idx, nz->r_var, s->x, s->P, y);
    if (st != RT_OK) return st;
    rt_real z[RT_MAX_STATE], u_ref[RT_MAX_NU], yr[RT_MAX_H * RT_MAX_NY], ur[RT_MAX_H * RT_MAX_NU];
    rt_real xs[(RT_MAX_H + 1) * RT_MAX_STATE], zt[RT_MAX_STATE + RT_MAX_NU];
    memcpy(z, s->x, sizeof(rt_real) * (size_t)n);
    memcpy(z + n, s->given, sizeof(rt_real) * (size_t)(d * nu));
    /* the feedforward at the reference's elevation, clamped to the grid */
    rt_real sv = ref[0];
    sv = sv < c->grid[0] ? c->grid[0] : (sv > c->grid[G - 1] ? c->grid[G - 1] : sv);
    for (int r = 0; r < nu; r++) u_ref[r] = rt_polyval(c->ff + r * c->ff_n, c->ff_n, sv);
    rt_real rs[RT_MAX_NY]; /* the reference the MPC follows: offset-free, shifted by the error's integral */
    memcpy(rs, ref, sizeof(rt_real) * (size_t)ny);
    if (c->ki) {
        if (ny != nu) return RT_E_ARGS;
        for (int o = 0; o < ny; o++) {
            if (!s->started || (ds->u_low[o] < s->given[o] && s->given[o] < ds->u_high[o]))
                s->integral[o] += c->ts * (ref[o] - y[o]);
            rs[o] = ref[o] + c->ki[o] * s->integral[o];
        }
    }
    const rt_real *u_prev = s->started ? s->given : u_ref;
    for (int i = 0; i < H; i++) {
        memcpy(yr + i * ny, rs, sizeof(rt_real) * (size_t)ny);
        memcpy(ur + i * nu, u_ref, sizeof(rt_real) * (size_t)nu);
    }
    if (!s->warm) memcpy(s->u_warm, ur, sizeof(rt_real) * (size_t)(H * nu)); /* cold: the feedforward */
    const rt_real *P = NULL;
    rt_real Pt[(RT_MAX_STATE + RT_MAX_NU) * (RT_MAX_STATE + RT_MAX_NU)];
    if (c->P_T) { /* the tail's cost-to-go at the reference's point, scheduled like the LQI's tables */
        int i, j;
        rt_real w;
        rt_schedule_weights(c->grid, G, rs[0], &i, &j, &w);
        const int m = nx + nu;
        for (int a = 0; a < m * m; a++) Pt[a] = (1 - w) * c->P_T[(size_t)i * m * m + a] + w * c->P_T[(size_t)j * m * m + a];
        for (int a = 0; a < nx; a++) zt[a] = (1 - w) * c->X0[i * nx + a] + w * c->X0[j * nx + a];
        for (int o = 0; o < ny; o++) zt[ds->out_idx[o]] = rs[o];
        memcpy(zt + nx, u_ref, sizeof(rt_real) * (size_t)nu);
        P = Pt;
    }
    const rt_ddp_result res = rt_ddp_solve(delayed, ds, z, yr, ur, u_prev, P, P ? zt : NULL, s->u_warm, xs, work);
    if (res.status != RT_OK) return res.status;
    memcpy(u, s->u_warm, sizeof(rt_real) * (size_t)nu);
    /* the next warm start: the solution shifted by one sample, the last input repeated */
    memmove(s->u_warm, s->u_warm + nu, sizeof(rt_real) * (size_t)((H - 1) * nu));
    s->warm = 1;
    s->iterations = res.iterations;
    memmove(s->given + nu, s->given, sizeof(rt_real) * (size_t)(d * nu));
    memcpy(s->given, u, sizeof(rt_real) * (size_t)nu);
    s->started = 1;
    return RT_OK;
}

int rt_mpc_loop_run(const rt_mpc *c, const rt_model *base, const rt_model *delayed, const rt_ekf_noise *nz,
                    rt_mpc_loop *s, int steps, const rt_real *Y, const rt_real *REF, rt_real *U, rt_real *work) {
    const int ny = c->ddp->ny, nu = rt_model_nu(base);
    for (int k = 0; k < steps; k++) {
        const int st = rt_mpc_loop_step(c, base, delayed, nz, s, Y + k * ny, REF + k * ny, U + k * nu, work);
        if (st != RT_OK) return st;
    }
    return RT_OK;
}
