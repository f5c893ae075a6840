/* One spatial-GRU walk (Eq. 17-20; the shared "flatten" reading, or a column-wise reading's
 * last column, where n = 3), written once for any REAL.
 * Included by walk.c with REAL, EXP and WALK defined.
 *
 * Shapes (row-major, contiguous):
 *   pre_zr [B, K, 2n]  everything but the Q terms of the Z and R gates, per joint
 *   pre_c  [B, K, n]   the same for the candidate
 *   Q0     [B, n]      the state before the first step
 *   W_q    [n, 2n]     [W_zq; W_rq]^T
 *   W_c    [n, n]      W_cq^T
 *   order  [S]         the joint visited at each step (0-based)
 *   work   [3n]        scratch
 *   states [S, B, n]   out: Q_1 .. Q_S
 * Returns 0, or 1 (and computes nothing) when order names a joint outside 0..K-1.
 *
 * Per step, with k = order[s]:
 *   [Z, R] = sigma(pre_zr[k] + Q W_q),  C = tanh(pre_c[k] + (R * Q) W_c),
 *   Q' = Q + Z (C - Q).
 * The products run over rows of W (contiguous memory), which the compiler vectorises.
 */
#define JOIN_(a, b) a##_##b
#define JOIN(a, b) JOIN_(a, b)
#define AFFINE JOIN(affine, WALK)
#define BLOCK 32

/* y[0:m] = b[0:m] + sum_i x[i] W[i, 0:m] for W [k, m] row-major. Each block of BLOCK
 * outputs is summed in registers over all i (one load of W per multiply-add, no store),
 * the rest row by row. The order of the sums is the same either way: b, then i = 0..k-1. */
static inline void AFFINE(int64_t k, int64_t m, const REAL *x, const REAL *W, const REAL *b,
                          REAL *y)
{
    int64_t j0 = 0;
    for (; j0 + BLOCK <= m; j0 += BLOCK) {
        REAL acc[BLOCK];
        for (int j = 0; j < BLOCK; j++) acc[j] = b[j0 + j];
        for (int64_t i = 0; i < k; i++) {
            const REAL q = x[i];
            const REAL *w = W + i * m + j0;
            for (int j = 0; j < BLOCK; j++) acc[j] += q * w[j];
        }
        for (int j = 0; j < BLOCK; j++) y[j0 + j] = acc[j];
    }
    for (int64_t j = j0; j < m; j++) y[j] = b[j];
    for (int64_t i = 0; i < k && j0 < m; i++) {
        const REAL q = x[i];
        const REAL *w = W + i * m;
        for (int64_t j = j0; j < m; j++) y[j] += q * w[j];
    }
}

int WALK(int64_t B, int64_t K, int64_t n, int64_t S, const int64_t *order,
         const REAL *pre_zr, const REAL *pre_c, const REAL *Q0, const REAL *W_q,
         const REAL *W_c, REAL *work, REAL *states)
{
    for (int64_t s = 0; s < S; s++)
        if (order[s] < 0 || order[s] >= K) return 1;  /* a joint that does not exist */
    REAL *zr = work;          /* [2n]  Z then R */
    REAL *rq = work + 2 * n;  /* [n]   R * Q; C reuses the Z/R buffer's R half */
    for (int64_t b = 0; b < B; b++) {
        const REAL *Q = Q0 + b * n;
        for (int64_t s = 0; s < S; s++) {
            const REAL *a = pre_zr + (b * K + order[s]) * 2 * n;
            const REAL *c_in = pre_c + (b * K + order[s]) * n;
            REAL *out = states + (s * B + b) * n;

            AFFINE(n, 2 * n, Q, W_q, a, zr);
            for (int64_t j = 0; j < 2 * n; j++) zr[j] = 1 / (1 + EXP(-zr[j]));

            for (int64_t i = 0; i < n; i++) rq[i] = zr[n + i] * Q[i];
            REAL *c = zr + n;  /* R is no longer needed */
            AFFINE(n, n, rq, W_c, c_in, c);
            /* tanh(x) = 1 - 2 / (exp(2x) + 1): exact at +-inf, one exp per entry */
            for (int64_t j = 0; j < n; j++) c[j] = 1 - 2 / (EXP(2 * c[j]) + 1);

            for (int64_t j = 0; j < n; j++) out[j] = Q[j] + zr[j] * (c[j] - Q[j]);
            Q = out;
        }
    }
    return 0;
}

#undef AFFINE
#undef BLOCK
