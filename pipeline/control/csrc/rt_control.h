/* rigtwin control kernels: the nnss network and the CE 150 gray box (one step, Jacobians; the network's
 * curvature) and the box-constrained DDP MPC.
 *
 * Portable C99, no allocation (the caller passes every buffer; rt_ddp_work_reals() sizes the one
 * workspace), libm only for sqrt/exp/tanh/sin/cos. rt_real is double, or float with -DRT_FLOAT
 * (a Cortex-M4F's single-precision FPU). The numbers and the algorithm are those of the Python
 * reference: pipeline/control/model.py (MLPControlModel, DelayedControlModel) and
 * pipeline/control/mpc.py (box_qp, BoxDDP), step for step; tests/test_control_cmpc.py checks
 * that the two agree.
 *
 * Layouts: matrices are row-major; a trajectory x is (H + 1) x nx, u is H x nu, y_ref H x ny
 * (row i - 1 is the reference of y(i)), u_ref H x nu, the terminal weight P_T (nx + nu)^2 on
 * [x(H); u(H - 1)] - z_T (NULL: none).
 */
#ifndef RT_CONTROL_H
#define RT_CONTROL_H

#include <math.h>
#include <stddef.h>

#ifdef RT_FLOAT
typedef float rt_real;
#define RT_SQRT sqrtf
#define RT_EXP expf
#define RT_TANH tanhf
#define RT_SIN sinf
#define RT_COS cosf
#else
typedef double rt_real;
#define RT_SQRT sqrt
#define RT_EXP exp
#define RT_TANH tanh
#define RT_SIN sin
#define RT_COS cos
#endif

#define RT_MAX_NU 8      /* inputs of one model at most (the box QP's index sets live on the stack) */
#define RT_MAX_LAYERS 16 /* linear layers of one model at most */

enum { RT_SIGMOID = 1, RT_TANH_ACT = 2 };
enum { RT_MEAN = 0, RT_EXPLICIT = 1 };

/* The nnss model (MLPControlModel): features [x[net_idx] (sin, cos where trig), u], normalised,
 * n_layers linear layers with the activation between them, de-normalised; the net states are the
 * outputs (plus x when increments); each int_idx state integrates its vel_idx velocity over ts. */
typedef struct {
    int nx, nu;              /* base model states and inputs */
    int n_layers;            /* linear layers */
    const int *width;        /* n_layers + 1: features, hidden ..., net outputs */
    const rt_real *params;   /* per layer: W (width[l+1] x width[l]), W^T, b (width[l+1]) */
    const rt_real *mean_in, *std_in, *mean_out, *std_out;
    const int *net_idx;      /* width[n_layers]: the state each net output predicts */
    const int *trig;         /* per net state: 1 = enters as (sin, cos) */
    int n_int;               /* integrated states */
    const int *int_idx, *vel_idx;
    int increments;          /* 1: the net predicts x(k+1) - x(k) */
    int integration;         /* RT_MEAN: x + ts (v + v') / 2; RT_EXPLICIT: x + ts v' */
    int activation;          /* RT_SIGMOID | RT_TANH_ACT */
    rt_real ts;
} rt_mlp;

/* The CE 150 nominal gray box (GrayBoxControlModel: CE150Params, RK4 in `substeps` steps per sample ts,
 * stops after each step, the Jacobians by RK4's sensitivities); states
 * (omega_m, psi, dpsi, omega_t, dphi, phi), inputs (u_m, u_t). */
#define RT_CE150_NX 6
#define RT_CE150_NU 2
typedef struct {
    rt_real a1, b1, a2, b2, I, B_psi, I_phi, B_phi, K_r, K_gy, tau_g, T_M, T_T, T_d, k_c;
    rt_real psi_low, psi_high, phi_low, phi_high;
    rt_real ts;
    int substeps;
} rt_ce150;

/* The network (mlp) or else the gray box (gray) behind `delay` samples of input delay
 * (DelayedControlModel): state [x; u(k-1); ...; u(k-delay)], nx + delay * nu. */
typedef struct {
    const rt_mlp *mlp;
    const rt_ce150 *gray;
    int delay;
} rt_model;

typedef struct {
    int horizon;
    const rt_real *q, *r, *r_du, *u_low, *u_high; /* ny, nu, nu, nu, nu */
    const int *out_idx;                          /* ny: the state of each output */
    int ny;
    int max_iter, ls_steps, qp_max_iter;
    int second_order;        /* 1: Newton passes (the dynamics' curvature), Gauss-Newton where one fails */
    rt_real tol, mu0, mu_min, mu_max, mu_factor, ls_factor, ls_accept;
} rt_ddp_settings;

typedef struct {
    rt_real cost;
    int iterations;
    int converged;
    int status;              /* RT_OK or an RT_E* code */
} rt_ddp_result;

