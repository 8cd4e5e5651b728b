/* The controller image's loader and the loaded controller's step (rt_image.h; the layout: docs/deploy.md,
 * written by pipeline/control/image.py). */
#include <string.h>

#include "rt_image.h"

unsigned long rt_crc32(const unsigned char *p, size_t n) {
    unsigned long c = 0xFFFFFFFFul;
    while (n--) {
        c ^= *p++;
        for (int k = 0; k < 8; k++) c = (c >> 1) ^ (0xEDB88320ul & (0ul - (c & 1ul)));
    }
    return (c ^ 0xFFFFFFFFul) & 0xFFFFFFFFul;
}

static unsigned long u32le(const unsigned char *p) {
    return (unsigned long)p[0] | ((unsigned long)p[1] << 8) | ((unsigned long)p[2] << 16) | ((unsigned long)p[3] << 24);
}

enum { T_I32 = 1, T_F32 = 2, T_F64 = 3 };

typedef struct {
    const unsigned char *name, *data;
    unsigned long count;
    unsigned char name_len, type, used;
} rec;

typedef struct {
    rt_image *img;
    rec r[RT_IMAGE_MAX_RECORDS];
    int n, err;
} parser;

static int fail(parser *p, int code, const char *field) {
    if (!p->err) {
        size_t k = strlen(field);
        if (k >= sizeof p->img->bad_field) k = sizeof p->img->bad_field - 1;
        memcpy(p->img->bad_field, field, k);
        p->img->bad_field[k] = 0;
        p->err = code;
    }
    return p->err;
}

static const rec *find(parser *p, const char *name, int type) {
    const size_t k = strlen(name);
    for (int i = 0; i < p->n; i++)
        if (p->r[i].name_len == k && memcmp(p->r[i].name, name, k) == 0) {
            if (p->r[i].type != type) {
                fail(p, RT_IMAGE_E_RECORD, name);
                return NULL;
            }
            p->r[i].used = 1;
            return &p->r[i];
        }
    fail(p, RT_IMAGE_E_MISSING, name);
    return NULL;
}

static int finite(double v) { return v == v && v - v == 0; }

/* the record `name` of `type`, holding `count` values that fit an arena of `capacity` with `used` taken;
 * NULL (the error set) otherwise */
static const rec *take(parser *p, const char *name, int type, size_t count, size_t used, size_t capacity) {
    if (p->err) return NULL;
    const rec *r = find(p, name, type);
    if (!r) return NULL;
    if (r->count != count) return fail(p, RT_IMAGE_E_COUNT, name), (const rec *)NULL;
    if (used + count > capacity) return fail(p, RT_IMAGE_E_CAPACITY, name), (const rec *)NULL;
    return r;
}

/* `count` reals of field `name`, copied into the image's arena; NULL after an error */
static const rt_real *reals(parser *p, const char *name, size_t count) {
    const rec *r = take(p, name, T_F32, count, p->img->n_reals, RT_IMAGE_MAX_REALS);
    if (!r) return NULL;
    rt_real *out = p->img->reals + p->img->n_reals;
    for (size_t i = 0; i < count; i++) {
        const unsigned int bits = (unsigned int)u32le(r->data + 4 * i);
        float f;
        memcpy(&f, &bits, sizeof f);
        out[i] = (rt_real)f;
        if (!finite(out[i])) return fail(p, RT_IMAGE_E_RANGE, name), (const rt_real *)NULL;
    }
    p->img->n_reals += count;
    return out;
}

/* `count` doubles of `name` (rt_poly's rt_wide tables), into the image's wide arena */
static const rt_wide *wides(parser *p, const char *name, size_t count) {
    const rec *r = take(p, name, T_F64, count, p->img->n_wides, RT_IMAGE_MAX_WIDE);
    if (!r) return NULL;
    rt_wide *out = p->img->wides + p->img->n_wides;
    for (size_t i = 0; i < count; i++) {
        const unsigned char *b = r->data + 8 * i;
        unsigned long long bits = 0;
        for (int k = 7; k >= 0; k--) bits = (bits << 8) | b[k];
        memcpy(&out[i], &bits, sizeof out[i]);
        if (!finite(out[i])) return fail(p, RT_IMAGE_E_RANGE, name), (const rt_wide *)NULL;
    }
    p->img->n_wides += count;
    return out;
}

