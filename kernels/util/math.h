/*
 * A three-float vector that has the same size on every device and on the
 * host (OpenCL's float3 is 16 bytes), with the few operations the kernels
 * need.
 */
#ifndef IBPT_UTIL_MATH_H
#define IBPT_UTIL_MATH_H

#include "../shared/compat.h"

typedef struct {
  float x, y, z;
} vec3;

IBPT_DEVICE vec3 v3(float x, float y, float z) {
  vec3 r;
  r.x = x;
  r.y = y;
  r.z = z;
  return r;
}
IBPT_DEVICE vec3 v3_load(const float *p) { return v3(p[0], p[1], p[2]); }
IBPT_DEVICE vec3 v3_gload(IBPT_GLOBAL const float *p) {
  return v3(p[0], p[1], p[2]);
}
IBPT_DEVICE vec3 v3_splat(float s) { return v3(s, s, s); }
IBPT_DEVICE vec3 v3_add(vec3 a, vec3 b) { return v3(a.x + b.x, a.y + b.y, a.z + b.z); }
IBPT_DEVICE vec3 v3_sub(vec3 a, vec3 b) { return v3(a.x - b.x, a.y - b.y, a.z - b.z); }
IBPT_DEVICE vec3 v3_mul(vec3 a, vec3 b) { return v3(a.x * b.x, a.y * b.y, a.z * b.z); }
IBPT_DEVICE vec3 v3_scale(vec3 a, float s) { return v3(a.x * s, a.y * s, a.z * s); }
IBPT_DEVICE vec3 v3_neg(vec3 a) { return v3(-a.x, -a.y, -a.z); }
IBPT_DEVICE vec3 v3_madd(vec3 a, vec3 b, float s) {
  return v3(a.x + b.x * s, a.y + b.y * s, a.z + b.z * s);
}
IBPT_DEVICE float v3_dot(vec3 a, vec3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
IBPT_DEVICE vec3 v3_cross(vec3 a, vec3 b) {
  return v3(a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x);
}
IBPT_DEVICE float v3_length(vec3 a) { return ibpt_sqrt(v3_dot(a, a)); }
IBPT_DEVICE vec3 v3_normalize(vec3 a) {
  float l = v3_length(a);
  return l > 0.0f ? v3_scale(a, 1.0f / l) : a;
}
IBPT_DEVICE float v3_max_component(vec3 a) { return ibpt_fmax(a.x, ibpt_fmax(a.y, a.z)); }
IBPT_DEVICE int v3_is_black(vec3 a) { return a.x == 0.0f && a.y == 0.0f && a.z == 0.0f; }
IBPT_DEVICE float v3_luminance(vec3 a) {
  return 0.2126f * a.x + 0.7152f * a.y + 0.0722f * a.z;
}
IBPT_DEVICE float v3_component(vec3 a, int i) { return i == 0 ? a.x : (i == 1 ? a.y : a.z); }

/* An orthonormal frame around a unit normal (Duff et al. 2017). */
typedef struct {
  vec3 t, b, n;
} frame_t;

IBPT_DEVICE frame_t frame_from_normal(vec3 n) {
  float sign = n.z >= 0.0f ? 1.0f : -1.0f;
  float a = -1.0f / (sign + n.z);
  float b = n.x * n.y * a;
  frame_t f;
  f.t = v3(1.0f + sign * n.x * n.x * a, sign * b, -sign * n.x);
  f.b = v3(b, sign + n.y * n.y * a, -n.y);
  f.n = n;
  return f;
}
IBPT_DEVICE vec3 frame_to_local(frame_t f, vec3 v) {
  return v3(v3_dot(v, f.t), v3_dot(v, f.b), v3_dot(v, f.n));
}
IBPT_DEVICE vec3 frame_to_world(frame_t f, vec3 v) {
  return v3_add(v3_add(v3_scale(f.t, v.x), v3_scale(f.b, v.y)), v3_scale(f.n, v.z));
}

#endif
