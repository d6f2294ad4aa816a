/* One precision of the fused training step; included by fcnn_blocks.c (x86-64 GCC/clang only) with
 * REAL, NAME, VEC, VL and the V* intrinsic macros defined.
 *
 * fcnn_train_step runs a whole step of k FCNNs, one model after the other: forward, backward and Adam,
 * every matmul in the register-blocked kernel below, so a model's weights and activations stay in
 * the core's caches for the whole step and the step is one call from Python.
 * Shapes per model (feature-major, as step.py): h_0 = x^T [I, B], z_i = W_i h_i [F, B],
 * h_{i+1} = block(z_i), pred = head_w h_L + head_b [1, B].
 */

/* C[r, 0..nv*VL) = sum_kk A[r, kk] * Bm[kk, ...] for r < mr: one register tile (mr x nv vectors);
 * with `masked`, the single vector is a partial one (lanes of `mask`). The shape arguments are
 * constants at every call, so the accumulators live in registers. */
static inline TARGET_FMA __attribute__((always_inline)) void NAME(tile)(
    const int mr, const int nv, const int masked, int K, const REAL *A, long rsa, long csa,
    const REAL *Bm, long ldb, REAL *C, long ldc, MASK mask)
{
    VEC acc[MR][2];
    for (int r = 0; r < mr; r++) {
        acc[r][0] = VZERO();
        acc[r][1] = VZERO();
    }
    for (int kk = 0; kk < K; kk++) {
        const REAL *b = Bm + (long)kk * ldb, *a = A + (long)kk * csa;
        const VEC b0 = masked ? VMASKLOAD(b, mask) : VLOAD(b);
        const VEC b1 = nv == 2 ? VLOAD(b + VL) : VZERO();
        for (int r = 0; r < mr; r++) {
            const VEC av = VSET1(a[r * rsa]);
            acc[r][0] = VFMA(av, b0, acc[r][0]);
            if (nv == 2) acc[r][1] = VFMA(av, b1, acc[r][1]);
        }
    }
    for (int r = 0; r < mr; r++) {
        REAL *c = C + (long)r * ldc;
        if (masked) VMASKSTORE(c, mask, acc[r][0]);
        else VSTORE(c, acc[r][0]);
        if (nv == 2) VSTORE(c + VL, acc[r][1]);
    }
}

#define TILE_CASES(nv, masked)                                                                         \
    switch (mr) {                                                                                      \
    case 5: NAME(tile)(5, nv, masked, K, A, rsa, csa, b, ldb, c, ldc, mask); break;                   \
    case 4: NAME(tile)(4, nv, masked, K, A, rsa, csa, b, ldb, c, ldc, mask); break;                   \
    case 3: NAME(tile)(3, nv, masked, K, A, rsa, csa, b, ldb, c, ldc, mask); break;                   \
    case 2: NAME(tile)(2, nv, masked, K, A, rsa, csa, b, ldb, c, ldc, mask); break;                   \
    default: NAME(tile)(1, nv, masked, K, A, rsa, csa, b, ldb, c, ldc, mask); break;                  \
    }

/* C [M, N] (row stride ldc) = A [M, K] (element (r, kk) at A[r * rsa + kk * csa]) times Bm [K, N]
 * (row stride ldb). Each C element is one FMA chain over kk in order. */
static TARGET_FMA void NAME(gemm)(int M, int N, int K, const REAL *A0, long rsa, long csa, const REAL *Bm,
                                  long ldb, REAL *C, long ldc)
{
    const MASK none = VMASK(VL);
    for (int i0 = 0; i0 < M; i0 += MR) {
        const int mr = M - i0 < MR ? M - i0 : MR;
        const REAL *A = A0 + (long)i0 * rsa;
        REAL *row = C + (long)i0 * ldc;
        int j = 0;
        for (; j + 2 * VL <= N; j += 2 * VL) {
            const REAL *b = Bm + j;
            REAL *c = row + j;
            MASK mask = none;
            TILE_CASES(2, 0)
        }
        if (j + VL <= N) {
            const REAL *b = Bm + j;
            REAL *c = row + j;
            MASK mask = none;
            TILE_CASES(1, 0)
            j += VL;
        }
        if (j < N) {
            const REAL *b = Bm + j;
            REAL *c = row + j;
            MASK mask = VMASK(N - j);
            TILE_CASES(1, 1)
        }
    }
}

/* The lanes of v added in a fixed order (VHSUM, defined per precision). */
static inline TARGET_FMA REAL NAME(lane_sum)(VEC v)
{
    return VHSUM(v);
}