static rt_real real(parser *p, const char *name) {
    const rt_real *v = reals(p, name, 1);
    return v ? *v : 0;
}

/* `count` ints of `name`, each in [lo, hi) */
static const int *ints(parser *p, const char *name, size_t count, long lo, long hi) {
    const rec *r = take(p, name, T_I32, count, p->img->n_ints, RT_IMAGE_MAX_INTS);
    if (!r) return NULL;
    int *out = p->img->ints + p->img->n_ints;
    for (size_t i = 0; i < count; i++) {
        const unsigned long bits = u32le(r->data + 4 * i);
        const long v = bits & 0x80000000ul ? -(long)(0xFFFFFFFFul - bits) - 1 : (long)bits;
        if (v < lo || v >= hi) return fail(p, RT_IMAGE_E_RANGE, name), (const int *)NULL;
        out[i] = (int)v;
    }
    p->img->n_ints += count;
    return out;
}

static int int1(parser *p, const char *name, long lo, long hi) {
    const int *v = ints(p, name, 1, lo, hi);
    return v ? *v : 0;
}

/* a schedule grid (rt_real or rt_wide) increases strictly: the schedule divides by its steps */
#define INCREASING(p, name, g, n)                                          \
    do {                                                                   \
        for (int i_ = 1; (g) && i_ < (n); i_++)                            \
            if (!((g)[i_] > (g)[i_ - 1])) {                                \
                fail((p), RT_IMAGE_E_RANGE, (name));                       \
                break;                                                     \
            }                                                              \
    } while (0)

static void load_mlp(parser *p, rt_mlp *m) {
    m->nx = int1(p, "mlp.nx", 1, RT_MAX_STATE + 1);
    m->nu = int1(p, "mlp.nu", 1, RT_MAX_NU + 1);
    m->n_layers = int1(p, "mlp.n_layers", 1, RT_MAX_LAYERS + 1);
    if (p->err) return;
    m->width = ints(p, "mlp.width", (size_t)m->n_layers + 1, 1, 4097);
    if (p->err) return;
    const int nout = m->width[m->n_layers];
    size_t np = 0;
    for (int l = 0; l < m->n_layers; l++) np += 2 * (size_t)m->width[l + 1] * m->width[l] + m->width[l + 1];
    m->params = reals(p, "mlp.params", np);
    m->mean_in = reals(p, "mlp.mean_in", (size_t)m->width[0]);
    m->std_in = reals(p, "mlp.std_in", (size_t)m->width[0]);
    m->mean_out = reals(p, "mlp.mean_out", (size_t)nout);
    m->std_out = reals(p, "mlp.std_out", (size_t)nout);
    m->net_idx = ints(p, "mlp.net_idx", (size_t)nout, 0, m->nx);
    m->trig = ints(p, "mlp.trig", (size_t)nout, 0, 2);
    m->n_int = int1(p, "mlp.n_int", 0, m->nx + 1);
    if (p->err) return;
    int features = m->nu;
    for (int j = 0; j < nout; j++) features += m->trig[j] ? 2 : 1;
    if (features != m->width[0]) {
        fail(p, RT_IMAGE_E_COUNT, "mlp.width");
        return;
    }
    const size_t ni = m->n_int > 0 ? (size_t)m->n_int : 1;
    m->int_idx = ints(p, "mlp.int_idx", ni, 0, m->nx);
    m->vel_idx = ints(p, "mlp.vel_idx", ni, 0, m->nx);
    m->increments = int1(p, "mlp.increments", 0, 2);
    m->integration = int1(p, "mlp.integration", 0, 2);
    m->activation = int1(p, "mlp.activation", 1, 3);
    m->ts = real(p, "mlp.ts");
}

