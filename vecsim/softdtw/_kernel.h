/* The soft-DTW kernels for one floating type: included by _kernel.c with REAL set to
 * double and to float, and SFX(name) naming the two versions apart.
 *
 * Layout (see vecsim/softdtw/metric.py): xt (T1, d, B); yr (T2, d, B), y reversed in time; the
 * recursion diagonal-major, rd (slots, T1 + 1, B), divided by gamma. Cells (i, j) are 1-based,
 * on diagonal s = i + j; the innermost loop runs over the B pairs and is vectorised. */

/* exp and log where the recursion needs them, inline so that the cell loops stay vectorised
 * without calls (a call to glibc's vector exp clobbers every vector register). */

/* e^x for EXP_FLOOR <= x <= 0: x = n ln 2 + r with |r| <= ln 2 / 2 (ln 2 split in two parts,
 * Cody and Waite, applied by fused multiply-adds that -ffast-math cannot regroup), e^r by its Taylor series to the type's precision
 * (degree 12 in double: truncation under 2e-16; 7 in float), times 2^n built in the exponent
 * bits (n >= -1010 in double, -116 in float: always a normal number). */
static inline REAL SFX(exp_neg)(REAL x)
{
    const REAL n = __builtin_rint(x * (REAL)1.4426950408889634074);
#if IS_DOUBLE
    const double r = __builtin_fma(-n, 1.42860682030941723212e-6, __builtin_fma(-n, 6.93145751953125e-1, x));
    double p = 1.0 / 479001600.0;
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
    /* n + 1.5 * 2^52 holds n in its low mantissa bits: the integer without a double-to-int64
     * conversion, which AVX2 has no vector instruction for */
    const double shifted = n + 6755399441055744.0;
    int64_t low;
    __builtin_memcpy(&low, &shifted, sizeof low);
    const int64_t bits = (low - 0x4338000000000000LL + 1023) << 52;
    double scale;
#else
    const float r = __builtin_fmaf(n, 2.12194440e-4f, __builtin_fmaf(-n, 0.693359375f, x));
    float p = 1.0f / 5040.0f;
    p = p * r + 1.0f / 720.0f;
    p = p * r + 1.0f / 120.0f;
    p = p * r + 1.0f / 24.0f;
    p = p * r + 1.0f / 6.0f;
    p = p * r + 0.5f;
    p = p * r + 1.0f;
    p = p * r + 1.0f;
    const int32_t bits = ((int32_t)n + 127) << 23; /* AVX2 converts floats to int32 in vectors */
    float scale;
#endif
    __builtin_memcpy(&scale, &bits, sizeof scale);
    return p * scale;
}

/* log y for 1 <= y <= 3 (the softmin's 1 + e^a + e^b): y = 2^k f with f in [sqrt(1/2), sqrt(2)],
 * log f = 2 atanh(s), s = (f - 1) / (f + 1), |s| <= 0.172, by its odd series to the type's
 * precision (to s^19 in double: truncation under 3e-17 relative; to s^9 in float). */
static inline REAL SFX(log_1to3)(REAL y)
{
    const REAL root2 = (REAL)1.4142135623730951;
    const REAL k = (y > root2 ? (REAL)1 : (REAL)0) + (y > 2 * root2 ? (REAL)1 : (REAL)0);
    const REAL f = y * (k == 0 ? (REAL)1 : (k == 1 ? (REAL)0.5 : (REAL)0.25));
    const REAL s = (f - 1) / (f + 1), s2 = s * s;
#if IS_DOUBLE
    double p = 1.0 / 19.0;
    p = p * s2 + 1.0 / 17.0;
    p = p * s2 + 1.0 / 15.0;
    p = p * s2 + 1.0 / 13.0;
    p = p * s2 + 1.0 / 11.0;
    p = p * s2 + 1.0 / 9.0;
    p = p * s2 + 1.0 / 7.0;
    p = p * s2 + 1.0 / 5.0;
    p = p * s2 + 1.0 / 3.0;
    p = p * s2 + 1.0;
#else
    float p = 1.0f / 9.0f;
    p = p * s2 + 1.0f / 7.0f;
    p = p * s2 + 1.0f / 5.0f;
    p = p * s2 + 1.0f / 3.0f;
    p = p * s2 + 1.0f;
#endif
    return k * (REAL)0.69314718055994530942 + 2 * s * p;
}

