/* One precision of the block kernels; included by fcnn_blocks.c with REAL, NAME and SQRT defined. */

static inline REAL NAME(lane_total)(const REAL *acc)
{
    return ((acc[0] + acc[4]) + (acc[2] + acc[6])) + ((acc[1] + acc[5]) + (acc[3] + acc[7]));
}

/* Sum of x[0..n) as LANES interleaved partial sums (lane l takes x[j] with j % LANES == l). */
static inline REAL NAME(row_sum)(const REAL *restrict x, int n)
{
    REAL acc[LANES] = {0};
    int j = 0;
    for (; j + LANES <= n; j += LANES)
        for (int l = 0; l < LANES; l++) acc[l] += x[j + l];
    for (; j < n; j++) acc[j % LANES] += x[j];
    return NAME(lane_total)(acc);
}

static inline REAL NAME(row_sq_dev)(const REAL *restrict x, int n, REAL mean)
{
    REAL acc[LANES] = {0};
    int j = 0;
    for (; j + LANES <= n; j += LANES)
        for (int l = 0; l < LANES; l++) {
            const REAL d = x[j + l] - mean;
            acc[l] += d * d;
        }
    for (; j < n; j++) {
        const REAL d = x[j] - mean;
        acc[j % LANES] += d * d;
    }
    return NAME(lane_total)(acc);
}

VECTOR_CLONES
void NAME(fcnn_block_forward)(int k, int F, int B, int layer, const REAL *restrict z, const int32_t *n_valid,
                              const REAL *gamma, const REAL *beta, const REAL *bias, long pstride,
                              const uint64_t *keys, uint32_t threshold, REAL keep_scale, REAL eps,
                              REAL momentum, REAL *restrict out, REAL *mean_out, REAL *invstd_out,
                              REAL *run_mean, REAL *run_var)
{
    for (int m = 0; m < k; m++) {
        const int n = n_valid[m];
        const REAL inv_n = (REAL)1 / (REAL)n;
        const uint32_t key_lo = (uint32_t)keys[m], key_hi = (uint32_t)(keys[m] >> 32);
        for (int f = 0; f < F; f++) {
            const long row = ((long)m * F + f) * B;
            const uint32_t unit0 = (uint32_t)(((long)layer * F + f) * B);
            const REAL *restrict zr = z + row;
            REAL *restrict o = out + row;
            const REAL mean = NAME(row_sum)(zr, n) * inv_n;
            const REAL sq_sum = NAME(row_sq_dev)(zr, n, mean);
            const REAL invstd = (REAL)1 / SQRT(sq_sum * inv_n + eps);
            const REAL scale = gamma[m * pstride + f] * invstd, shift = beta[m * pstride + f];
            int j;
            for (j = 0; j < n; j++) {
                const uint32_t bits = unit_bits(unit0 + (uint32_t)j, key_lo, key_hi);
                const REAL y = (zr[j] - mean) * scale + shift;
                const REAL kept = bits >= threshold ? keep_scale : (REAL)0;
                o[j] = (y > 0 ? y : (REAL)0) * kept;
            }
            for (; j < B; j++) o[j] = 0;
            mean_out[m * F + f] = mean;
            invstd_out[m * F + f] = invstd;
            REAL *rm = run_mean + m * F + f, *rv = run_var + m * F + f;
            *rm = *rm * (1 - momentum) + (mean + bias[m * pstride + f]) * momentum;
            *rv = *rv * (1 - momentum) + sq_sum * (momentum / (REAL)(n - 1));  /* n >= 2: trainer.batch_sizes */
        }
    }
}

VECTOR_CLONES
void NAME(fcnn_block_backward)(int k, int F, int B, const REAL *restrict g_out, const REAL *restrict out,
                               const REAL *restrict z, const int32_t *n_valid, const REAL *mean_in,
                               const REAL *invstd_in, const REAL *gamma, long pstride, REAL keep_scale,
                               REAL *restrict g_z, REAL *g_gamma, REAL *g_beta, long gstride)
{
    for (int m = 0; m < k; m++) {
        const int n = n_valid[m];
        const REAL inv_n = (REAL)1 / (REAL)n;
        for (int f = 0; f < F; f++) {
            const long row = ((long)m * F + f) * B;
            const REAL *restrict gr = g_out + row, *restrict orow = out + row, *restrict zr = z + row;
            REAL *restrict gz = g_z + row;
            const REAL mean = mean_in[m * F + f], invstd = invstd_in[m * F + f];
            /* out > 0 exactly where a unit is kept and positive; there d out / d y = keep_scale.
             * gz first holds that masked gradient (before the keep_scale factor). */
            int j;
            for (j = 0; j < n; j++) {
                const REAL g = gr[j];
                gz[j] = orow[j] > 0 ? g : (REAL)0;
            }
            REAL sg[LANES] = {0}, sgx[LANES] = {0};
            for (j = 0; j + LANES <= n; j += LANES)
                for (int l = 0; l < LANES; l++) {
                    sg[l] += gz[j + l];
                    sgx[l] += gz[j + l] * (zr[j + l] - mean);
                }
            for (; j < n; j++) {
                sg[j % LANES] += gz[j];
                sgx[j % LANES] += gz[j] * (zr[j] - mean);
            }
            const REAL g_b = NAME(lane_total)(sg) * keep_scale;
            const REAL g_g = NAME(lane_total)(sgx) * (invstd * keep_scale);
            const REAL scale = gamma[m * pstride + f] * invstd;
            const REAL a = scale * keep_scale, c = scale * g_b * -inv_n, d = g_g * invstd * scale * -inv_n;
            for (j = 0; j < n; j++) gz[j] = (c + gz[j] * a) + (zr[j] - mean) * d;
            for (; j < B; j++) gz[j] = 0;
            g_gamma[m * gstride + f] = g_g;
            g_beta[m * gstride + f] = g_b;
        }
    }
}
