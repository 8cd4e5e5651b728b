/* Fused training step of a population of small MLPs (pipeline/training/native.py builds this).
 *
 * Contract: pop_train_step() does exactly what Population.train_step does in PyTorch (the
 * module docstring of pipeline/training/population.py): for every network n of the population,
 * forward through its layers on the minibatch, the MSE over the batch and outputs (targets
 * masked by `mask`), the gradient by hand-written backpropagation, and one Adam step
 * (torch.optim.Adam's update, no weight decay) on its parameters in the flat buffers -- but one
 * network at a time with every intermediate kept in the core's cache, instead of one operation at
 * a time over all networks' activations. Networks are independent, so the result of a network
 * does not depend on the others, on the padding of the population, or on the number of threads.
 *
 * Layout (identical to Population._allocate): the flat parameter buffer holds, in order, the
 * blocks W0 (N, P0, n_in1) (layer 0, its bias the last column, read against a row of ones),
 * then for l = 1..depth: W_l (N, S_{l+1}, S_l) and b_l (N, S_{l+1}) with S = [n_in, P..., n_out]
 * the padded widths. Network n's true widths are widths[n * depth + l]; only the true entries are
 * read or written (padding stays exactly zero). Activations are feature-major (units x samples),
 * samples padded to a multiple of the sample block BT (two vectors) with zero weight in the loss.
 *
 * Targets. Written with GCC vector extensions whose width follows the target's registers, decided
 * in one place (the block below; nothing else assumes a width): 16 floats with AVX-512F
 * (x86-64-v4), 8 with AVX/AVX2 (x86-64-v3), 4 otherwise (SSE2 on any x86-64 incl. v2, NEON on
 * aarch64; on other targets GCC lowers the 4-float vectors as it can). The weight-gradient
 * register block is 4 x 4 where the target has 32 vector registers (AVX-512, aarch64) and 4 x 2
 * where it has 16 (AVX2, SSE), so its accumulators never spill. pop_kernel_info() names what a
 * build targets. float32 only.
 */
#include <math.h>
#include <stddef.h>
#include <string.h>

#if defined(__AVX512F__)
#define VL 16          /* floats per vector */
#define ISA "AVX-512F"
#elif defined(__AVX__)
#define VL 8
#if defined(__AVX2__)
#define ISA "AVX2"
#else
#define ISA "AVX"
#endif
#elif defined(__ARM_NEON) || defined(__ARM_NEON__)
#define VL 4
#define ISA "NEON"
#elif defined(__SSE2__)
#define VL 4
#define ISA "SSE2"
#else
#define VL 4
#define ISA "generic"
#endif
#if defined(WGC)
/* set on the command line (experiments) */
#elif defined(__AVX512F__) || defined(__aarch64__)
#define WGC 4          /* columns of the weight-gradient register block (4 rows): 32 vector registers */
#else
#define WGC 2          /* 16 vector registers: a 4 x 4 block would spill its accumulators */
#endif
#define BT (2 * VL)    /* samples per block (two vectors) */
#define MAXDEPTH 8
#define INLINE static inline __attribute__((always_inline))
#define STR_(x) #x
#define STR(x) STR_(x)

typedef float vf __attribute__((vector_size(4 * VL)));
typedef float vfu __attribute__((vector_size(4 * VL), aligned(4)));
typedef int vi __attribute__((vector_size(4 * VL)));

/* what this build targets: "<ISA>, <VL> floats per vector, gradient block 4x<WGC>" */
const char *pop_kernel_info(void) { return ISA ", " STR(VL) " floats per vector, gradient block 4x" STR(WGC); }

/* floats per vector of this build (the sample block is twice that) */
int pop_kernel_vector_floats(void) { return VL; }

enum { ACT_NONE = 0, ACT_SIGMOID = 1, ACT_TANH = 2 };