/* nb pairs are computed: columns of series and gradient arrays whose rows hold ld pairs, and of
 * recursion and scratch arrays (rd, work) whose rows hold lw pairs (a block of a wider batch).
 * keep = 1: rd holds all T1 + T2 + 1 diagonals (for the backward pass); keep = 0: a ring of 3. */
/* cost[q] = |x_i - y_j|^2 for the B pairs (a loop of its own, so that the cell loops vectorise). */
static void SFX(frame_cost)(const REAL *xi, const REAL *yj, int d, int64_t nb, int64_t ld, REAL *cost)
{
    for (int64_t q = 0; q < nb; q++) cost[q] = 0;
    for (int k = 0; k < d; k++) {
        const REAL *xk = xi + k * ld, *yk = yj + k * ld;
#pragma omp simd
        for (int64_t q = 0; q < nb; q++) {
            REAL diff = xk[q] - yk[q];
            cost[q] += diff * diff;
        }
    }
}

/* cost: scratch of B values. */
static void SFX(forward)(const REAL *xt, const REAL *yr, int t1, int t2, int d, int64_t nb,
                         int64_t ld, int64_t lw, REAL inv_gamma, REAL big, REAL *rd, int keep,
                         REAL *out, REAL *cost)
{
    const int64_t width = (int64_t)(t1 + 1) * lw;
    /* Only cells and borders are ever read: cell (i, j) reads (i-1, j-1), (i-1, j), (i, j-1),
     * which are cells or the borders R[0, s] (row 0) and R[s, 0] (row s of diagonal s). So each
     * diagonal needs just those two border rows set, not a full clear. */
    for (int64_t q = 0; q < nb; q++) rd[q] = 0; /* R[0, 0] */
    for (int s = 1; s <= t1 + t2; s++) {
        REAL *cur = rd + (int64_t)(keep ? s : s % 3) * width;
        for (int64_t q = 0; q < nb; q++) cur[q] = big; /* R[0, s] */
        if (s <= t1)
            for (int64_t q = 0; q < nb; q++) cur[(int64_t)s * lw + q] = big; /* R[s, 0] */
        if (s == 1) continue;
        const int lo = s - t2 > 1 ? s - t2 : 1, hi = t1 < s - 1 ? t1 : s - 1;
        const REAL *p1 = rd + (int64_t)(keep ? s - 1 : (s - 1) % 3) * width;
        const REAL *p2 = rd + (int64_t)(keep ? s - 2 : (s - 2) % 3) * width;
        for (int i = lo; i <= hi; i++) {
            const REAL *xi = xt + (int64_t)(i - 1) * d * ld;
            const REAL *yj = yr + (int64_t)(t2 - (s - i)) * d * ld;
            const REAL *a = p2 + (int64_t)(i - 1) * lw; /* R[i-1, j-1] */
            const REAL *b = p1 + (int64_t)(i - 1) * lw; /* R[i-1, j] */
            const REAL *c = p1 + (int64_t)i * lw;       /* R[i, j-1] */
            REAL *o = cur + (int64_t)i * lw;
            SFX(frame_cost)(xi, yj, d, nb, ld, cost);
            /* softmin: the smallest of the three contributes exp(0) = 1, so two exponentials
             * of the middle and the largest suffice */
#pragma omp simd
            for (int64_t q = 0; q < nb; q++) {
                REAL lo_ab = a[q] < b[q] ? a[q] : b[q], hi_ab = a[q] < b[q] ? b[q] : a[q];
                REAL m = lo_ab < c[q] ? lo_ab : c[q];
                REAL top = hi_ab < c[q] ? c[q] : hi_ab;
                REAL mid_c = hi_ab < c[q] ? hi_ab : c[q];
                REAL mid = lo_ab < mid_c ? mid_c : lo_ab;
                REAL to_mid = m - mid > EXP_FLOOR ? m - mid : EXP_FLOOR;
                REAL to_top = m - top > EXP_FLOOR ? m - top : EXP_FLOOR;
                o[q] = cost[q] * inv_gamma + m - SFX(log_1to3)(1 + SFX(exp_neg)(to_mid) + SFX(exp_neg)(to_top));
            }
        }
    }
    const REAL *last = rd + (int64_t)(keep ? t1 + t2 : (t1 + t2) % 3) * width + (int64_t)t1 * lw;
    for (int64_t q = 0; q < nb; q++) out[q] = last[q];
}

/* Expected alignment E (Cuturi and Blondel, Algorithm 2), accumulated straight into the
 * gradients: grad_x (T1, d, B) and grad_yr (T2, d, B), both zeroed by the caller.
 * work: 4 buffers of (T1 + 2, B) holding E and S = R - D / gamma on the next two diagonals;
 * cost: scratch of B values. */
