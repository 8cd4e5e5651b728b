/* The nnss one-step model and its Jacobians (rt_control.h; Python: pipeline/control/model.py). */
#include <math.h>
#include <stdint.h>
#include <string.h>

#include "rt_control.h"

static int max_width(const rt_mlp *m) {
    int w = 0;
    for (int l = 0; l <= m->n_layers; l++)
        if (m->width[l] > w) w = m->width[l];
    return w;
}

size_t rt_mlp_work_reals(const rt_mlp *m) {
    size_t nf = (size_t)m->width[0], w = (size_t)max_width(m), nout = (size_t)m->width[m->n_layers], acts = 0;
    for (int l = 1; l <= m->n_layers; l++) acts += (size_t)m->width[l];
    /* features, activations of every layer, two adjoint buffers (nout x width), the features' coefficients,
     * one layer's activation derivatives */
    return nf + acts + 2 * nout * w + nf + w;
}

#ifdef RT_FLOAT
static void sigmoid_n(rt_real *h, int n) {
    for (int i = 0; i < n; i++) h[i] = 1.0f / (1.0f + expf(-h[i]));
}
#else
/* h <- 1 / (1 + exp(-h)) for n values, with an exp the compiler vectorises (libm's exp is a call per
 * value, half the model's time): exp(x) = 2^k exp(r), k = round(x / ln 2), |r| <= ln 2 / 2, exp(r) by its
 * Taylor polynomial of degree 13 (truncation < 2e-16 relative), 2^k built in the exponent bits; x is
 * clamped to [-708, 708] (sigmoid's value there is 0 or 1 to double precision anyway). */
static void sigmoid_n(rt_real *h, int n) {
    const double shifter = 6755399441055744.0; /* 1.5 * 2^52: adding it rounds to an integer */
    const double log2e = 1.4426950408889634, ln2_hi = 0.6931471803691238, ln2_lo = 1.9082149292705877e-10;
    int64_t shifter_bits;
    memcpy(&shifter_bits, &shifter, sizeof shifter_bits);
    for (int i = 0; i < n; i++) {
        double x = -h[i];
        x = x < -708.0 ? -708.0 : (x > 708.0 ? 708.0 : x);
        const double t = x * log2e + shifter, kd = t - shifter;
        const double r = (x - kd * ln2_hi) - kd * ln2_lo;
        double p = 1.0 / 6227020800.0;                  /* 1/13! */
        p = p * r + 1.0 / 479001600.0;
        p = p * r + 1.0 / 39916800.0;
        p = p * r + 1.0 / 3628800.0;
        p = p * r + 1.0 / 362880.0;
        p = p * r + 1.0 / 40320.0;
        p = p * r + 1.0 / 5040.0;
        p = p * r + 1.0 / 720.0;
        p = p * r + 1.0 / 120.0;
        p = p * r + 1.0 / 24.0;
        p = p * r + 1.0 / 6.0;
        p = p * r + 0.5;
        p = p * r + 1.0;
        p = p * r + 1.0;
        int64_t tb;
        memcpy(&tb, &t, sizeof tb);
        const int64_t scale_bits = (tb - shifter_bits + 1023) << 52;
        double scale;
        memcpy(&scale, &scale_bits, sizeof scale);
        h[i] = 1.0 / (1.0 + p * scale);
    }
}
#endif

static void activate(int kind, rt_real *h, int n) {
    if (kind == RT_SIGMOID) {
        sigmoid_n(h, n);
    } else {
        for (int i = 0; i < n; i++) h[i] = RT_TANH(h[i]);
    }
}

static rt_real dact(int kind, rt_real h) { return kind == RT_SIGMOID ? h * ((rt_real)1 - h) : (rt_real)1 - h * h; }

/* the activation's second derivative in terms of its value */
static rt_real d2act(int kind, rt_real h) {
    return kind == RT_SIGMOID ? h * ((rt_real)1 - h) * ((rt_real)1 - 2 * h) : -2 * h * ((rt_real)1 - h * h);
}

/* The normalised features of (x, u), per feature d feature / d its one source column (net_idx[j] or nx + j)
 * in coef and, when curv is not NULL, the second derivative (the trigonometric features' own curvature). */
