/* The spatial GRU's walk for training (Eq. 17-20, the shared "flatten" reading): one call
 * runs the forward pass of a whole walk, one call the backward pass of its state chain.
 * Included by walk.c with REAL, SIGMOID, TANH, FORWARD and BACKWARD defined.
 *
 * The products go to the BLAS that PyTorch itself uses (``gemm``, a Fortran ?gemm_ that
 * scrnn_lite/fast/native_train.py finds in PyTorch's library), so they cost what torch.addmm costs;
 * what this saves is the operator calls around them: six a step forward and eight backward
 * in PyTorch, each a dispatch and a pass over memory, here one fused loop each.
 *
 * Shapes (row-major, contiguous); S steps, B sequences, K joints, state size n:
 *   pre_zr [B, K, 2n], pre_c [B, K, n]  the walk's inputs per joint (all but the Q terms)
 *   Q0 [B, n], W_q [n, 2n] = [W_zq; W_rq]^T, W_c [n, n] = W_cq^T, order [S]
 *   states [S, B, n], ZR [S, B, 2n] = sigma(a_s) = [Z_s, R_s], C [S, B, n]
 * The backward pass takes g_states [S, B, n] (the gradient of every state) and writes
 *   d_a [S, B, 2n], d_c [S, B, n]  the gradients of the gates' pre-activations
 *   g_Q0 [B, n]                    the gradient of Q0
 * (the weight gradients are one large product over all steps, done by the caller). */
#define JOIN_(a, b) a##_##b
#define JOIN(a, b) JOIN_(a, b)

typedef void (*JOIN(GEMM, REAL))(const char *transa, const char *transb, const int *m,
                                 const int *n, const int *k, const REAL *alpha, const REAL *A,
                                 const int *lda, const REAL *B, const int *ldb,
                                 const REAL *beta, REAL *C, const int *ldc);

/* out = alpha * op(A) X + beta * out in row-major terms, for a row-major X [rows, k] and
 * a row-major weight W: out [rows, m] = X [rows, k] @ W [k, m] (transposed = 0), or
 * X [rows, k] @ W^T for W [m, k] (transposed = 1). Column-major BLAS sees every row-major
 * matrix transposed, hence W first. */
static inline void JOIN(rowmajor_xw, REAL)(JOIN(GEMM, REAL) gemm, int transposed, int rows,
                                           int k, int m, const REAL *X, const REAL *W,
                                           REAL beta, REAL *out)
{
    const REAL one = 1;
    const int ldw = transposed ? k : m;
    gemm(transposed ? "T" : "N", "N", &m, &rows, &k, &one, W, &ldw, X, &k, &beta, out, &m);
}

int FORWARD(int64_t B, int64_t K, int64_t n, int64_t S, const int64_t *order,
            const REAL *pre_zr, const REAL *pre_c, const REAL *Q0, const REAL *W_q,
            const REAL *W_c, void *gemm_fn, REAL *rq, REAL *states, REAL *ZR, REAL *C)
{
    JOIN(GEMM, REAL) gemm = (JOIN(GEMM, REAL))gemm_fn;
    for (int64_t s = 0; s < S; s++)
        if (order[s] < 0 || order[s] >= K) return 1;  /* a joint that does not exist */
    const int64_t n2 = 2 * n;
    for (int64_t s = 0; s < S; s++) {
        const REAL *Q = s ? states + (s - 1) * B * n : Q0;
        REAL *zr = ZR + s * B * n2, *c = C + s * B * n, *out = states + s * B * n;
        for (int64_t b = 0; b < B; b++) {  /* this step's joint: the terms to add to */
            const int64_t row = b * K + order[s];
            for (int64_t j = 0; j < n2; j++) zr[b * n2 + j] = pre_zr[row * n2 + j];
            for (int64_t j = 0; j < n; j++) c[b * n + j] = pre_c[row * n + j];
        }
        JOIN(rowmajor_xw, REAL)(gemm, 0, B, n, n2, Q, W_q, 1, zr);  /* a_s = pre + Q W_q */
        for (int64_t i = 0; i < B * n2; i++) zr[i] = SIGMOID(zr[i]);
        for (int64_t b = 0; b < B; b++)
            for (int64_t j = 0; j < n; j++) rq[b * n + j] = zr[b * n2 + n + j] * Q[b * n + j];
        JOIN(rowmajor_xw, REAL)(gemm, 0, B, n, n, rq, W_c, 1, c);  /* pre_c + (R Q) W_c */
        for (int64_t i = 0; i < B * n; i++) c[i] = TANH(c[i]);
        for (int64_t b = 0; b < B; b++)
            for (int64_t j = 0; j < n; j++) {
                const int64_t i = b * n + j;
                out[i] = Q[i] + zr[b * n2 + j] * (c[i] - Q[i]);  /* Q + Z (C - Q) */
            }
    }
    return 0;
}

