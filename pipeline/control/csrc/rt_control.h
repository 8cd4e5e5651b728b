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
 * stops after each step, central-difference Jacobians with steps eps * max(1, |z|)); states
 * (omega_m, psi, dpsi, omega_t, dphi, phi), inputs (u_m, u_t). */
#define RT_CE150_NX 6
#define RT_CE150_NU 2
typedef struct {
    rt_real a1, b1, a2, b2, I, B_psi, I_phi, B_phi, K_r, K_gy, tau_g, T_M, T_T, T_d, k_c;
    rt_real psi_low, psi_high, phi_low, phi_high;
    rt_real ts, eps;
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

#endif
