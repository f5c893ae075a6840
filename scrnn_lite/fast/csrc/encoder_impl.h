/* SC-RNN's encoder (the tied SA-GRU with its skeleton attention, Eq. 5-11, over the
 * observed frames) for the fast model: one call runs the forward pass of all S steps, one
 * the sequential part of the backward pass. Included by walk.c with REAL, EXP_POLY, XW,
 * GEMM_T, ENC_FORWARD and ENC_BACKWARD defined (XW and GEMM_T from train_impl.h).
 *
 * The same function as scrnn_lite.fast.model.FastSCRNN._encode (the tests hold the two to
 * 1e-12 in float64). Per step t, h = h_t (h_0 = 0):
 *   gq = h W_state^T = [W_zh h; W_rh h; 2 U_eh h]                  [B, 2H + A]
 *   s = sigma(gq_q + keys2), beta = s w_e2, alpha = softmax(beta / tau) over the T frames
 *   h_a = scale sum_t alpha_t F_t (scale = 1/T under "mean_T"), ga = h_a W_a^T  [B, G]
 *   [z, r] = sigma(gx_zr + gq_zr + ga_zr), c = tanh(gx_c + (r h) W_ch^T (+ ga_c))
 *   h_{t+1} = h + z (c - h)
 * (G = 2H, or 3H when the context enters the candidate too.)
 *
 * Shapes (row-major, contiguous): gx [B, S, 3H], keys2 [B, T, A], F [B, T, d],
 * W_state [2H + A, H], W_a [G, d], W_ch [H, H], w_e2 [A].
 * Kept for the backward pass: hs [S + 1, B, H], Sg [S or 1, B, T, A] (all steps only when
 * keep_all), alpha [S, B, T], h_a [S, B, d], ZR [S, B, 2H], Cc [S, B, H], RH [S, B, H].
 * Scratch: gq [B, 2H + A], ga [B, G]. */

#define JOIN_(a, b) a##_##b
#define JOIN(a, b) JOIN_(a, b)
#define GEMM_T JOIN(GEMM, REAL)
#define XW JOIN(rowmajor_xw, REAL)

typedef struct {
    int64_t B, S, T, H, A, d, G;
    REAL inv_tau, scale;
} JOIN(enc_dims, REAL);

static void JOIN(enc_attention, REAL)(const JOIN(enc_dims, REAL) *D, const REAL *q,
                                      const REAL *keys2, const REAL *F, const REAL *w_e2,
                                      REAL *Sg, REAL *alpha, REAL *h_a)
{
    /* one sequence: q [A], keys2 [T, A], F [T, d] -> Sg [T, A], alpha [T], h_a [d] */
    const int64_t T = D->T, A = D->A, d = D->d;
    REAL top = -INFINITY;
    for (int64_t t = 0; t < T; t++) {
        REAL beta = 0;
        REAL *s = Sg + t * A;
        const REAL *k = keys2 + t * A;
        for (int64_t a = 0; a < A; a++) s[a] = 1 / (1 + EXP_POLY(-(q[a] + k[a])));
        for (int64_t a = 0; a < A; a++) beta += s[a] * w_e2[a];
        alpha[t] = beta * D->inv_tau;
        top = alpha[t] > top ? alpha[t] : top;
    }
    REAL total = 0;
    for (int64_t t = 0; t < T; t++) {
        alpha[t] = EXP_POLY(alpha[t] - top);
        total += alpha[t];
    }
    for (int64_t t = 0; t < T; t++) alpha[t] /= total;
    for (int64_t j = 0; j < d; j++) h_a[j] = 0;
    for (int64_t t = 0; t < T; t++) {
        const REAL w = alpha[t] * D->scale;
        for (int64_t j = 0; j < d; j++) h_a[j] += w * F[t * d + j];
    }
}

