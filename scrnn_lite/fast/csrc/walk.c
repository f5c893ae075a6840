/* The spatial GRU's walk in C (scrnn_lite/fast/native.py builds and loads it): the same
 * Eq. 17-20 as scrnn_lite.fast.walk.flat_walk, in float and double; for inference on its
 * own (walk_impl.h), for training on PyTorch's BLAS (train_impl.h); and the encoder's
 * SA-GRU on the same BLAS (encoder_impl.h). */
#include <math.h>
#include <stdint.h>
#include <string.h>

/* exp(x) = 2^k p(r), x = k ln 2 + r, |r| <= ln(2) / 2, p a Taylor polynomial: no call and no
 * branch, so that the loops around it vectorise (a call to the libm exp does not). The
 * double's degree 12 leaves a relative error of about 1e-16 (r^13 / 13!), the float's degree
 * 7 about 1e-8. 2^k is built in the exponent bits: adding 1.5 * 2^52 to x / ln 2 rounds it
 * and leaves k in the low bits (the float: 1.5 * 2^23). x is clamped to the finite range:
 * a sigmoid or tanh of it is then exact to rounding at either end. */
static inline double exp_poly_f64(double x)
{
    x = x < -700.0 ? -700.0 : (x > 700.0 ? 700.0 : x);
    const double shift = 6755399441055744.0; /* 1.5 * 2^52 */
    double t = x * 1.4426950408889634 + shift;
    double k = t - shift;
    double r = (x - k * 6.93147180369123816490e-01) - k * 1.90821492927058770002e-10;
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
    uint64_t bits;
    memcpy(&bits, &t, sizeof bits);
    bits = (bits << 52) + ((uint64_t)1023 << 52); /* (k + 1023) << 52: the double 2^k */
    double scale;
    memcpy(&scale, &bits, sizeof scale);
    return p * scale;
}

static inline float exp_poly_f32(float x)
{
    x = x < -87.0f ? -87.0f : (x > 87.0f ? 87.0f : x);
    const float shift = 12582912.0f; /* 1.5 * 2^23 */
    float t = x * 1.44269504f + shift;
    float k = t - shift;
    float r = (x - k * 0.693145752f) - k * 1.42860677e-06f;
    float p = 1.0f / 5040.0f;
    p = p * r + 1.0f / 720.0f;
    p = p * r + 1.0f / 120.0f;
    p = p * r + 1.0f / 24.0f;
    p = p * r + 1.0f / 6.0f;
    p = p * r + 0.5f;
    p = p * r + 1.0f;
    p = p * r + 1.0f;
    uint32_t bits;
    memcpy(&bits, &t, sizeof bits);
    bits = (bits << 23) + ((uint32_t)127 << 23);
    float scale;
    memcpy(&scale, &bits, sizeof scale);
    return p * scale;
}

#define REAL float
#define EXP expf
#define WALK scrnn_walk_f32
#include "walk_impl.h"
#define SIGMOID(x) (1.0f / (1.0f + exp_poly_f32(-(x))))
#define TANH(x) (1.0f - 2.0f / (exp_poly_f32(2.0f * (x)) + 1.0f))
#define FORWARD scrnn_train_forward_f32
#define BACKWARD scrnn_train_backward_f32
#include "train_impl.h"
#define EXP_POLY exp_poly_f32
#define ENC_FORWARD scrnn_encoder_forward_f32
#define ENC_BACKWARD scrnn_encoder_backward_f32
#include "encoder_impl.h"
#undef EXP_POLY
#undef ENC_FORWARD
#undef ENC_BACKWARD
#undef REAL
#undef EXP
#undef WALK
#undef SIGMOID
#undef TANH
#undef FORWARD
#undef BACKWARD

#define REAL double
#define EXP exp
#define WALK scrnn_walk_f64
#include "walk_impl.h"
#define SIGMOID(x) (1.0 / (1.0 + exp_poly_f64(-(x))))
#define TANH(x) (1.0 - 2.0 / (exp_poly_f64(2.0 * (x)) + 1.0))
#define FORWARD scrnn_train_forward_f64
#define BACKWARD scrnn_train_backward_f64
#include "train_impl.h"
#define EXP_POLY exp_poly_f64
#define ENC_FORWARD scrnn_encoder_forward_f64
#define ENC_BACKWARD scrnn_encoder_backward_f64
#include "encoder_impl.h"