/* sum_j a[j] b[j], j < n, in VL lanes added in lane order at the end. */
static inline TARGET_FMA REAL NAME(dot)(int n, const REAL *a, const REAL *b)
{
    VEC acc = VZERO();
    int j = 0;
    for (; j + VL <= n; j += VL) acc = VFMA(VLOAD(a + j), VLOAD(b + j), acc);
    if (j < n) {
        const MASK mask = VMASK(n - j);
        acc = VFMA(VMASKLOAD(a + j, mask), VMASKLOAD(b + j, mask), acc);
    }
    return NAME(lane_sum)(acc);
}

/* out [cols, rows] = in [rows, cols]^T (in has row stride ld_in): VL x VL blocks in registers
 * (VTRANSPOSE_BLOCK, per precision), the edges element by element. */
static TARGET_FMA void NAME(transpose)(int rows, int cols, const REAL *in, long ld_in, REAL *out)
{
    const int rows_v = rows - rows % VL, cols_v = cols - cols % VL;
    for (int r = 0; r < rows_v; r += VL)
        for (int c = 0; c < cols_v; c += VL) VTRANSPOSE_BLOCK(in + (long)r * ld_in + c, ld_in, out + (long)c * rows + r, rows);
    for (int c = 0; c < cols; c++) {
        const int r0 = c < cols_v ? rows_v : 0;  /* the blocks covered rows < rows_v of these columns */
        for (int r = r0; r < rows; r++) out[(long)c * rows + r] = in[(long)r * ld_in + c];
    }
}

/* Adam on one parameter row with its own step count, in the order of torch's fused CPU kernel
 * (the optimizer of trainer.train_model): m = b1 m + (1 - b1) g, v = b2 v + (1 - b2) g^2,
 * w -= (lr / (1 - b1^t)) m / (sqrt(v) / sqrt(1 - b2^t) + eps). */
static TARGET_FMA void NAME(adam_row)(long P, REAL *w, const REAL *g, REAL *m, REAL *v, double t, double lr,
                                      double beta1, double beta2, double eps)
{
    const REAL b1 = (REAL)beta1, c1 = (REAL)(1 - beta1), b2 = (REAL)beta2, c2 = (REAL)(1 - beta2);
    const REAL step_size = (REAL)(lr / (1 - pow(beta1, t))), bc2_sqrt = (REAL)sqrt(1 - pow(beta2, t));
    const REAL e = (REAL)eps;
    const VEC vb1 = VSET1(b1), vc1 = VSET1(c1), vb2 = VSET1(b2), vc2 = VSET1(c2);
    const VEC vstep = VSET1(step_size), vbc2 = VSET1(bc2_sqrt), ve = VSET1(e);
    long i = 0;
    for (; i + VL <= P; i += VL) {
        const VEC gi = VLOAD(g + i);
        const VEC mi = VADD(VMUL(VLOAD(m + i), vb1), VMUL(gi, vc1));
        const VEC vi = VADD(VMUL(VLOAD(v + i), vb2), VMUL(VMUL(gi, gi), vc2));
        const VEC denom = VADD(VDIV(VSQRT(vi), vbc2), ve);
        VSTORE(m + i, mi);
        VSTORE(v + i, vi);
        VSTORE(w + i, VSUB(VLOAD(w + i), VDIV(VMUL(vstep, mi), denom)));
    }
    for (; i < P; i++) {
        const REAL gi = g[i];
        m[i] = m[i] * b1 + gi * c1;
        v[i] = v[i] * b2 + (gi * gi) * c2;
        const REAL denom = SQRT(v[i]) / bc2_sqrt + e;
        w[i] = w[i] - (step_size * m[i]) / denom;
    }
}

/* A vector at p of which only `left` elements (if fewer than VL) are in bounds: the masked forms
 * only at a row's tail (a masked store is slow on some cores). */
static inline TARGET_FMA VEC NAME(load_part)(const REAL *p, int left)
{
    return left >= VL ? VLOAD(p) : VMASKLOAD(p, VMASK(left));
}

static inline TARGET_FMA void NAME(store_part)(REAL *p, int left, VEC v)
{
    if (left >= VL) VSTORE(p, v);
    else VMASKSTORE(p, VMASK(left), v);
}

/* The lanes of the vector at row position j that are rows in use (j + lane < n), as a float mask. */
#define VVALID(n, j) VCASTMASK(VMASK((n) - (j)))