static void load_gray(parser *p, rt_ce150 *g) {
    static const char *names[] = {"gray.a1", "gray.b1", "gray.a2", "gray.b2", "gray.I", "gray.B_psi", "gray.I_phi",
                                  "gray.B_phi", "gray.K_r", "gray.K_gy", "gray.tau_g", "gray.T_M", "gray.T_T",
                                  "gray.T_d", "gray.k_c", "gray.psi_low", "gray.psi_high", "gray.phi_low",
                                  "gray.phi_high", "gray.ts"};
    rt_real *dst[] = {&g->a1, &g->b1, &g->a2, &g->b2, &g->I, &g->B_psi, &g->I_phi, &g->B_phi, &g->K_r, &g->K_gy,
                      &g->tau_g, &g->T_M, &g->T_T, &g->T_d, &g->k_c, &g->psi_low, &g->psi_high, &g->phi_low,
                      &g->phi_high, &g->ts};
    for (size_t i = 0; i < sizeof names / sizeof names[0]; i++) *dst[i] = real(p, names[i]);
    g->substeps = int1(p, "gray.substeps", 1, 101);
}

static void load_ekf(parser *p, rt_image *img, int n, int ny) {
    img->noise.q_var = reals(p, "ekf.q_var", (size_t)n);
    img->noise.r_var = reals(p, "ekf.r_var", (size_t)ny);
    img->x_start = reals(p, "ekf.x_start", (size_t)n);
    img->p0_var = reals(p, "ekf.p0_var", (size_t)n);
    img->n_ekf = n;
}

static void load_poly(parser *p, rt_poly *c) {
    c->n_points = int1(p, "poly.n_points", 1, 257);
    c->n_loops = int1(p, "poly.n_loops", 1, RT_MAX_LOOPS + 1);
    c->n_coef = int1(p, "poly.n_coef", 1, RT_MAX_COEF + 1);
    c->nu = int1(p, "poly.nu", 1, RT_MAX_NU + 1);
    c->ny = int1(p, "poly.ny", 1, RT_MAX_NY + 1);
    c->sched = int1(p, "poly.sched", 0, c->ny);
    c->ff_n = int1(p, "poly.ff_n", 1, 17);
    c->ff_ref = int1(p, "poly.ff_ref", 0, 2);
    if (p->err) return;
    const size_t table = (size_t)c->n_loops * c->n_points * c->n_coef;
    c->grid = wides(p, "poly.grid", (size_t)c->n_points);
    INCREASING(p, "poly.grid", c->grid, c->n_points);
    c->p = wides(p, "poly.p", table);
    c->q = wides(p, "poly.q", table);
    c->ff = wides(p, "poly.ff", (size_t)c->nu * c->ff_n);
    c->u_low = wides(p, "poly.u_low", (size_t)c->nu);
    c->u_high = wides(p, "poly.u_high", (size_t)c->nu);
    c->loop_out = ints(p, "poly.loop_out", (size_t)c->n_loops, 0, c->ny);
    c->loop_in = ints(p, "poly.loop_in", (size_t)c->n_loops, 0, c->nu);
    c->rate_ff = wides(p, "poly.rate_ff", (size_t)c->n_loops);
    const rt_wide *ts = wides(p, "poly.ts", 1);
    if (ts) c->ts = ts[0];
    if (!p->err && !(c->ts > 0)) fail(p, RT_IMAGE_E_RANGE, "poly.ts");
}