INLINE vf ld(const float *p) { return *(const vfu *)p; }
INLINE void st(float *p, vf v) { *(vfu *)p = v; }
INLINE vf splat(float s) { return (vf){0} + s; }
INLINE vf vsel(vi m, vf a, vf b) { return (vf)(((vi)a & m) | ((vi)b & ~m)); }

INLINE float hsum(vf v)
{
#if VL == 16
    vf t = v + __builtin_shuffle(v, (vi){8, 9, 10, 11, 12, 13, 14, 15, 0, 1, 2, 3, 4, 5, 6, 7});
    t = t + __builtin_shuffle(t, (vi){4, 5, 6, 7, 0, 1, 2, 3, 12, 13, 14, 15, 8, 9, 10, 11});
    t = t + __builtin_shuffle(t, (vi){2, 3, 0, 1, 6, 7, 4, 5, 10, 11, 8, 9, 14, 15, 12, 13});
    t = t + __builtin_shuffle(t, (vi){1, 0, 3, 2, 5, 4, 7, 6, 9, 8, 11, 10, 13, 12, 15, 14});
#elif VL == 8
    vf t = v + __builtin_shuffle(v, (vi){4, 5, 6, 7, 0, 1, 2, 3});
    t = t + __builtin_shuffle(t, (vi){2, 3, 0, 1, 6, 7, 4, 5});
    t = t + __builtin_shuffle(t, (vi){1, 0, 3, 2, 5, 4, 7, 6});
#else
    vf t = v + __builtin_shuffle(v, (vi){2, 3, 0, 1});
    t = t + __builtin_shuffle(t, (vi){1, 0, 3, 2});
#endif
    return t[0];
}

/* exp(x), Cephes expf: round-to-nearest range reduction, degree-5 polynomial (~1 ulp on [-87, 88]). */
INLINE vf vexp(vf x)
{
    x = vsel(x < -87.0f, splat(-87.0f), x);
    x = vsel(x > 88.0f, splat(88.0f), x);
    vf t = x * 1.44269504088896341f + 12582912.0f; /* 1.5 * 2^23: t's low bits hold round(x / ln 2) */
    vf n = t - 12582912.0f;
    vf r = x - n * 0.693359375f;
    r = r - n * -2.12194440e-4f;
    vf p = splat(1.9875691500e-4f);
    p = p * r + 1.3981999507e-3f;
    p = p * r + 8.3334519073e-3f;
    p = p * r + 4.1665795894e-2f;
    p = p * r + 1.6666665459e-1f;
    p = p * r + 5.0000001201e-1f;
    vf y = p * (r * r) + r + 1.0f;
    vi e = ((vi)t - 0x4B400000 + 127) << 23;
    return y * (vf)e;
}

INLINE vf activate(vf z, int act)
{
    if (act == ACT_SIGMOID) return 1.0f / (1.0f + vexp(-z));
    if (act == ACT_TANH) return 2.0f / (1.0f + vexp(-2.0f * z)) - 1.0f;
    return z;
}

/* the activation's derivative from its output a */
INLINE vf derivative(vf a, int act)
{
    if (act == ACT_SIGMOID) return a * (1.0f - a);
    return 1.0f - a * a;
}

/* out[o][b] = f(bias[o] + sum_{i<I} W[o*ldw + i] * in[i][b]) for R rows o0.., samples b0..b0+BT */
INLINE void fwd_block(int R, const float *W, int ldw, const float *bias, const float *in, int I, float *out,
                      int Bp, int b0, int act)
{
    vf acc[4][2];
    for (int r = 0; r < R; r++) acc[r][0] = acc[r][1] = splat(bias ? bias[r] : 0.0f);
    for (int i = 0; i < I; i++) {
        vf x0 = ld(in + (size_t)i * Bp + b0), x1 = ld(in + (size_t)i * Bp + b0 + VL);
        for (int r = 0; r < R; r++) {
            float w = W[(size_t)r * ldw + i];
            acc[r][0] += w * x0;
            acc[r][1] += w * x1;
        }
    }
    for (int r = 0; r < R; r++) {
        st(out + (size_t)r * Bp + b0, activate(acc[r][0], act));
        st(out + (size_t)r * Bp + b0 + VL, activate(acc[r][1], act));
    }
}