/* x [B, I] = (pool[row, i] - mean[i]) / std[i] and y [B] = pool[row, I] for the B rows. */
static TARGET_FMA void NAME(gather)(int B, int I, const REAL *pool, long width, const int64_t *rows,
                                    const REAL *mean, const REAL *std, REAL *x, REAL *y)
{
    for (int j = 0; j < B; j++) {
        const REAL *src = pool + rows[j] * width;
        REAL *dst = x + (long)j * I;
        for (int i = 0; i < I; i += VL) {
            const VEC centred = VSUB(NAME(load_part)(src + i, I - i), NAME(load_part)(mean + i, I - i));
            NAME(store_part)(dst + i, I - i, VDIV(centred, NAME(load_part)(std + i, I - i)));
        }
        y[j] = src[I];
    }
}

/* BatchNorm (batch statistics), ReLU and dropout of one model's hidden layer, forward: the contract
 * of fcnn_block_forward for k = 1 (same dropout bits, same running-statistics update), vectorized
 * over the batch rows with each sum in VL lanes. kept: B elements of scratch. */
static TARGET_FMA void NAME(fused_block_forward)(int F, int B, int layer, const REAL *z, int n, const REAL *gamma,
                                                 const REAL *beta, const REAL *bias, uint64_t key,
                                                 uint32_t threshold, REAL keep_scale, REAL eps, REAL momentum,
                                                 REAL *out, REAL *mean_out, REAL *invstd_out, REAL *run_mean,
                                                 REAL *run_var, REAL *kept)
{
    const uint32_t key_lo = (uint32_t)key, key_hi = (uint32_t)(key >> 32);
    const REAL inv_n = (REAL)1 / (REAL)n;
    const VEC zero = VZERO();
    /* Three passes over the rows, so that no row waits on its own square root. */
    for (int f = 0; f < F; f++) {
        const REAL *zr = z + (long)f * B;
        VEC acc = zero;
        for (int j = 0; j < n; j += VL) acc = VADD(acc, NAME(load_part)(zr + j, n - j));
        const REAL mean = NAME(lane_sum)(acc) * inv_n;
        const VEC vmean = VSET1(mean);
        acc = zero;
        for (int j = 0; j < n; j += VL) {
            const VEC d = VAND(VSUB(NAME(load_part)(zr + j, n - j), vmean), VVALID(n, j));
            acc = VADD(acc, VMUL(d, d));
        }
        mean_out[f] = mean;
        invstd_out[f] = NAME(lane_sum)(acc);  /* the squared deviations' sum, until the next pass */
    }
    for (int f = 0; f < F; f++) {
        const REAL sq_sum = invstd_out[f];
        invstd_out[f] = (REAL)1 / SQRT(sq_sum * inv_n + eps);
        run_mean[f] = run_mean[f] * (1 - momentum) + (mean_out[f] + bias[f]) * momentum;
        run_var[f] = run_var[f] * (1 - momentum) + sq_sum * (momentum / (REAL)(n - 1));
    }
    for (int f = 0; f < F; f++) {
        const REAL *zr = z + (long)f * B;
        REAL *o = out + (long)f * B;
        const uint32_t unit0 = (uint32_t)(((long)layer * F + f) * B);
        for (int j = 0; j < B; j++)
            kept[j] = j < n && unit_bits(unit0 + (uint32_t)j, key_lo, key_hi) >= threshold ? keep_scale : (REAL)0;
        const VEC vmean = VSET1(mean_out[f]);
        const VEC scale = VSET1(gamma[f] * invstd_out[f]), shift = VSET1(beta[f]);
        for (int j = 0; j < B; j += VL) {
            const VEC y = VADD(VMUL(VSUB(NAME(load_part)(zr + j, B - j), vmean), scale), shift);
            NAME(store_part)(o + j, B - j, VMUL(VMAX(y, zero), NAME(load_part)(kept + j, B - j)));
        }
    }
}