enum { RT_OK = 0, RT_E_NONFINITE_START = 1, RT_E_ARGS = 2 };

int rt_model_nx(const rt_model *m);       /* the (delay-extended) state's size */
int rt_model_base_nx(const rt_model *m);
int rt_model_nu(const rt_model *m);
int rt_model_has_hessian(const rt_model *m);
size_t rt_model_work_reals(const rt_model *m);
size_t rt_mlp_work_reals(const rt_mlp *m);
size_t rt_ce150_work_reals(void);
void rt_ce150_step(const rt_ce150 *p, const rt_real *x, const rt_real *u, rt_real *xn, rt_real *A, rt_real *B,
                   rt_real *work);
/* x(k+1) = f(x, u) into xn; A (nx x nx) and B (nx x nu) when both are non-NULL. */
void rt_mlp_step(const rt_mlp *m, const rt_real *x, const rt_real *u, rt_real *xn, rt_real *A, rt_real *B,
                 rt_real *work);
void rt_model_step(const rt_model *m, const rt_real *z, const rt_real *u, rt_real *zn, rt_real *A, rt_real *B,
                   rt_real *work);
/* d^2 (lam . f(x, u)) / d[x, u]^2 into H ((nx + nu) x (nx + nu); for rt_model the extended state's) */
size_t rt_mlp_hessian_work_reals(const rt_mlp *m);
void rt_mlp_hessian(const rt_mlp *m, const rt_real *x, const rt_real *u, const rt_real *lam, rt_real *H,
                    rt_real *work);
void rt_model_hessian(const rt_model *m, const rt_real *z, const rt_real *u, const rt_real *lam, rt_real *H,
                      rt_real *work);

size_t rt_ddp_work_reals(const rt_model *m, const rt_ddp_settings *s);
/* One open-loop solve from x0 starting at u (H x nu, clipped to the box; overwritten by the solution);
 * x (H + 1) x nx receives the predicted states. */
rt_ddp_result rt_ddp_solve(const rt_model *m, const rt_ddp_settings *s, const rt_real *x0, const rt_real *y_ref,
                           const rt_real *u_ref, const rt_real *u_prev, const rt_real *P_T, const rt_real *z_T,
                           rt_real *u, rt_real *x, rt_real *work);

/* ---- the EKF and the LQI (the host's or the device's controller) ---- */
#define RT_MAX_NY 8       /* outputs at most */
#define RT_MAX_STATE 16   /* (extended) states at most of the EKF and the LQI (static buffers) */

typedef struct {
    const rt_real *q_var, *r_var;                /* process noise variance per state, measurement per output */
} rt_ekf_noise;

/* The scheduled LQI law (LQIController): per operating point K (nu x (nx + ny)), x0 (nx), u0 (nu), on the
 * extended state (the inputs in flight included); scheduled on the reference of output `sched`. */
typedef struct {
    int n_points, nx, nu, ny, sched, delay;
    const rt_real *grid, *K, *x0, *u0, *u_low, *u_high;
    const int *out_idx;
    rt_real ts;
} rt_lqi;

/* The loop's state: the EKF's estimate of the base model (x, P), the error integrals, the inputs given
 * (newest first: the first `delay` are in flight, the last acted over the last sample). */
typedef struct {
    rt_real x[RT_MAX_STATE], P[RT_MAX_STATE * RT_MAX_STATE], z[RT_MAX_NY], given[(RT_MAX_STATE + 1) * RT_MAX_NU];
    int started;
} rt_lqi_loop;

/* (i, j, w): a table scheduled on grid (g points) is (1 - w) T[i] + w T[j] at s, clamped at the ends */
void rt_schedule_weights(const rt_real *grid, int g, rt_real s, int *i, int *j, rt_real *w);
/* the polynomial c (n coefficients, highest power first) at s */
rt_real rt_polyval(const rt_real *c, int n, rt_real s);
size_t rt_ekf_work_reals(const rt_model *base);
void rt_ekf_predict(const rt_model *base, rt_real *x, rt_real *P, const rt_real *u, const rt_real *q_var,
                    rt_real *work);
int rt_ekf_update(int n, int ny, const int *out_idx, const rt_real *r_var, rt_real *x, rt_real *P, const rt_real *y);
void rt_lqi_law(const rt_lqi *c, rt_real *z, const rt_real *x_hat, const rt_real *ref, rt_real *u);
/* start: the EKF at x_start with P = diag(p0_var), no input given yet (the safe input 0 in flight) */
void rt_lqi_loop_reset(rt_lqi_loop *s, const rt_real *x_start, const rt_real *p0_var, int n);
/* One sample: predict with the input that acted (not at the first), update with y, the law on
 * [x; inputs in flight]; u (nu) the input for this sample (acting `delay` samples later). */