static void load_lqi(parser *p, rt_image *img) {
    rt_lqi *c = &img->lqi;
    const int n = rt_model_base_nx(&img->base), nu = rt_model_nu(&img->base);
    c->n_points = int1(p, "lqi.n_points", 1, 257);
    c->delay = int1(p, "lqi.delay", 0, 9);
    c->nu = int1(p, "lqi.nu", nu, nu + 1);
    c->nx = int1(p, "lqi.nx", n + c->delay * nu, n + c->delay * nu + 1);
    c->ny = int1(p, "lqi.ny", 1, RT_MAX_NY + 1);
    c->sched = int1(p, "lqi.sched", 0, c->ny);
    if (!p->err && c->nx > RT_MAX_STATE) fail(p, RT_IMAGE_E_RANGE, "lqi.nx");
    if (p->err) return;
    c->grid = reals(p, "lqi.grid", (size_t)c->n_points);
    INCREASING(p, "lqi.grid", c->grid, c->n_points);
    c->K = reals(p, "lqi.K", (size_t)c->n_points * nu * (c->nx + c->ny));
    c->x0 = reals(p, "lqi.x0", (size_t)c->n_points * c->nx);
    c->u0 = reals(p, "lqi.u0", (size_t)c->n_points * nu);
    c->u_low = reals(p, "lqi.u_low", (size_t)nu);
    c->u_high = reals(p, "lqi.u_high", (size_t)nu);
    c->out_idx = ints(p, "lqi.out_idx", (size_t)c->ny, 0, n);
    c->ts = real(p, "lqi.ts");
    load_ekf(p, img, n, c->ny);
    img->ny = c->ny;
    img->nu = nu;
    img->work_reals = rt_ekf_work_reals(&img->base);
}

static void load_mpc(parser *p, rt_image *img) {
    rt_ddp_settings *s = &img->ddp;
    rt_mpc *c = &img->mpc;
    const int n = rt_model_base_nx(&img->base), nu = rt_model_nu(&img->base);
    img->delayed = img->base;
    img->delayed.delay = int1(p, "model.delay", 0, 9);
    const int nx = rt_model_nx(&img->delayed);
    if (!p->err && nx > RT_MAX_STATE) fail(p, RT_IMAGE_E_RANGE, "model.delay");
    s->horizon = int1(p, "ddp.horizon", 1, RT_MAX_H + 1);
    s->ny = int1(p, "ddp.ny", 1, RT_MAX_NY + 1);
    if (p->err) return;
    s->q = reals(p, "ddp.q", (size_t)s->ny);
    s->r = reals(p, "ddp.r", (size_t)nu);
    s->r_du = reals(p, "ddp.r_du", (size_t)nu);
    s->u_low = reals(p, "ddp.u_low", (size_t)nu);
    s->u_high = reals(p, "ddp.u_high", (size_t)nu);
    s->out_idx = ints(p, "ddp.out_idx", (size_t)s->ny, 0, n);
    s->max_iter = int1(p, "ddp.max_iter", 1, 1001);
    s->ls_steps = int1(p, "ddp.ls_steps", 1, 65);
    s->qp_max_iter = int1(p, "ddp.qp_max_iter", 1, 1001);
    s->second_order = int1(p, "ddp.second_order", 0, 2);
    s->tol = real(p, "ddp.tol");
    s->mu0 = real(p, "ddp.mu0");
    s->mu_min = real(p, "ddp.mu_min");
    s->mu_max = real(p, "ddp.mu_max");
    s->mu_factor = real(p, "ddp.mu_factor");
    s->ls_factor = real(p, "ddp.ls_factor");
    s->ls_accept = real(p, "ddp.ls_accept");
    c->ddp = s;
    c->n_points = int1(p, "mpc.n_points", 1, 257);
    c->ff_n = int1(p, "mpc.ff_n", 1, 17);
    if (p->err) return;
    c->grid = reals(p, "mpc.grid", (size_t)c->n_points);
    INCREASING(p, "mpc.grid", c->grid, c->n_points);
    c->ff = reals(p, "mpc.ff", (size_t)nu * c->ff_n);
    c->P_T = NULL;
    if (int1(p, "mpc.terminal", 0, 2))
        c->P_T = reals(p, "mpc.P_T", (size_t)c->n_points * (nx + nu) * (nx + nu));
    c->X0 = reals(p, "mpc.X0", (size_t)c->n_points * nx);
    c->ki = NULL;
    if (int1(p, "mpc.integral", 0, 2)) {
        if (!p->err && s->ny != nu) fail(p, RT_IMAGE_E_RANGE, "mpc.integral");
        c->ki = reals(p, "mpc.ki", (size_t)s->ny);
        c->ts = real(p, "mpc.ts");
    }
    load_ekf(p, img, n, s->ny);
    img->ny = s->ny;
    img->nu = nu;
    if (!p->err) img->work_reals = rt_mpc_loop_work_reals(&img->base, &img->delayed, s);
}