/* The backward of fused_block_forward: the contract of fcnn_block_backward for k = 1. */
static TARGET_FMA void NAME(fused_block_backward)(int F, int B, const REAL *g_out, const REAL *out, const REAL *z,
                                                  int n, const REAL *mean_in, const REAL *invstd_in,
                                                  const REAL *gamma, REAL keep_scale, REAL *g_z, REAL *g_gamma,
                                                  REAL *g_beta)
{
    const REAL inv_n = (REAL)1 / (REAL)n;
    const VEC zero = VZERO();
    for (int f = 0; f < F; f++) {  /* two passes over the rows: no row waits on its own sums */
        const long row = (long)f * B;
        const REAL *gr = g_out + row, *orow = out + row, *zr = z + row;
        REAL *gz = g_z + row;
        const VEC vmean = VSET1(mean_in[f]);
        /* out > 0 exactly where a unit is kept and positive (so only rows in use) */
        VEC sg = zero, sgx = zero;
        for (int j = 0; j < B; j += VL) {
            const VEC g = VAND(NAME(load_part)(gr + j, B - j), VCMPGT(NAME(load_part)(orow + j, B - j), zero));
            NAME(store_part)(gz + j, B - j, g);
            sg = VADD(sg, g);
            sgx = VADD(sgx, VMUL(g, VSUB(NAME(load_part)(zr + j, B - j), vmean)));
        }
        g_beta[f] = NAME(lane_sum)(sg) * keep_scale;
        g_gamma[f] = NAME(lane_sum)(sgx) * (invstd_in[f] * keep_scale);
    }
    for (int f = 0; f < F; f++) {
        const long row = (long)f * B;
        const REAL *zr = z + row;
        REAL *gz = g_z + row;
        const REAL invstd = invstd_in[f], g_b = g_beta[f], g_g = g_gamma[f];
        const REAL scale = gamma[f] * invstd;
        const VEC vmean = VSET1(mean_in[f]);
        const VEC a = VSET1(scale * keep_scale), c = VSET1(scale * g_b * -inv_n);
        const VEC d = VSET1(g_g * invstd * scale * -inv_n);
        for (int j = 0; j < B; j += VL) {
            const VEC zc = VSUB(NAME(load_part)(zr + j, B - j), vmean);
            const VEC v = VADD(VADD(c, VMUL(NAME(load_part)(gz + j, B - j), a)), VMUL(zc, d));
            NAME(store_part)(gz + j, B - j, VAND(v, VVALID(n, j)));
        }
    }
}

/* One training step of k models (see fcnn_blocks.c for the block kernels and the layouts).
 * slots: per layer the offsets of W_i, b_i, gamma_i, beta_i in a parameter row, then head_w, head_b.
 * w, grad, m1, m2: [k, P] rows (parameters, gradients, Adam moments). pool: the packed samples, a row
 * of `width` values (the I inputs, then the target); model m's batch is the pool rows
 * rows[m * rows_stride + j], j < B, standardized as (x - mean[m, i]) / std[m, i] ([k, I] each).
 * run_mean / run_var: layer i of model m at i * layer_stride + m * F. adam_t [k]: each model's Adam
 * step count, incremented here. loss [k]: each model's batch MSE (before the update).
 * work: fcnn_step_work_size() elements. */