static void features(const rt_mlp *m, const rt_real *x, const rt_real *u, rt_real *feat, rt_real *coef,
                     rt_real *curv) {
    const int nu = m->nu, nf = m->width[0], nout = m->width[m->n_layers];
    int f = 0;
    for (int j = 0; j < nout; j++) {
        const rt_real v = x[m->net_idx[j]];
        if (m->trig[j]) {
            const rt_real s = RT_SIN(v), c = RT_COS(v);
            if (curv) curv[f] = -s, curv[f + 1] = -c;
            feat[f] = s, coef[f++] = c;
            feat[f] = c, coef[f++] = -s;
        } else {
            if (curv) curv[f] = 0;
            feat[f] = v, coef[f++] = 1;
        }
    }
    for (int j = 0; j < nu; j++) {
        if (curv) curv[f] = 0;
        feat[f] = u[j], coef[f++] = 1;
    }
    for (int i = 0; i < nf; i++) { /* normalised once: the layers' loops have no division */
        feat[i] = (feat[i] - m->mean_in[i]) / m->std_in[i];
        coef[i] /= m->std_in[i];
        if (curv) curv[i] /= m->std_in[i];
    }
}

/* column of [x, u] that feature f comes from */
static int feature_source(const rt_mlp *m, int f) {
    const int nout = m->width[m->n_layers];
    int fi = 0;
    for (int j = 0; j < nout; j++) {
        const int n = m->trig[j] ? 2 : 1;
        if (f < fi + n) return m->net_idx[j];
        fi += n;
    }
    return m->nx + (f - fi);
}

void rt_mlp_step(const rt_mlp *m, const rt_real *x, const rt_real *u, rt_real *xn, rt_real *A, rt_real *B,
                 rt_real *work) {
    const int nx = m->nx, nu = m->nu, L = m->n_layers, nf = m->width[0], nout = m->width[L];
    const int jac = A != NULL && B != NULL;
    const int w = max_width(m);
    rt_real *feat = work, *acts = feat + nf;
    int acts_n = 0;
    for (int l = 1; l <= L; l++) acts_n += m->width[l];
    rt_real *M0 = acts + acts_n, *M1 = M0 + (size_t)nout * w, *coef = M1 + (size_t)nout * w, *g = coef + nf;
    features(m, x, u, feat, coef, NULL);
    /* forward through the layers; every layer's output is kept for the Jacobian */
    const rt_real *p = m->params, *h = feat;
    const rt_real *layer_W[RT_MAX_LAYERS], *layer_h[RT_MAX_LAYERS];
    rt_real *hn = acts;
    for (int l = 0; l < L; l++) {
        const int n_in = m->width[l], n_out = m->width[l + 1], last = l == L - 1;
        const rt_real *W = p, *WT = p + (size_t)n_out * n_in, *b = WT + (size_t)n_out * n_in;
        /* input by input over all outputs, on W^T: contiguous, vectorised, independent sums */
        for (int o = 0; o < n_out; o++) hn[o] = b[o];
        for (int i = 0; i < n_in; i++) {
            const rt_real hi = h[i], *col = WT + (size_t)i * n_out;
            for (int o = 0; o < n_out; o++) hn[o] += col[o] * hi;
        }
        if (last)
            for (int o = 0; o < n_out; o++) hn[o] = hn[o] * m->std_out[o] + m->mean_out[o];
        if (!last) activate(m->activation, hn, n_out);
        layer_W[l] = W, layer_h[l] = hn;
        p = b + n_out;
        h = hn;
        hn += n_out;
    }
    /* the Jacobian by the chain rule from the output back (an adjoint M: nout x width, row stride w):
     * M = diag(std_out) W_last, then M <- (M diag(g_l)) W_l down to the features */
    rt_real *Mp = M0;
    if (jac) {
        const int n_in = m->width[L - 1];
        for (int o = 0; o < nout; o++)
            for (int i = 0; i < n_in; i++) M0[(size_t)o * w + i] = m->std_out[o] * layer_W[L - 1][(size_t)o * n_in + i];
        rt_real *Mn = M1;
        for (int l = L - 2; l >= 0; l--) {
            const int li = m->width[l], lo = m->width[l + 1];
            const rt_real *W = layer_W[l], *hl = layer_h[l];
            for (int i = 0; i < lo; i++) g[i] = dact(m->activation, hl[i]);
            for (int o = 0; o < nout; o++) {
                rt_real *dst = Mn + (size_t)o * w;
                const rt_real *src = Mp + (size_t)o * w;
                for (int c = 0; c < li; c++) dst[c] = 0;
                for (int i = 0; i < lo; i++) {
                    const rt_real t = src[i] * g[i], *row = W + (size_t)i * li;
                    for (int c = 0; c < li; c++) dst[c] += t * row[c];
                }
            }
            rt_real *t = Mp;
            Mp = Mn, Mn = t;
        }
    }
    /* h: the de-normalised net output; Mp (nout x nf, row stride w): its Jacobian wrt the features */
    if (jac) {
        memset(A, 0, sizeof(rt_real) * (size_t)nx * nx);
        memset(B, 0, sizeof(rt_real) * (size_t)nx * nu);
    }
    for (int j = 0; j < nout; j++) {
        const int i = m->net_idx[j];
        xn[i] = h[j] + (m->increments ? x[i] : 0);
        if (jac) { /* features -> [x, u]: each feature has one source column and its coefficient */
            const rt_real *Jrow = Mp + (size_t)j * w;
            int fi = 0;
            for (int k = 0; k < nout; k++) {
                const int c = m->net_idx[k];
                A[i * nx + c] += Jrow[fi] * coef[fi], fi++;
                if (m->trig[k]) A[i * nx + c] += Jrow[fi] * coef[fi], fi++;
            }
            for (int k = 0; k < nu; k++, fi++) B[i * nu + k] = Jrow[fi] * coef[fi];
            if (m->increments) A[i * nx + i] += 1;
        }
    }
    const rt_real half = m->ts * (rt_real)0.5;
    for (int k = 0; k < m->n_int; k++) {
        const int i = m->int_idx[k], iv = m->vel_idx[k];
        if (m->integration == RT_MEAN) {
            xn[i] = x[i] + half * (x[iv] + xn[iv]);
            if (jac) {
                for (int c = 0; c < nx; c++) A[i * nx + c] = half * A[iv * nx + c];
                for (int c = 0; c < nu; c++) B[i * nu + c] = half * B[iv * nu + c];
                A[i * nx + iv] += half;
            }
        } else {
            xn[i] = x[i] + m->ts * xn[iv];
            if (jac) {
                for (int c = 0; c < nx; c++) A[i * nx + c] = m->ts * A[iv * nx + c];
                for (int c = 0; c < nu; c++) B[i * nu + c] = m->ts * B[iv * nu + c];
            }
        }
        if (jac) A[i * nx + i] += 1;
    }
}

