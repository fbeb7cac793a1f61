/* The soft-DTW kernels for one floating type: included by _softdtw_kernel.c with REAL set to
 * double and to float, and SFX(name) naming the two versions apart.
 *
 * Layout (see vecsim/softdtw.py): xt (T1, d, B); yr (T2, d, B), y reversed in time; the
 * recursion diagonal-major, rd (slots, T1 + 1, B), divided by gamma. Cells (i, j) are 1-based,
 * on diagonal s = i + j; the innermost loop runs over the B pairs and is vectorised. */

/* keep = 1: rd holds all T1 + T2 + 1 diagonals (for the backward pass); keep = 0: a ring of 3. */
/* cost[q] = |x_i - y_j|^2 for the B pairs (a loop of its own, so that the cell loops vectorise). */
static void SFX(frame_cost)(const REAL *xi, const REAL *yj, int d, int64_t nb, REAL *cost)
{
    for (int64_t q = 0; q < nb; q++) cost[q] = 0;
    for (int k = 0; k < d; k++) {
        const REAL *xk = xi + k * nb, *yk = yj + k * nb;
#pragma omp simd
        for (int64_t q = 0; q < nb; q++) {
            REAL diff = xk[q] - yk[q];
            cost[q] += diff * diff;
        }
    }
}

/* cost: scratch of B values. */
static void SFX(forward)(const REAL *xt, const REAL *yr, int t1, int t2, int d, int64_t nb,
                         REAL inv_gamma, REAL big, REAL *rd, int keep, REAL *out, REAL *cost)
{
    const int64_t width = (int64_t)(t1 + 1) * nb;
    /* Only cells and borders are ever read: cell (i, j) reads (i-1, j-1), (i-1, j), (i, j-1),
     * which are cells or the borders R[0, s] (row 0) and R[s, 0] (row s of diagonal s). So each
     * diagonal needs just those two border rows set, not a full clear. */
    for (int64_t q = 0; q < nb; q++) rd[q] = 0; /* R[0, 0] */
    for (int s = 1; s <= t1 + t2; s++) {
        REAL *cur = rd + (int64_t)(keep ? s : s % 3) * width;
        for (int64_t q = 0; q < nb; q++) cur[q] = big; /* R[0, s] */
        if (s <= t1)
            for (int64_t q = 0; q < nb; q++) cur[(int64_t)s * nb + q] = big; /* R[s, 0] */
        if (s == 1) continue;
        const int lo = s - t2 > 1 ? s - t2 : 1, hi = t1 < s - 1 ? t1 : s - 1;
        const REAL *p1 = rd + (int64_t)(keep ? s - 1 : (s - 1) % 3) * width;
        const REAL *p2 = rd + (int64_t)(keep ? s - 2 : (s - 2) % 3) * width;
        for (int i = lo; i <= hi; i++) {
            const REAL *xi = xt + (int64_t)(i - 1) * d * nb;
            const REAL *yj = yr + (int64_t)(t2 - (s - i)) * d * nb;
            const REAL *a = p2 + (int64_t)(i - 1) * nb; /* R[i-1, j-1] */
            const REAL *b = p1 + (int64_t)(i - 1) * nb; /* R[i-1, j] */
            const REAL *c = p1 + (int64_t)i * nb;       /* R[i, j-1] */
            REAL *o = cur + (int64_t)i * nb;
            SFX(frame_cost)(xi, yj, d, nb, cost);
            /* softmin: the smallest of the three contributes exp(0) = 1, so two exponentials
             * of the middle and the largest suffice */
#pragma omp simd
            for (int64_t q = 0; q < nb; q++) {
                REAL lo_ab = a[q] < b[q] ? a[q] : b[q], hi_ab = a[q] < b[q] ? b[q] : a[q];
                REAL m = lo_ab < c[q] ? lo_ab : c[q];
                REAL top = hi_ab < c[q] ? c[q] : hi_ab;
                REAL mid_c = hi_ab < c[q] ? hi_ab : c[q];
                REAL mid = lo_ab < mid_c ? mid_c : lo_ab;
                o[q] = cost[q] * inv_gamma + m - log(1 + exp(m - mid) + exp(m - top));
            }
        }
    }
    const REAL *last = rd + (int64_t)(keep ? t1 + t2 : (t1 + t2) % 3) * width + (int64_t)t1 * nb;
    for (int64_t q = 0; q < nb; q++) out[q] = last[q];
}

/* Expected alignment E (Cuturi and Blondel, Algorithm 2), accumulated straight into the
 * gradients: grad_x (T1, d, B) and grad_yr (T2, d, B), both zeroed by the caller.
 * work: 4 buffers of (T1 + 2, B) holding E and S = R - D / gamma on the next two diagonals;
 * cost: scratch of B values. */
static void SFX(backward)(const REAL *xt, const REAL *yr, int t1, int t2, int d, int64_t nb,
                          REAL inv_gamma, const REAL *rd, REAL *grad_x, REAL *grad_yr, REAL *work,
                          REAL *cost)
{
    const int64_t width = (int64_t)(t1 + 1) * nb, wide = (int64_t)(t1 + 2) * nb;
    REAL *e_buf[2] = {work, work + wide}, *s_buf[2] = {work + 2 * wide, work + 3 * wide};
    for (int64_t k = 0; k < 4 * wide; k++) work[k] = 0;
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
            const REAL *r = rd + (int64_t)s * width + (int64_t)i * nb;
            const REAL *e_down = e1 + (int64_t)(i + 1) * nb, *s_down = s1 + (int64_t)(i + 1) * nb;
            const REAL *e_right = e1 + (int64_t)i * nb, *s_right = s1 + (int64_t)i * nb;
            const REAL *e_diag = e2 + (int64_t)(i + 1) * nb, *s_diag = s2 + (int64_t)(i + 1) * nb;
            const REAL *xi = xt + (int64_t)(i - 1) * d * nb;
            const REAL *yj = yr + (int64_t)(t2 - (s - i)) * d * nb;
            REAL *gx = grad_x + (int64_t)(i - 1) * d * nb;
            REAL *gy = grad_yr + (int64_t)(t2 - (s - i)) * d * nb;
            REAL *out_e = e2 + (int64_t)i * nb, *out_s = s2 + (int64_t)i * nb;
            if (first) {
                for (int64_t q = 0; q < nb; q++) out_e[q] = 1;
            } else {
                /* each weight is exp(S[successor] - R[i, j]) <= 1; unused slots hold E = 0 */
#pragma omp simd
                for (int64_t q = 0; q < nb; q++) {
                    REAL w1 = s_down[q] - r[q], w2 = s_right[q] - r[q], w3 = s_diag[q] - r[q];
                    w1 = w1 < 0 ? w1 : 0;
                    w2 = w2 < 0 ? w2 : 0;
                    w3 = w3 < 0 ? w3 : 0;
                    out_e[q] = e_down[q] * exp(w1) + e_right[q] * exp(w2) + e_diag[q] * exp(w3);
                }
            }
            /* one pass over the features: the frame cost (for S of this cell) and the gradient */
            for (int64_t q = 0; q < nb; q++) cost[q] = 0;
            for (int k = 0; k < d; k++) {
                const REAL *xk = xi + k * nb, *yk = yj + k * nb;
                REAL *gxk = gx + k * nb, *gyk = gy + k * nb;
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