TARGET_FMA void NAME(fcnn_train_step)(int k, int L, int I, int F, int B, const long *slots, REAL *w, REAL *grad,
                                      REAL *m1, REAL *m2, long P, const REAL *pool, long width, const int64_t *rows,
                                      long rows_stride, const REAL *mean_x, const REAL *std_x,
                                      const int32_t *n_valid, const uint64_t *keys, uint32_t threshold,
                                      REAL keep_scale, REAL bn_eps, REAL momentum, REAL *run_mean, REAL *run_var,
                                      long layer_stride, double *adam_t, double lr, double beta1, double beta2,
                                      double adam_eps, REAL *loss, REAL *work)
{
    const int wide = I > F ? I : F;
    REAL *xt = work;                          /* [I, B] */
    REAL *z = xt + (long)I * B;               /* [L, F, B] */
    REAL *out = z + (long)L * F * B;          /* [L, F, B] */
    REAL *mean = out + (long)L * F * B;       /* [L, F] */
    REAL *invstd = mean + (long)L * F;        /* [L, F] */
    REAL *g_h = invstd + (long)L * F;         /* [wide, B] */
    REAL *g_z = g_h + (long)wide * B;         /* [F, B] */
    REAL *ht = g_z + (long)F * B;             /* [B, F] */
    REAL *err = ht + (long)B * F;             /* [B] */
    REAL *kept = err + B;                     /* [B] */
    REAL *xm = kept + B;                      /* [B, I]: the batch's standardized inputs */
    REAL *ym = xm + (long)B * I;              /* [B] */
    const long head_w = slots[4 * L], head_b = slots[4 * L + 1];

    for (int m = 0; m < k; m++) {
        REAL *wm = w + m * P, *gm = grad + m * P;
        const int n = n_valid[m];
        const REAL inv_n = (REAL)1 / (REAL)n;
        if (m + 1 < k) /* the next model's rows are random pool rows: start their cache misses now */
            for (int j = 0; j < B; j++)
                for (long e = 0; e < width; e += 64 / (long)sizeof(REAL))
                    __builtin_prefetch(pool + rows[(m + 1) * rows_stride + j] * width + e);
        NAME(gather)(B, I, pool, width, rows + m * rows_stride, mean_x + (long)m * I, std_x + (long)m * I, xm, ym);

        NAME(transpose)(B, I, xm, I, xt);
        const REAL *h = xt;
        int in = I;
        for (int i = 0; i < L; i++) {
            REAL *zi = z + (long)i * F * B, *oi = out + (long)i * F * B;
            NAME(gemm)(F, B, in, wm + slots[4 * i], in, 1, h, B, zi, B);
            NAME(fused_block_forward)(F, B, i, zi, n, wm + slots[4 * i + 2], wm + slots[4 * i + 3],
                                      wm + slots[4 * i + 1], keys[m], threshold, keep_scale, bn_eps, momentum, oi,
                                      mean + (long)i * F, invstd + (long)i * F,
                                      run_mean + i * layer_stride + (long)m * F,
                                      run_var + i * layer_stride + (long)m * F, kept);
            h = oi;
            in = F;
        }
        NAME(gemm)(1, B, F, wm + head_w, 1, 1, h, B, err, B);  /* pred, then err in place */
        REAL sq = 0;
        for (int j = 0; j < B; j++) {
            const REAL e = j < n ? (err[j] + wm[head_b]) - ym[j] : (REAL)0;
            sq += e * e;
            err[j] = e * ((REAL)2 * inv_n);  /* d loss / d pred */
        }
        loss[m] = sq * inv_n;
        REAL g_b = 0;
        for (int j = 0; j < n; j++) g_b += err[j];
        gm[head_b] = g_b;
        for (int f = 0; f < F; f++) gm[head_w + f] = NAME(dot)(n, h + (long)f * B, err);
        for (int f = 0; f < F; f++)
            for (int j = 0; j < B; j++) g_h[(long)f * B + j] = wm[head_w + f] * err[j];

        for (int i = L - 1; i >= 0; i--) {
            const int n_in = i == 0 ? I : F;
            const REAL *zi = z + (long)i * F * B, *oi = out + (long)i * F * B;
            NAME(fused_block_backward)(F, B, g_h, oi, zi, n, mean + (long)i * F, invstd + (long)i * F,
                                       wm + slots[4 * i + 2], keep_scale, g_z, gm + slots[4 * i + 2],
                                       gm + slots[4 * i + 3]);
            /* W_i grad [F, n_in] = g_z [F, n] h_i^T [n, n_in]; h_0^T is x itself */
            const REAL *hi_t = xm;
            if (i > 0) {
                NAME(transpose)(F, B, out + (long)(i - 1) * F * B, B, ht);
                hi_t = ht;
            }
            NAME(gemm)(F, n_in, n, g_z, B, 1, hi_t, n_in, gm + slots[4 * i], n_in);
            if (i > 0) NAME(gemm)(F, B, F, wm + slots[4 * i], 1, F, g_z, B, g_h, B);  /* W_i^T g_z */
        }
        adam_t[m] += 1;
        NAME(adam_row)(P, wm, gm, m1 + m * P, m2 + m * P, adam_t[m], lr, beta1, beta2, adam_eps);
    }
}

/* An epoch of fcnn_train_step calls: step s trains the first active[s] of k_all models (the models
 * still having batches, a prefix). rows [k_all, rows_stride / B, B]: model m's batch of step s at
 * rows + m * rows_stride + s * B; sizes and keys [n_steps, k_all]: each step's rows in use and
 * dropout keys. loss_sum [k_all] += each step's batch MSE (in double); loss: k_all elements of scratch. */