static void SFX(backward)(const REAL *xt, const REAL *yr, int t1, int t2, int d, int64_t nb,
                          int64_t ld, int64_t lw, REAL inv_gamma, const REAL *rd, REAL *grad_x,
                          REAL *grad_yr, REAL *work, REAL *cost)
{
    const int64_t width = (int64_t)(t1 + 1) * lw, wide = (int64_t)(t1 + 2) * lw;
    REAL *e_buf[2] = {work, work + wide}, *s_buf[2] = {work + 2 * wide, work + 3 * wide};
    for (int64_t row = 0; row < 4 * (t1 + 2); row++)
        for (int64_t q = 0; q < nb; q++) work[row * lw + q] = 0;
    for (int s = t1 + t2; s >= 2; s--) {
        const int lo = s - t2 > 1 ? s - t2 : 1, hi = t1 < s - 1 ? t1 : s - 1;
        const REAL *e1 = e_buf[(s + 1) % 2], *s1 = s_buf[(s + 1) % 2]; /* diagonal s + 1 */
        REAL *e2 = e_buf[s % 2], *s2 = s_buf[s % 2]; /* diagonal s + 2, replaced by s */
        const int first = (s == t1 + t2);
        /* No clearing is needed between diagonals: a successor slot that is not a cell is either
         * row T1 + 1 (never written) or a row below the valid range of its diagonal, and every
         * diagonal that shared the buffer before had its valid range at or above that one
         * (lo grows with s), so such slots still hold the initial E = 0. */
        /* ascending i: cell i reads row i + 1 of diagonal s + 2 before cell i + 1 replaces it */
        for (int i = lo; i <= hi; i++) {
            const REAL *r = rd + (int64_t)s * width + (int64_t)i * lw;
            const REAL *e_down = e1 + (int64_t)(i + 1) * lw, *s_down = s1 + (int64_t)(i + 1) * lw;
            const REAL *e_right = e1 + (int64_t)i * lw, *s_right = s1 + (int64_t)i * lw;
            const REAL *e_diag = e2 + (int64_t)(i + 1) * lw, *s_diag = s2 + (int64_t)(i + 1) * lw;
            const REAL *xi = xt + (int64_t)(i - 1) * d * ld;
            const REAL *yj = yr + (int64_t)(t2 - (s - i)) * d * ld;
            REAL *gx = grad_x + (int64_t)(i - 1) * d * ld;
            REAL *gy = grad_yr + (int64_t)(t2 - (s - i)) * d * ld;
            REAL *out_e = e2 + (int64_t)i * lw, *out_s = s2 + (int64_t)i * lw;
            if (first) {
                for (int64_t q = 0; q < nb; q++) out_e[q] = 1;
            } else {
                /* each weight is exp(S[successor] - R[i, j]) <= 1; unused slots hold E = 0 */
#pragma omp simd
                for (int64_t q = 0; q < nb; q++) {
                    REAL w1 = s_down[q] - r[q], w2 = s_right[q] - r[q], w3 = s_diag[q] - r[q];
                    w1 = w1 < 0 ? (w1 > EXP_FLOOR ? w1 : EXP_FLOOR) : 0;
                    w2 = w2 < 0 ? (w2 > EXP_FLOOR ? w2 : EXP_FLOOR) : 0;
                    w3 = w3 < 0 ? (w3 > EXP_FLOOR ? w3 : EXP_FLOOR) : 0;
                    out_e[q] = e_down[q] * SFX(exp_neg)(w1) + e_right[q] * SFX(exp_neg)(w2) +
                               e_diag[q] * SFX(exp_neg)(w3);
                }
            }
            /* one pass over the features: the frame cost (for S of this cell) and the gradient */
            for (int64_t q = 0; q < nb; q++) cost[q] = 0;
            for (int k = 0; k < d; k++) {
                const REAL *xk = xi + k * ld, *yk = yj + k * ld;
                REAL *gxk = gx + k * ld, *gyk = gy + k * ld;
#pragma omp simd
                for (int64_t q = 0; q < nb; q++) {
                    REAL diff = xk[q] - yk[q];
                    REAL g = 2 * out_e[q] * diff;
                    cost[q] += diff * diff;
                    gxk[q] += g;
                    gyk[q] -= g;
                }
            }
#pragma omp simd
            for (int64_t q = 0; q < nb; q++) out_s[q] = r[q] - cost[q] * inv_gamma;
        }
    }
}