size_t rt_mlp_hessian_work_reals(const rt_mlp *m) {
    const size_t nf = (size_t)m->width[0], w = (size_t)max_width(m);
    size_t acts = 0, ja = 0;
    for (int l = 1; l <= m->n_layers; l++) acts += (size_t)m->width[l];
    for (int l = 1; l < m->n_layers - 1; l++) ja += (size_t)m->width[l + 1] * nf;
    /* features, coefficients, curvatures, activations, the pre-activation Jacobians of the layers after
     * the first, one layer's input Jacobian, two adjoints, the output weights, the feature Hessian */
    return 3 * nf + acts + ja + w * nf + 2 * w + (size_t)m->width[m->n_layers] + nf * nf;
}

void rt_mlp_hessian(const rt_mlp *m, const rt_real *x, const rt_real *u, const rt_real *lam, rt_real *H,
                    rt_real *work) {
    const int nx = m->nx, nu = m->nu, L = m->n_layers, nf = m->width[0], nout = m->width[L], n = nx + nu;
    const int w = max_width(m);
    rt_real *feat = work, *coef = feat + nf, *curv = coef + nf, *acts = curv + nf;
    int acts_n = 0, ja_n = 0;
    for (int l = 1; l <= L; l++) acts_n += m->width[l];
    for (int l = 1; l < L - 1; l++) ja_n += m->width[l + 1] * nf;
    rt_real *ja = acts + acts_n, *Jh = ja + ja_n, *adj = Jh + (size_t)w * nf, *adj2 = adj + w, *mu = adj2 + w;
    rt_real *Hn = mu + nout;
    features(m, x, u, feat, coef, curv);
    /* the weight of each net output in lam . f (the integration adds its share to the velocities) */
    for (int j = 0; j < nout; j++) mu[j] = lam[m->net_idx[j]];
    for (int k = 0; k < m->n_int; k++) /* an integrated state the net sees: the integral replaces its output */
        for (int j = 0; j < nout; j++)
            if (m->net_idx[j] == m->int_idx[k]) mu[j] = 0;
    for (int k = 0; k < m->n_int; k++)
        for (int j = 0; j < nout; j++)
            if (m->net_idx[j] == m->vel_idx[k])
                mu[j] += lam[m->int_idx[k]] * (m->integration == RT_MEAN ? m->ts * (rt_real)0.5 : m->ts);
    /* forward: the hidden layers' outputs and the pre-activation Jacobians wrt the normalised features
     * (the first layer's is W_0 itself; ja holds the later ones) */
    const rt_real *layer_W[RT_MAX_LAYERS], *layer_h[RT_MAX_LAYERS], *layer_J[RT_MAX_LAYERS];
    const rt_real *p = m->params, *h = feat;
    rt_real *hn = acts, *jn = ja;
    for (int l = 0; l < L; l++) {
        const int n_in = m->width[l], n_out = m->width[l + 1];
        const rt_real *W = p, *WT = p + (size_t)n_out * n_in, *b = WT + (size_t)n_out * n_in;
        layer_W[l] = W;
        if (l < L - 1) {
            for (int o = 0; o < n_out; o++) hn[o] = b[o];
            for (int i = 0; i < n_in; i++) {
                const rt_real hi = h[i], *col = WT + (size_t)i * n_out;
                for (int o = 0; o < n_out; o++) hn[o] += col[o] * hi;
            }
            activate(m->activation, hn, n_out);
            layer_h[l] = hn;
            if (l == 0) {
                layer_J[l] = W;
            } else { /* J_l = W_l diag(act'(h_(l-1))) J_(l-1) */
                const rt_real *Jp = layer_J[l - 1], *hp = layer_h[l - 1];
                for (int i = 0; i < n_in; i++) {
                    const rt_real g = dact(m->activation, hp[i]);
                    for (int c = 0; c < nf; c++) Jh[(size_t)i * nf + c] = g * Jp[(size_t)i * nf + c];
                }
                for (int o = 0; o < n_out; o++) {
                    rt_real *dst = jn + (size_t)o * nf;
                    for (int c = 0; c < nf; c++) dst[c] = 0;
                    for (int i = 0; i < n_in; i++) {
                        const rt_real wi = W[(size_t)o * n_in + i], *src = Jh + (size_t)i * nf;
                        for (int c = 0; c < nf; c++) dst[c] += wi * src[c];
                    }
                }
                layer_J[l] = jn;
                jn += (size_t)n_out * nf;
            }
            h = hn;
            hn += n_out;
        }
        p = b + n_out;
    }
    /* backward: the adjoint of mu . out through the layers; each hidden layer adds J^T diag(adj act'') J */
    const int nlast = m->width[L - 1];
    for (int i = 0; i < nlast; i++) adj[i] = 0;
    for (int j = 0; j < nout; j++) {
        const rt_real t = mu[j] * m->std_out[j], *row = layer_W[L - 1] + (size_t)j * nlast;
        for (int i = 0; i < nlast; i++) adj[i] += t * row[i];
    }
    for (int a = 0; a < nf * nf; a++) Hn[a] = 0;
    for (int l = L - 2; l >= 0; l--) {
        const int n_in = m->width[l], n_out = m->width[l + 1];
        const rt_real *hl = layer_h[l], *J = layer_J[l], *W = layer_W[l];
        for (int i = 0; i < n_out; i++) {
            const rt_real s2 = adj[i] * d2act(m->activation, hl[i]), *Ji = J + (size_t)i * nf;
            for (int a = 0; a < nf; a++) {
                const rt_real t = s2 * Ji[a];
                for (int c = 0; c < nf; c++) Hn[a * nf + c] += t * Ji[c];
            }
        }
        for (int c = 0; c < n_in; c++) adj2[c] = 0;
        for (int i = 0; i < n_out; i++) {
            const rt_real t = adj[i] * dact(m->activation, hl[i]), *row = W + (size_t)i * n_in;
            for (int c = 0; c < n_in; c++) adj2[c] += t * row[c];
        }
        for (int c = 0; c < n_in; c++) adj[c] = adj2[c];
    }
    /* to [x, u]: the features' Jacobian on both sides, their own curvature on the diagonal */
    for (int a = 0; a < n * n; a++) H[a] = 0;
    for (int a = 0; a < nf; a++) {
        const int ca = feature_source(m, a);
        for (int c = 0; c < nf; c++) H[ca * n + feature_source(m, c)] += coef[a] * Hn[a * nf + c] * coef[c];
        H[ca * n + ca] += adj[a] * curv[a];
    }
    for (int a = 0; a < n; a++)
        for (int c = a + 1; c < n; c++) {
            const rt_real v = (rt_real)0.5 * (H[a * n + c] + H[c * n + a]);
            H[a * n + c] = H[c * n + a] = v;
        }
}