TARGET_FMA void NAME(fcnn_train_epoch)(int n_steps, const int32_t *active, int k_all, int L, int I, int F, int B,
                                       const long *slots, REAL *w, REAL *grad, REAL *m1, REAL *m2, long P,
                                       const REAL *pool, long width, const int64_t *rows, long rows_stride,
                                       const REAL *mean_x, const REAL *std_x, const int32_t *sizes,
                                       const uint64_t *keys, uint32_t threshold, REAL keep_scale, REAL bn_eps,
                                       REAL momentum, REAL *run_mean, REAL *run_var, long layer_stride,
                                       double *adam_t, double lr, double beta1, double beta2, double adam_eps,
                                       double *loss_sum, REAL *loss, REAL *work)
{
    for (int s = 0; s < n_steps; s++) {
        const int k = active[s];
        NAME(fcnn_train_step)(k, L, I, F, B, slots, w, grad, m1, m2, P, pool, width, rows + (long)s * B, rows_stride,
                              mean_x, std_x, sizes + (long)s * k_all, keys + (long)s * k_all, threshold, keep_scale,
                              bn_eps, momentum, run_mean, run_var, layer_stride, adam_t, lr, beta1, beta2, adam_eps,
                              loss, work);
        for (int m = 0; m < k; m++) loss_sum[m] += (double)loss[m];
    }
}

/* Eval-mode squared errors of k models on their validation rows, for early stopping: BatchNorm with
 * the running statistics folded into each Linear layer (W' = W * scale, shift = beta + (b - mean) * scale,
 * as batched._eval_forward), no dropout. rows [k, rows_stride]: model m's n_rows[m] pool rows; the
 * other arguments as fcnn_train_step. sse [k] = sum over the rows of (pred - y)^2 in double.
 * work: fcnn_eval_work_size() elements. */
TARGET_FMA void NAME(fcnn_eval_sse)(int k, int L, int I, int F, const long *slots, const REAL *w, long P,
                                    const REAL *run_mean, const REAL *run_var, long layer_stride, REAL bn_eps,
                                    const REAL *pool, long width, const int64_t *rows, long rows_stride,
                                    const int32_t *n_rows, const REAL *mean_x, const REAL *std_x, double *sse,
                                    REAL *work)
{
    enum { C = EVAL_CHUNK };
    const int wide = I > F ? I : F;
    REAL *folded = work;                              /* the layers' W', F x (I + (L - 1) F) */
    REAL *shift = folded + (long)F * (I + (L - 1) * F); /* [L, F] */
    REAL *xb = shift + (long)L * F;                   /* [C, I] */
    REAL *yb = xb + (long)C * I;                      /* [C] */
    REAL *h = yb + C;                                 /* [wide, C] */
    REAL *z = h + (long)wide * C;                     /* [F, C] */
    for (int m = 0; m < k; m++) {
        const REAL *wm = w + m * P;
        long offset = 0;
        for (int i = 0; i < L; i++) {
            const int n_in = i == 0 ? I : F;
            const REAL *rm = run_mean + i * layer_stride + (long)m * F, *rv = run_var + i * layer_stride + (long)m * F;
            const REAL *W = wm + slots[4 * i], *b = wm + slots[4 * i + 1];
            const REAL *gamma = wm + slots[4 * i + 2], *beta = wm + slots[4 * i + 3];
            for (int f = 0; f < F; f++) {
                const REAL scale = gamma[f] / SQRT(rv[f] + bn_eps);
                shift[i * F + f] = beta[f] + (b[f] - rm[f]) * scale;
                for (int c = 0; c < n_in; c++) folded[offset + (long)f * n_in + c] = W[(long)f * n_in + c] * scale;
            }
            offset += (long)F * n_in;
        }
        double total = 0;
        for (int start = 0; start < n_rows[m]; start += C) {
            const int n = n_rows[m] - start < C ? n_rows[m] - start : C;
            NAME(gather)(n, I, pool, width, rows + m * rows_stride + start, mean_x + (long)m * I, std_x + (long)m * I,
                         xb, yb);
            NAME(transpose)(n, I, xb, I, h);  /* h [I, n] */
            offset = 0;
            for (int i = 0; i < L; i++) {
                const int n_in = i == 0 ? I : F;
                NAME(gemm)(F, n, n_in, folded + offset, n_in, 1, h, n, z, n);
                for (int f = 0; f < F; f++) {
                    const VEC s = VSET1(shift[i * F + f]);
                    for (int j = 0; j < n; j += VL) {
                        const VEC v = VADD(s, NAME(load_part)(z + (long)f * n + j, n - j));
                        NAME(store_part)(h + (long)f * n + j, n - j, VMAX(v, VZERO()));
                    }
                }
                offset += (long)F * n_in;
            }
            NAME(gemm)(1, n, F, wm + slots[4 * L], 1, 1, h, n, z, n);
            const REAL head_b = wm[slots[4 * L + 1]];
            for (int j = 0; j < n; j++) {
                const REAL d = (head_b + z[j]) - yb[j];
                total += (double)(d * d);
            }
        }
        sse[m] = total;
    }
}