void ENC_FORWARD(int64_t B, int64_t S, int64_t T, int64_t H, int64_t A, int64_t d, int64_t G,
                 REAL inv_tau, REAL scale, int64_t keep_all, const REAL *gx, const REAL *keys2,
                 const REAL *F, const REAL *W_state, const REAL *W_a, const REAL *W_ch,
                 const REAL *w_e2, void *gemm_fn, REAL *gq, REAL *ga, REAL *hs, REAL *Sg,
                 REAL *alpha, REAL *h_a, REAL *ZR, REAL *Cc, REAL *RH)
{
    GEMM_T gemm = (GEMM_T)gemm_fn;
    const JOIN(enc_dims, REAL) D = {B, S, T, H, A, d, G, inv_tau, scale};
    const int64_t H2 = 2 * H, Q = 2 * H + A;
    for (int64_t i = 0; i < B * H; i++) hs[i] = 0;
    for (int64_t t = 0; t < S; t++) {
        const REAL *h = hs + t * B * H;
        REAL *h_next = hs + (t + 1) * B * H, *zr = ZR + t * B * H2, *c = Cc + t * B * H;
        REAL *rh = RH + t * B * H, *ha = h_a + t * B * d, *al = alpha + t * B * T;
        REAL *sg = Sg + (keep_all ? t : 0) * B * T * A;
        XW(gemm, 1, (int)B, (int)H, (int)Q, h, W_state, 0, gq);  /* gq = h W_state^T */
        for (int64_t b = 0; b < B; b++)
            JOIN(enc_attention, REAL)(&D, gq + b * Q + H2, keys2 + b * T * A, F + b * T * d,
                                      w_e2, sg + b * T * A, al + b * T, ha + b * d);
        XW(gemm, 1, (int)B, (int)d, (int)G, ha, W_a, 0, ga);  /* ga = h_a W_a^T */
        for (int64_t b = 0; b < B; b++) {
            const REAL *x = gx + (b * S + t) * 3 * H, *g = gq + b * Q, *o = ga + b * G;
            REAL *zb = zr + b * H2, *rb = rh + b * H;
            const REAL *hb = h + b * H;
            for (int64_t j = 0; j < H2; j++) zb[j] = 1 / (1 + EXP_POLY(-(x[j] + g[j] + o[j])));
            for (int64_t j = 0; j < H; j++) rb[j] = zb[H + j] * hb[j];
        }
        XW(gemm, 1, (int)B, (int)H, (int)H, rh, W_ch, 0, c);  /* (r h) W_ch^T */
        for (int64_t b = 0; b < B; b++) {
            const REAL *x = gx + (b * S + t) * 3 * H + H2;
            const REAL *zb = zr + b * H2, *hb = h + b * H;
            REAL *cb = c + b * H, *nb = h_next + b * H;
            /* the context's candidate terms exist only when G = 3H: a separate loop, so
             * that no load of them is ever issued (past the buffer) when they do not */
            if (G > H2)
                for (int64_t j = 0; j < H; j++) cb[j] += ga[b * G + H2 + j];
            for (int64_t j = 0; j < H; j++) {
                const REAL u = cb[j] + x[j];
                cb[j] = 1 - 2 / (EXP_POLY(2 * u) + 1);  /* tanh */
                nb[j] = hb[j] + zb[j] * (cb[j] - hb[j]);
            }
        }
    }
}

/* The backward pass, from g_h [B, H] (the gradient of h_S). Writes d_gx [B, S, 3H],
 * d_keys2 [B, T, A], d_F [B, T, d] (the attention's part), d_w_e2 [A], and, for the
 * caller's weight gradients, D_gq [S, B, 2H + A], D_ga [S, B, G], D_c [S, B, H] (the
 * gradients of gq, ga and the candidate's pre-activation). Scratch: g, g_next, drh [B, H],
 * dha [B, d], dal [T]. Needs the forward pass's Sg for every step (keep_all). */