/* The backward pass of FORWARD's state chain (the formulas of scrnn_lite/fast/walk.py):
 *   g = total gradient of Q_s,  dc = g Z (1 - C^2),  d(RQ) = dc W_c^T,
 *   da = [g (C - Q_{s-1}) Z (1 - Z),  d(RQ) Q_{s-1} R (1 - R)],
 *   dQ_{s-1} = g (1 - Z) + d(RQ) R + da W_q^T.
 * g and g_next are [B, n] scratch; drq [B, n] too. */
void BACKWARD(int64_t B, int64_t n, int64_t S, const REAL *Q0, const REAL *W_q,
              const REAL *W_c, const REAL *states, const REAL *ZR, const REAL *C,
              const REAL *g_states, void *gemm_fn, REAL *g, REAL *g_next, REAL *drq,
              REAL *d_a, REAL *d_c, REAL *g_Q0)
{
    JOIN(GEMM, REAL) gemm = (JOIN(GEMM, REAL))gemm_fn;
    const int64_t n2 = 2 * n;
    for (int64_t i = 0; i < B * n; i++) g[i] = 0;
    for (int64_t s = S - 1; s >= 0; s--) {
        const REAL *Q = s ? states + (s - 1) * B * n : Q0;
        const REAL *zr = ZR + s * B * n2, *c = C + s * B * n, *g_out = g_states + s * B * n;
        REAL *da = d_a + s * B * n2, *dc = d_c + s * B * n;
        for (int64_t b = 0; b < B; b++) {  /* one row at a time, its own pointers */
            REAL *gb = g + b * n, *dcb = dc + b * n, *dzb = da + b * n2;
            const REAL *zb = zr + b * n2, *cb = c + b * n;
            const REAL *qb = Q + b * n, *ob = g_out + b * n;
#pragma GCC ivdep
            for (int64_t j = 0; j < n; j++) {
                const REAL gj = gb[j] + ob[j], z = zb[j];
                gb[j] = gj;
                dcb[j] = gj * z * (1 - cb[j] * cb[j]);
                dzb[j] = gj * (cb[j] - qb[j]) * z * (1 - z);
            }
        }
        /* d(RQ) = dc W_c^T: W_c is [n, n] = W_cq^T, so this is dc times its transpose */
        JOIN(rowmajor_xw, REAL)(gemm, 1, B, n, n, dc, W_c, 0, drq);
        for (int64_t b = 0; b < B; b++) {
            REAL *drb = da + b * n2 + n, *nb = g_next + b * n;
            const REAL *zb = zr + b * n2, *rb = zr + b * n2 + n;
            const REAL *gb = g + b * n, *db = drq + b * n, *qb = Q + b * n;
#pragma GCC ivdep
            for (int64_t j = 0; j < n; j++) {
                drb[j] = db[j] * qb[j] * rb[j] * (1 - rb[j]);
                nb[j] = gb[j] * (1 - zb[j]) + db[j] * rb[j];
            }
        }
        JOIN(rowmajor_xw, REAL)(gemm, 1, B, n2, n, da, W_q, 1, g_next);  /* + da W_q^T */
        REAL *t = g; g = g_next; g_next = t;
    }
    for (int64_t i = 0; i < B * n; i++) g_Q0[i] = g[i];
}

#undef JOIN
#undef JOIN_
