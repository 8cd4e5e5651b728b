/* A stand-alone driver of pipeline/training/population_kernel.c for targets Python cannot load
 * (tests/test_population_kernel.py builds it for aarch64 and runs it under qemu-aarch64, and
 * builds it for this machine to compare): three networks of two hidden layers (padded and true
 * widths differ), a masked loss, a tail batch, 40 Adam steps on data from a fixed LCG.
 * Prints the kernel's target line, then one line per step with the three losses, then the sum
 * and the sum of squares of the parameter buffer. Exit 1 when the kernel refuses the sizes. */
#include <stdio.h>
#include <stdlib.h>

const char *pop_kernel_info(void);
size_t pop_workspace_floats(int depth, const int *pad, int n_in1, int n_out, int B, int n_threads);
int pop_train_step(int n_models, int depth, const int *pad, const int *widths, int n_in1, int n_out, int act,
                   float *flat, float *m, float *v, const float *lr, const float *x, const float *y,
                   const float *mask, long ld, int B, float beta1, float beta2, float eps, float bc1, float bc2,
                   float *loss, float *work, int n_threads);

static unsigned long long state = 12345;
static float uniform(void) /* in [-1, 1) */
{
    state = state * 6364136223846793005ULL + 1442695040888963407ULL;
    return (float)((state >> 40) & 0xFFFFFF) / 8388608.0f - 1.0f;
}

int main(void)
{
    enum { N = 3, DEPTH = 2, NIN1 = 4, NOUT = 2, S = 200, BATCH = 48 };
    const int pad[DEPTH] = {12, 7}, widths[N * DEPTH] = {12, 7, 5, 3, 9, 7};
    int size[DEPTH + 2] = {NIN1, pad[0], pad[1], NOUT};
    size_t total = (size_t)pad[0] * NIN1 * N;
    for (int l = 1; l <= DEPTH; l++) total += ((size_t)size[l + 1] * size[l] + size[l + 1]) * N;
    float *flat = calloc(total, sizeof(float)), *m = calloc(total, sizeof(float)), *v = calloc(total, sizeof(float));
    float *x = malloc(sizeof(float) * NIN1 * S), *y = malloc(sizeof(float) * NOUT * S);
    float *mask = malloc(sizeof(float) * NOUT * S);
    for (size_t k = 0; k < total; k++) flat[k] = 0.3f * uniform();
    for (int s = 0; s < S; s++) {
        for (int i = 0; i < NIN1 - 1; i++) x[i * S + s] = 2.0f * uniform();
        x[(NIN1 - 1) * S + s] = 1.0f;
        for (int o = 0; o < NOUT; o++) {
            y[o * S + s] = uniform();
            mask[o * S + s] = uniform() > -0.6f ? 1.0f : 0.0f;
        }
    }
    const float lr[N] = {1e-2f, 3e-3f, 1e-3f};
    float loss[N];
    float *work = malloc(sizeof(float) * pop_workspace_floats(DEPTH, pad, NIN1, NOUT, BATCH, 1));
    printf("%s\n", pop_kernel_info());
    double b1p = 1.0, b2p = 1.0;
    for (int step = 0; step < 40; step++) {
        int b0 = (step * BATCH) % S, B = b0 + BATCH <= S ? BATCH : S - b0; /* a tail of 8 every 5 steps */
        b1p *= 0.9, b2p *= 0.999;
        if (pop_train_step(N, DEPTH, pad, widths, NIN1, NOUT, step % 2 ? 2 : 1, flat, m, v, lr, x + b0, y + b0,
                           mask + b0, S, B, 0.9f, 0.999f, 1e-8f, (float)(1 - b1p), (float)(1 - b2p), loss, work, 1))
            return 1;
        printf("%d %.9g %.9g %.9g\n", step, loss[0], loss[1], loss[2]);
    }
    double sum = 0, sq = 0;
    for (size_t k = 0; k < total; k++) sum += flat[k], sq += (double)flat[k] * flat[k];
    printf("params %.9g %.9g\n", sum, sq);
    return 0;
}