size_t rt_image_size(void) { return sizeof(rt_image); }

static int load(rt_image *img, const unsigned char *data, size_t n, const char *plant, unsigned long ts_us) {
    static parser p; /* the record index (~2 KiB) is no stack variable: one load at a time */
    memset(img, 0, sizeof *img - sizeof img->reals - sizeof img->ints - sizeof img->wides - sizeof img->work);
    img->n_reals = img->n_ints = img->n_wides = 0;
    memset(&p, 0, sizeof p);
    p.img = img;
    if (n < RT_IMAGE_HEADER + 4) return fail(&p, RT_IMAGE_E_LENGTH, "length");
    if (rt_crc32(data, n - 4) != u32le(data + n - 4)) return fail(&p, RT_IMAGE_E_CRC, "crc32");
    if (memcmp(data, "RTCI", 4) != 0) return fail(&p, RT_IMAGE_E_MAGIC, "magic");
    if ((data[4] | (data[5] << 8)) != RT_IMAGE_VERSION) return fail(&p, RT_IMAGE_E_VERSION, "version");
    img->controller = data[6];
    img->model = data[7];
    img->ts_us = u32le(data + 8);
    img->flags = u32le(data + 12);
    memcpy(img->plant, data + 16, 16);
    img->plant[16] = 0;
    memcpy(img->digest, data + 32, 32);
    if (strlen(plant) > 16 || strncmp(img->plant, plant, 16) != 0) return fail(&p, RT_IMAGE_E_PLANT, "plant");
    if (img->ts_us != ts_us) return fail(&p, RT_IMAGE_E_TS, "ts_us");
    if (img->controller < RT_CTRL_POLYNOMIAL || img->controller > RT_CTRL_MPC) return fail(&p, RT_IMAGE_E_KIND, "controller");
    if (img->model > RT_IMG_MODEL_CE150 || (img->controller != RT_CTRL_POLYNOMIAL) != (img->model != RT_IMG_MODEL_NONE))
        return fail(&p, RT_IMAGE_E_KIND, "model");
    const int count = data[64] | (data[65] << 8);
    if (count > RT_IMAGE_MAX_RECORDS) return fail(&p, RT_IMAGE_E_CAPACITY, "n_records");
    size_t at = RT_IMAGE_HEADER;
    const size_t end = n - 4;
    for (int i = 0; i < count; i++) {
        rec *r = &p.r[i];
        if (at + 1 > end) return fail(&p, RT_IMAGE_E_LENGTH, "records");
        r->name_len = data[at];
        r->name = data + at + 1;
        if (r->name_len == 0 || at + 1 + r->name_len + 5 > end) return fail(&p, RT_IMAGE_E_LENGTH, "records");
        r->type = data[at + 1 + r->name_len];
        r->count = u32le(data + at + 2 + r->name_len);
        r->data = data + at + 6 + r->name_len;
        if (r->type != T_I32 && r->type != T_F32 && r->type != T_F64) return fail(&p, RT_IMAGE_E_RECORD, "records");
        const size_t size = r->type == T_F64 ? 8 : 4;
        if (r->count > (end - (at + 6 + r->name_len)) / size) return fail(&p, RT_IMAGE_E_LENGTH, "records");
        for (int k = 0; k < i; k++)
            if (p.r[k].name_len == r->name_len && memcmp(p.r[k].name, r->name, r->name_len) == 0)
                return fail(&p, RT_IMAGE_E_RECORD, "records");
        at += 6 + r->name_len + size * (size_t)r->count;
        p.n = i + 1;
    }
    if (at != end) return fail(&p, RT_IMAGE_E_LENGTH, "records");
    if (img->model == RT_IMG_MODEL_MLP) {
        load_mlp(&p, &img->mlp);
        img->base.mlp = &img->mlp;
    } else if (img->model == RT_IMG_MODEL_CE150) {
        load_gray(&p, &img->gray);
        img->base.gray = &img->gray;
    }
    if (p.err) return p.err;
    if (img->controller == RT_CTRL_POLYNOMIAL) {
        load_poly(&p, &img->poly);
        img->ny = img->poly.ny;
        img->nu = img->poly.nu;
    } else if (img->controller == RT_CTRL_LQI) {
        load_lqi(&p, img);
    } else {
        load_mpc(&p, img);
    }
    if (p.err) return p.err;
    if (img->work_reals > RT_IMAGE_WORK_REALS) return fail(&p, RT_IMAGE_E_CAPACITY, "work");
    for (int i = 0; i < p.n; i++)
        if (!p.r[i].used) { /* a field this loader does not know: an image of another layout */
            char name[40];
            const size_t k = p.r[i].name_len < sizeof name - 1 ? p.r[i].name_len : sizeof name - 1;
            memcpy(name, p.r[i].name, k);
            name[k] = 0;
            return fail(&p, RT_IMAGE_E_RECORD, name);
        }
    rt_image_reset(img);
    return RT_IMAGE_OK;
}