void ENC_BACKWARD(int64_t B, int64_t S, int64_t T, int64_t H, int64_t A, int64_t d,
                  int64_t G, REAL inv_tau, REAL scale, const REAL *keys2, const REAL *F,
                  const REAL *W_state, const REAL *W_a, const REAL *W_ch, const REAL *w_e2,
                  const REAL *hs, const REAL *Sg, const REAL *alpha, const REAL *ZR,
                  const REAL *Cc, const REAL *g_h, void *gemm_fn, REAL *g, REAL *g_next,
                  REAL *drh, REAL *dha, REAL *dal, REAL *d_gx, REAL *d_keys2, REAL *d_F,
                  REAL *d_w_e2, REAL *D_gq, REAL *D_ga, REAL *D_c)
{
    GEMM_T gemm = (GEMM_T)gemm_fn;
    (void)keys2;
    const int64_t H2 = 2 * H, Q = 2 * H + A;
    memcpy(g, g_h, B * H * sizeof(REAL));
    for (int64_t i = 0; i < B * T * A; i++) d_keys2[i] = 0;
    for (int64_t i = 0; i < B * T * d; i++) d_F[i] = 0;
    for (int64_t a = 0; a < A; a++) d_w_e2[a] = 0;
    for (int64_t t = S - 1; t >= 0; t--) {
        const REAL *h = hs + t * B * H, *zr = ZR + t * B * H2, *c = Cc + t * B * H;
        const REAL *sg = Sg + t * B * T * A, *al = alpha + t * B * T;
        REAL *dgq = D_gq + t * B * Q, *dga = D_ga + t * B * G, *dc = D_c + t * B * H;
        for (int64_t b = 0; b < B; b++) {  /* dc = g z (1 - c^2); g (1 - z) goes on to h_t */
            const REAL *gb = g + b * H, *zb = zr + b * H2, *cb = c + b * H;
            REAL *dcb = dc + b * H, *nb = g_next + b * H;
            REAL *dx = d_gx + (b * S + t) * 3 * H + H2;
            for (int64_t j = 0; j < H; j++) {
                dcb[j] = gb[j] * zb[j] * (1 - cb[j] * cb[j]);
                dx[j] = dcb[j];
                nb[j] = gb[j] * (1 - zb[j]);
            }
        }
        XW(gemm, 0, (int)B, (int)H, (int)H, dc, W_ch, 0, drh);  /* d(r h) = dc W_ch */
        for (int64_t b = 0; b < B; b++) {
            const REAL *gb = g + b * H, *zb = zr + b * H2, *rb = zr + b * H2 + H;
            const REAL *cb = c + b * H, *hb = h + b * H, *db = drh + b * H;
            REAL *nb = g_next + b * H, *q = dgq + b * Q, *o = dga + b * G;
            REAL *dx = d_gx + (b * S + t) * 3 * H;
            for (int64_t j = 0; j < H; j++) {
                const REAL dz = gb[j] * (cb[j] - hb[j]) * zb[j] * (1 - zb[j]);
                const REAL dr = db[j] * hb[j] * rb[j] * (1 - rb[j]);
                nb[j] += db[j] * rb[j];
                dx[j] = q[j] = o[j] = dz;
                dx[H + j] = q[H + j] = o[H + j] = dr;
            }
            if (G > H2)
                for (int64_t j = 0; j < H; j++) o[H2 + j] = dc[b * H + j];
        }
        XW(gemm, 0, (int)B, (int)G, (int)d, dga, W_a, 0, dha);  /* dh_a = dga W_a */
        for (int64_t b = 0; b < B; b++) {
            const REAL *ab = al + b * T, *Fb = F + b * T * d, *db = dha + b * d;
            const REAL *sb = sg + b * T * A;
            REAL *dFb = d_F + b * T * d, *dkb = d_keys2 + b * T * A, *q = dgq + b * Q + H2;
            REAL weighted = 0;
            for (int64_t u = 0; u < T; u++) {  /* d alpha_u = scale F_u . dh_a */
                REAL s = 0;
                for (int64_t j = 0; j < d; j++) s += Fb[u * d + j] * db[j];
                dal[u] = scale * s;
                weighted += ab[u] * dal[u];
                const REAL w = scale * ab[u];
                for (int64_t j = 0; j < d; j++) dFb[u * d + j] += w * db[j];
            }
            for (int64_t a = 0; a < A; a++) q[a] = 0;
            for (int64_t u = 0; u < T; u++) {
                const REAL dbeta = ab[u] * (dal[u] - weighted) * inv_tau;  /* softmax */
                const REAL *s = sb + u * A;
                REAL *dk = dkb + u * A;
                for (int64_t a = 0; a < A; a++) {
                    const REAL du = dbeta * w_e2[a] * s[a] * (1 - s[a]);
                    d_w_e2[a] += dbeta * s[a];
                    q[a] += du;
                    dk[a] += du;
                }
            }
        }
        XW(gemm, 0, (int)B, (int)Q, (int)H, dgq, W_state, 1, g_next);  /* + dgq W_state */
        REAL *tmp = g;
        g = g_next;
        g_next = tmp;
    }
}

#undef GEMM_T
#undef XW
#undef JOIN
#undef JOIN_