int rt_lqi_loop_step(const rt_lqi *c, const rt_model *base, const rt_ekf_noise *nz, rt_lqi_loop *s, const rt_real *y,
                     const rt_real *ref, rt_real *u, rt_real *work);
/* `steps` samples of rt_lqi_loop_step over the rows of Y and REF (steps x ny) into U (steps x nu): test
 * vectors and timing without a call per sample */
int rt_lqi_loop_run(const rt_lqi *c, const rt_model *base, const rt_ekf_noise *nz, rt_lqi_loop *s, int steps,
                    const rt_real *Y, const rt_real *REF, rt_real *U, rt_real *work);

/* The scheduled polynomial controllers (eq. 13): per loop and operating point the controller's
 * denominator p and numerator q (n_coef each, zero-padded), scheduled on the measured output `sched`;
 * per input a feedforward polynomial in it (ff_n coefficients, highest power first).
 * Tables, state and arithmetic are rt_wide = double in every build, float32 ones too: a numerator's
 * coefficients (to ~2e3) cancel to a sum of ~0.06, so rounding them to float32 alone moves the
 * controller's output by ~3e-3 of its range; on a Cortex-M4F (single-precision FPU) this is software
 * double, ~100 operations per sample (a few thousand cycles against the 50 ms period). */
typedef double rt_wide;
#define RT_MAX_LOOPS 8
#define RT_MAX_COEF 16
typedef struct {
    int n_points, n_loops, n_coef, nu, ny, sched, ff_n;
    int ff_ref;              /* 1: the feedforward at ref[sched] (else at the measured y[sched]), clamped to the grid */
    const rt_wide *grid, *p, *q, *ff, *u_low, *u_high; /* p, q: (n_loops, n_points, n_coef); ff: (nu, ff_n) */
    const int *loop_out, *loop_in;
    const rt_wide *rate_ff;  /* (n_loops): + rate_ff (ref(k) - ref(k-1)) / ts on the loop's input's feedforward */
    rt_wide ts;              /* the sample time [s] */
} rt_poly;
typedef struct {
    rt_wide e[RT_MAX_LOOPS * RT_MAX_COEF], ufb[RT_MAX_LOOPS * RT_MAX_COEF]; /* errors, applied feedback: newest first */
    rt_wide r_prev[RT_MAX_LOOPS];  /* each loop's reference at the last step */
    int started;                   /* 0 before the first step: no reference rate yet */
} rt_poly_state;
void rt_poly_reset(rt_poly_state *s);
void rt_poly_step(const rt_poly *c, rt_poly_state *s, const rt_real *y, const rt_real *ref, rt_real *u);

/* The MPC loop (make_controller's "mpc"): the EKF on the base model, the box-DDP on the delayed one, the
 * feedforward (ff: (nu, ff_n), highest power first) at the reference's elevation as u_ref, the terminal
 * cost P_T ((n_points, nx + nu, nx + nu); NULL: none) and state X0 ((n_points, nx)) scheduled on it,
 * warm start by shifting. ki (ny; NULL: none): offset-free tracking, the MPC follows ref + ki * s with
 * s += ts (ref - y) while the output's paired input (the same index) was inside its bounds
 * (mpc_integral_gains of pipeline/control/closed_loop.py). */
#define RT_MAX_H 64
typedef struct {
    const rt_ddp_settings *ddp;
    int n_points, ff_n;
    const rt_real *grid, *ff, *P_T, *X0, *ki;
    rt_real ts;
} rt_mpc;
typedef struct {
    rt_real x[RT_MAX_STATE], P[RT_MAX_STATE * RT_MAX_STATE], given[(RT_MAX_STATE + 1) * RT_MAX_NU];
    rt_real u_warm[RT_MAX_H * RT_MAX_NU], integral[RT_MAX_NY];
    int started, warm, iterations;
} rt_mpc_loop;
size_t rt_mpc_loop_work_reals(const rt_model *base, const rt_model *delayed, const rt_ddp_settings *s);
void rt_mpc_loop_reset(rt_mpc_loop *s, const rt_real *x_start, const rt_real *p0_var, int n);
int rt_mpc_loop_step(const rt_mpc *c, const rt_model *base, const rt_model *delayed, const rt_ekf_noise *nz,
                     rt_mpc_loop *s, const rt_real *y, const rt_real *ref, rt_real *u, rt_real *work);
int rt_mpc_loop_run(const rt_mpc *c, const rt_model *base, const rt_model *delayed, const rt_ekf_noise *nz,
                    rt_mpc_loop *s, int steps, const rt_real *Y, const rt_real *REF, rt_real *U, rt_real *work);

#endif