static void forward_layer(const float *W, int ldw, const float *bias, const float *in, int I, float *out, int O,
                          int Bp, int act)
{
    int o = 0;
    for (; o + 4 <= O; o += 4)
        for (int b = 0; b < Bp; b += BT)
            fwd_block(4, W + (size_t)o * ldw, ldw, bias ? bias + o : NULL, in, I, out + (size_t)o * Bp, Bp, b, act);
    for (; o < O; o++)
        for (int b = 0; b < Bp; b += BT)
            fwd_block(1, W + (size_t)o * ldw, ldw, bias ? bias + o : NULL, in, I, out + (size_t)o * Bp, Bp, b, act);
}

/* dW[r][c] = sum_b d[r][b] * a[c][b] for an R x C block */
INLINE void wgrad_block(int R, int C, const float *d, const float *a, int Bp, float *dW, int ldw)
{
    vf acc[4][4];
    for (int r = 0; r < R; r++)
        for (int c = 0; c < C; c++) acc[r][c] = splat(0.0f);
    for (int b = 0; b < Bp; b += VL) {
        vf dv[4], av[4];
        for (int r = 0; r < R; r++) dv[r] = ld(d + (size_t)r * Bp + b);
        for (int c = 0; c < C; c++) av[c] = ld(a + (size_t)c * Bp + b);
        for (int r = 0; r < R; r++)
            for (int c = 0; c < C; c++) acc[r][c] += dv[r] * av[c];
    }
    for (int r = 0; r < R; r++)
        for (int c = 0; c < C; c++) dW[(size_t)r * ldw + c] = hsum(acc[r][c]);
}

/* dW[o*ldw + i] = sum_b d[o][b] * a[i][b] (o < O, i < I); db[o] = sum_b d[o][b] when db */
static void weight_grad(const float *d, int O, const float *a, int I, int Bp, float *dW, int ldw, float *db)
{
    int o = 0;
    for (; o + 4 <= O; o += 4) {
        int i = 0;
        for (; i + WGC <= I; i += WGC)
            wgrad_block(4, WGC, d + (size_t)o * Bp, a + (size_t)i * Bp, Bp, dW + (size_t)o * ldw + i, ldw);
        for (; i < I; i++) wgrad_block(4, 1, d + (size_t)o * Bp, a + (size_t)i * Bp, Bp, dW + (size_t)o * ldw + i, ldw);
    }
    for (; o < O; o++) {
        int i = 0;
        for (; i + 4 <= I; i += 4) wgrad_block(1, 4, d + (size_t)o * Bp, a + (size_t)i * Bp, Bp, dW + (size_t)o * ldw + i, ldw);
        for (; i < I; i++) wgrad_block(1, 1, d + (size_t)o * Bp, a + (size_t)i * Bp, Bp, dW + (size_t)o * ldw + i, ldw);
    }
    if (db)
        for (o = 0; o < O; o++) {
            vf s = splat(0.0f);
            for (int b = 0; b < Bp; b += VL) s += ld(d + (size_t)o * Bp + b);
            db[o] = hsum(s);
        }
}