int rt_image_load(rt_image *img, const unsigned char *data, size_t n, const char *plant, unsigned long ts_us) {
    const int st = load(img, data, n, plant, ts_us);
    if (st != RT_IMAGE_OK) img->controller = 0; /* nothing usable: rt_image_step refuses it */
    return st;
}

const char *rt_image_bad_field(const rt_image *img) { return img->bad_field; }

void rt_image_usage(const rt_image *img, size_t *reals, size_t *ints, size_t *work) {
    *reals = img->n_reals;
    *ints = img->n_ints;
    *work = img->work_reals;
}

void rt_image_dims(const rt_image *img, int *ny, int *nu) {
    *ny = img->ny;
    *nu = img->nu;
}

void rt_image_reset(rt_image *img) {
    if (img->controller == RT_CTRL_POLYNOMIAL)
        rt_poly_reset(&img->poly_state);
    else if (img->controller == RT_CTRL_LQI)
        rt_lqi_loop_reset(&img->lqi_loop, img->x_start, img->p0_var, img->n_ekf);
    else if (img->controller == RT_CTRL_MPC)
        rt_mpc_loop_reset(&img->mpc_loop, img->x_start, img->p0_var, img->n_ekf);
}

int rt_image_step(rt_image *img, const rt_real *y, const rt_real *ref, rt_real *u) {
    switch (img->controller) {
    case RT_CTRL_POLYNOMIAL:
        rt_poly_step(&img->poly, &img->poly_state, y, ref, u);
        return RT_OK;
    case RT_CTRL_LQI:
        return rt_lqi_loop_step(&img->lqi, &img->base, &img->noise, &img->lqi_loop, y, ref, u, img->work);
    case RT_CTRL_MPC:
        return rt_mpc_loop_step(&img->mpc, &img->base, &img->delayed, &img->noise, &img->mpc_loop, y, ref, u,
                                img->work);
    default:
        return RT_E_ARGS;
    }
}

int rt_image_run(rt_image *img, int steps, const rt_real *Y, const rt_real *REF, rt_real *U) {
    rt_image_reset(img);
    for (int k = 0; k < steps; k++) {
        const int st = rt_image_step(img, Y + k * img->ny, REF + k * img->ny, U + k * img->nu);
        if (st != RT_OK) return st;
    }
    return RT_OK;
}
