/* The spatial GRU's walk in C, for inference on the CPU (scrnn_lite/fast/native.py builds and
 * loads it). The same Eq. 17-20 as scrnn_lite.fast.walk.flat_walk, in float and double. */
#include <math.h>
#include <stdint.h>

#define REAL float
#define EXP expf
#define WALK scrnn_walk_f32
#include "walk_impl.h"
#undef REAL
#undef EXP
#undef WALK

#define REAL double
#define EXP exp
#define WALK scrnn_walk_f64
#include "walk_impl.h"