/* a[c][b] <- (sum_{o<O} W[o*ldw + c] * d[o][b]) * f'(a[c][b]) for C columns c, samples b0..b0+BT */
INLINE void igrad_block(int C, const float *W, int ldw, const float *d, int O, float *a, int Bp, int b0, int act)
{
    vf acc[4][2];
    for (int c = 0; c < C; c++) acc[c][0] = acc[c][1] = splat(0.0f);
    for (int o = 0; o < O; o++) {
        vf d0 = ld(d + (size_t)o * Bp + b0), d1 = ld(d + (size_t)o * Bp + b0 + VL);
        for (int c = 0; c < C; c++) {
            float w = W[(size_t)o * ldw + c];
            acc[c][0] += w * d0;
            acc[c][1] += w * d1;
        }
    }
    for (int c = 0; c < C; c++) {
        float *p = a + (size_t)c * Bp + b0;
        st(p, acc[c][0] * derivative(ld(p), act));
        st(p + VL, acc[c][1] * derivative(ld(p + VL), act));
    }
}

/* the gradient with respect to the layer's input pre-activation, in place of its activation a (I x Bp) */
static void input_grad(const float *W, int ldw, const float *d, int O, float *a, int I, int Bp, int act)
{
    int i = 0;
    for (; i + 4 <= I; i += 4)
        for (int b = 0; b < Bp; b += BT) igrad_block(4, W + i, ldw, d, O, a + (size_t)i * Bp, Bp, b, act);
    for (; i < I; i++)
        for (int b = 0; b < Bp; b += BT) igrad_block(1, W + i, ldw, d, O, a + (size_t)i * Bp, Bp, b, act);
}

/* torch.optim.Adam's update on rows x cols entries of a block with row stride ld */
static void adam_block(float *p, float *m, float *v, const float *g, int rows, int cols, int ld, float lr, float beta1,
                       float beta2, float eps, float bc1, float sqrt_bc2)
{
    for (int r = 0; r < rows; r++) {
        size_t base = (size_t)r * ld;
        for (int c = 0; c < cols; c++) {
            size_t k = base + c;
            float gk = g[k];
            float mk = m[k] + (1.0f - beta1) * (gk - m[k]);
            float vk = v[k] * beta2 + (1.0f - beta2) * gk * gk;
            m[k] = mk;
            v[k] = vk;
            p[k] -= (mk / (sqrtf(vk) / sqrt_bc2 + eps) * lr) * (1.0f / bc1);
        }
    }
}

typedef struct {
    int n_models, depth, n_in1, n_out, act, Bp, B;
    int size[MAXDEPTH + 2];       /* padded widths [n_in1 (layer 0 input incl. ones), P0.., n_out] */
    size_t off_w[MAXDEPTH + 1];   /* offsets of W_l and b_l in the flat buffer (floats) */
    size_t off_b[MAXDEPTH + 1];
    size_t per_w[MAXDEPTH + 1];   /* one network's block size */
    size_t per_b[MAXDEPTH + 1];
    size_t act_off[MAXDEPTH + 1]; /* activation buffers in a thread's workspace */
    size_t grad_off, work_floats;
} Plan;

static int make_plan(Plan *P, int n_models, int depth, const int *pad, int n_in1, int n_out, int act, int B)
{
    if (depth < 1 || depth > MAXDEPTH || n_models < 1 || n_in1 < 2 || n_out < 1 || B < 1) return -1;
    P->n_models = n_models, P->depth = depth, P->n_in1 = n_in1, P->n_out = n_out, P->act = act, P->B = B;
    P->Bp = (B + BT - 1) / BT * BT;
    P->size[0] = n_in1;
    for (int l = 0; l < depth; l++) P->size[l + 1] = pad[l];
    P->size[depth + 1] = n_out;
    size_t off = 0;
    /* layer 0: (N, P0, n_in1); layer l >= 1: W (N, S_{l+1}, S_l) with S_1 = P0 ..., b (N, S_{l+1}) */
    P->per_w[0] = (size_t)pad[0] * n_in1, P->per_b[0] = 0;
    P->off_w[0] = 0, P->off_b[0] = 0;
    off = P->per_w[0] * n_models;
    for (int l = 1; l <= depth; l++) {
        P->per_w[l] = (size_t)P->size[l + 1] * P->size[l];
        P->per_b[l] = (size_t)P->size[l + 1];
        P->off_w[l] = off;
        off += P->per_w[l] * n_models;
        P->off_b[l] = off;
        off += P->per_b[l] * n_models;
    }
    size_t w = 0;
    for (int l = 0; l <= depth; l++) {
        P->act_off[l] = w; /* act l: the output of layer l (l = depth: the network's output / error) */
        w += (size_t)P->size[l + 1] * P->Bp;
    }
    P->grad_off = w;
    for (int l = 0; l <= depth; l++) w += P->per_w[l] + P->per_b[l];
    P->work_floats = (w + 15) / 16 * 16; /* whole 64-byte cache lines per thread (not the vector width) */
    return 0;
}

/* floats of workspace pop_train_step needs: shared batch copies + one block per thread */
size_t pop_workspace_floats(int depth, const int *pad, int n_in1, int n_out, int B, int n_threads)
{
    Plan P;
    if (make_plan(&P, 1, depth, pad, n_in1, n_out, ACT_SIGMOID, B)) return 0;
    size_t shared = (size_t)(n_in1 + 2 * n_out) * P.Bp;
    return shared + P.work_floats * (size_t)(n_threads < 1 ? 1 : n_threads) + 16;
}

typedef struct {
    float beta1, beta2, eps, bc1, sqrt_bc2;
} AdamArgs;

static void network_step(const Plan *P, int n, const int *width, float *flat, float *m, float *v, float lr,
                         const AdamArgs *A, const float *xb, const float *yb, const float *mb, float *work,
                         float *loss)
{
    const int depth = P->depth, Bp = P->Bp, n_out = P->n_out;
    int tw[MAXDEPTH + 2]; /* true widths [n_in1, widths..., n_out] */
    tw[0] = P->n_in1;
    for (int l = 0; l < depth; l++) tw[l + 1] = width[l];
    tw[depth + 1] = n_out;
    float *acts[MAXDEPTH + 1];
    for (int l = 0; l <= depth; l++) acts[l] = work + P->act_off[l];
    const float *Wl[MAXDEPTH + 1], *bl[MAXDEPTH + 1];
    for (int l = 0; l <= depth; l++) {
        Wl[l] = flat + P->off_w[l] + (size_t)n * P->per_w[l];
        bl[l] = l ? flat + P->off_b[l] + (size_t)n * P->per_b[l] : NULL;
    }
    /* forward: layer l reads tw[l] inputs (row stride P->size[l]) and writes tw[l+1] outputs */
    for (int l = 0; l <= depth; l++)
        forward_layer(Wl[l], P->size[l], bl[l], l ? acts[l - 1] : xb, tw[l], acts[l], tw[l + 1], Bp,
                      l < depth ? P->act : ACT_NONE);
    /* error, loss, dLoss/dOut = 2 err / (B n_out) */
    float *d = acts[depth];
    const float scale = 2.0f / ((float)P->B * (float)n_out);
    vf s = splat(0.0f);
    for (int o = 0; o < n_out; o++)
        for (int b = 0; b < Bp; b += VL) {
            size_t k = (size_t)o * Bp + b;
            vf e = (ld(d + k) - ld(yb + k)) * ld(mb + k);
            s += e * e;
            st(d + k, e * scale);
        }
    *loss = hsum(s) / ((float)P->B * (float)n_out);
    /* backward */
    float *grad = work + P->grad_off;
    float *gW[MAXDEPTH + 1], *gb[MAXDEPTH + 1];
    size_t goff = 0;
    for (int l = 0; l <= depth; l++) {
        gW[l] = grad + goff;
        goff += P->per_w[l];
        gb[l] = grad + goff;
        goff += P->per_b[l];
    }
    for (int l = depth; l >= 0; l--) {
        const float *a_in = l ? acts[l - 1] : xb;
        weight_grad(d, tw[l + 1], a_in, tw[l], Bp, gW[l], P->size[l], l ? gb[l] : NULL);
        if (l) {
            input_grad(Wl[l], P->size[l], d, tw[l + 1], acts[l - 1], tw[l], Bp, P->act);
            d = acts[l - 1];
        }
    }
    /* Adam on the true entries */
    for (int l = 0; l <= depth; l++) {
        size_t ow = P->off_w[l] + (size_t)n * P->per_w[l];
        adam_block(flat + ow, m + ow, v + ow, gW[l], tw[l + 1], tw[l], P->size[l], lr, A->beta1, A->beta2, A->eps,
                   A->bc1, A->sqrt_bc2);
        if (l) {
            size_t ob = P->off_b[l] + (size_t)n * P->per_b[l];
            adam_block(flat + ob, m + ob, v + ob, gb[l], 1, tw[l + 1], 0, lr, A->beta1, A->beta2, A->eps, A->bc1,
                       A->sqrt_bc2);
        }
    }
}

/* Copy a (rows x B) slice with row stride ld into a (rows x Bp) block, zero beyond B. */
static void copy_block(float *dst, const float *src, int rows, long ld, int B, int Bp, float fill)
{
    for (int r = 0; r < rows; r++) {
        float *row = dst + (size_t)r * Bp;
        if (src)
            memcpy(row, src + (size_t)r * ld, sizeof(float) * (size_t)B);
        else
            for (int b = 0; b < B; b++) row[b] = fill;
        for (int b = B; b < Bp; b++) row[b] = 0.0f;
    }
}

/* One Adam step of every network on a minibatch of B samples.
 * x: (n_in1, ld) feature-major, the last row ones; y, mask: (n_out, ld), mask may be NULL (all 1);
 * the batch is columns 0..B-1 (pass pointers at the batch's first column). lr: per network.
 * loss: per network, the batch MSE before the step. work: pop_workspace_floats() floats.
 * Returns 0, or -1 on bad sizes. */
int pop_train_step(int n_models, int depth, const int *pad, const int *widths, int n_in1, int n_out, int act,
                   float *flat, float *m, float *v, const float *lr, const float *x, const float *y,
                   const float *mask, long ld, int B, float beta1, float beta2, float eps, float bc1, float bc2,
                   float *loss, float *work, int n_threads)
{
    Plan P;
    if (act != ACT_SIGMOID && act != ACT_TANH) return -1;
    if (make_plan(&P, n_models, depth, pad, n_in1, n_out, act, B)) return -1;
    float *xb = work, *yb = xb + (size_t)n_in1 * P.Bp, *mb = yb + (size_t)n_out * P.Bp;
    float *threads_work = mb + (size_t)n_out * P.Bp;
    copy_block(xb, x, n_in1, ld, B, P.Bp, 0.0f);
    copy_block(yb, y, n_out, ld, B, P.Bp, 0.0f);
    copy_block(mb, mask, n_out, ld, B, P.Bp, 1.0f);
    AdamArgs A = {beta1, beta2, eps, bc1, sqrtf(bc2)};
    if (n_threads <= 1 || n_models == 1) {
        for (int n = 0; n < n_models; n++)
            network_step(&P, n, widths + (size_t)n * depth, flat, m, v, lr[n], &A, xb, yb, mb, threads_work, loss + n);
        return 0;
    }
#ifdef _OPENMP
#pragma omp parallel for schedule(dynamic, 1) num_threads(n_threads)
#endif
    for (int n = 0; n < n_models; n++) {
        int t;
#ifdef _OPENMP
        extern int omp_get_thread_num(void);
        t = omp_get_thread_num();
#else
        t = 0;
#endif
        network_step(&P, n, widths + (size_t)n * depth, flat, m, v, lr[n], &A, xb, yb, mb,
                     threads_work + (size_t)t * P.work_floats, loss + n);
    }
    return 0;
}
