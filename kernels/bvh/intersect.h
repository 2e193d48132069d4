/*
 * Rays against triangles, spheres and the BVH: the closest hit, and an
 * any-hit test for shadow rays. The traversal keeps a fixed stack, so its
 * memory per work-item does not depend on the scene.
 */
#ifndef IBPT_BVH_INTERSECT_H
#define IBPT_BVH_INTERSECT_H

#include "../util/math.h"
#include "../util/scene_view.h"
#include "../texture/texture.h"

/* The vector forms of the leaf and node tests: in kernels built for a CPU
 * device (device.c passes -DIBPT_CPU_SIMD), unless IBPT_NO_CPU_SIMD (in
 * $IBPT_KERNEL_DEFINES) asks for the GPUs' form there, to test it. */
#if defined(IBPT_KERNEL_CODE) && defined(IBPT_CPU_SIMD) && !defined(IBPT_NO_CPU_SIMD)
#define BVH_SIMD 1
#endif

/* The compiler and the validation make sure no tree needs more. */
#define BVH_STACK_SIZE ((int)IBPT_BVH_STACK)

typedef struct {
  vec3 o, d; /* d need not be unit length for the tests, it is in the kernels */
} ray_t;

typedef struct {
  float t;
  ibpt_u32 prim; /* primitive reference, IBPT_NO_INDEX for a miss */
  float u, v;    /* barycentrics of v1 and v2 for a triangle */
} hit_t;

/* Moller-Trumbore on v0 and the edges e1, e2; accepts hits with tmin < t
 * < *tmax and lowers *tmax.
 * The barycentric tests compare against the determinant, so the division
 * happens only for triangles that are hit. */
IBPT_DEVICE int intersect_tri(vec3 v0, vec3 e1, vec3 e2, ray_t r, float tmin, float *tmax,
                              float *bu, float *bv) {
  vec3 p = v3_cross(r.d, e2);
  float det = v3_dot(e1, p);
  if (det == 0.0f) return 0;
  float sgn = det > 0.0f ? 1.0f : -1.0f, adet = det * sgn;
  vec3 s = v3_sub(r.o, v0);
  float u = v3_dot(s, p) * sgn;
  if (u < 0.0f || u > adet) return 0;
  vec3 q = v3_cross(s, e1);
  float v = v3_dot(r.d, q) * sgn;
  if (v < 0.0f || u + v > adet) return 0;
  float t = v3_dot(e2, q) * sgn;
  if (!(t > tmin * adet && t < *tmax * adet)) return 0;
  float inv = 1.0f / adet;
  *tmax = t * inv;
  *bu = u * inv;
  *bv = v * inv;
  return 1;
}

/* intersect_tri on a triangle of the blob. */
IBPT_DEVICE int intersect_triangle(IBPT_GLOBAL const ibpt_triangle_t *tri, ray_t r,
                                   float tmin, float *tmax, float *bu, float *bv) {
  return intersect_tri(v3_gload(tri->v0), v3_gload(tri->e1), v3_gload(tri->e2), r, tmin, tmax, bu,
                       bv);
}

/* Ray-sphere, with the discriminant computed as r^2 - |f - (f.d)d|^2 to
 * keep precision for distant origins (Haines et al., Ray Tracing Gems 7). */
IBPT_DEVICE int intersect_sphere(IBPT_GLOBAL const ibpt_sphere_t *sp, ray_t r, float tmin,
                                 float *tmax) {
  vec3 c = v3_gload(sp->center);
  float a = v3_dot(r.d, r.d);
  vec3 f = v3_sub(r.o, c);
  float b = -v3_dot(f, r.d);
  vec3 l = v3_madd(f, r.d, b / a);
  float rr = sp->radius * sp->radius;
  float disc = a * (rr - v3_dot(l, l));
  if (disc < 0.0f) return 0;
  float sq = ibpt_sqrt(disc);
  float qq = b + (b >= 0.0f ? sq : -sq);
  float t0 = v3_dot(f, f) - rr;
  float ta = qq / a;
  float tb = qq != 0.0f ? t0 / qq : ta;
  float tn = ibpt_fmin(ta, tb), tf = ibpt_fmax(ta, tb);
  float t = tn > tmin ? tn : tf;
  if (!(t > tmin && t < *tmax)) return 0;
  *tmax = t;
  return 1;
}

/* Plain comparisons: the slab values are never NaN (safe_inv never
 * returns inf), so the IEEE min/max with their NaN handling are not needed. */
IBPT_DEVICE float bvh_min(float a, float b) { return a < b ? a : b; }
IBPT_DEVICE float bvh_max(float a, float b) { return a > b ? a : b; }

IBPT_DEVICE float safe_inv(float x) {
  return ibpt_fabs(x) > 1e-30f ? 1.0f / x : (x >= 0.0f ? 1e30f : -1e30f);
}

#ifdef IBPT_KERNEL_CODE
/* Slab tests of a node's four child boxes as float4: lane i is set when
 * box i is entered before it is left (widened by a few ulps so that rays
 * grazing a flat box are not lost), *t_enter its entry distance. Six
 * 16-byte loads: the node section is 16-byte aligned in every blob
 * (scene/compile.c lays it out so, ibpt_scene_validate rejects any
 * other), and a node is 128 bytes, so each float4 is aligned. vload4 on
 * the float arrays (alignment 4) became four scalar loads on GPUs. */
IBPT_DEVICE int4 box4_slabs(IBPT_GLOBAL const ibpt_bvh_node_t *n, vec3 o, vec3 inv_d, float tmin,
                            float tmax, float4 *t_enter) {
  IBPT_GLOBAL const float4 *q = (IBPT_GLOBAL const float4 *)n;
  float4 tx1 = (q[0] - o.x) * inv_d.x, tx2 = (q[3] - o.x) * inv_d.x;
  float4 ty1 = (q[1] - o.y) * inv_d.y, ty2 = (q[4] - o.y) * inv_d.y;
  float4 tz1 = (q[2] - o.z) * inv_d.z, tz2 = (q[5] - o.z) * inv_d.z;
  float4 t0 = max(max(min(tx1, tx2), min(ty1, ty2)), max(min(tz1, tz2), (float4)(tmin)));
  float4 t1 = min(min(max(tx1, tx2), max(ty1, ty2)), min(max(tz1, tz2), (float4)(tmax)));
  *t_enter = t0;
  return t0 <= t1 * 1.00000024f;
}
#endif

/* Slab tests of a node's four child boxes; t[i] is the entry distance of
 * box i, or 3e38 for a miss. On the device the four run as float4 (SIMD
 * on CPUs, one instruction stream on GPUs); the host loops. */
IBPT_DEVICE void intersect_box4(IBPT_GLOBAL const ibpt_bvh_node_t *n, vec3 o, vec3 inv_d, float tmin,
                                float tmax, float t[4]) {
#ifdef IBPT_KERNEL_CODE
  float4 t0;
  int4 ok = box4_slabs(n, o, inv_d, tmin, tmax, &t0);
  vstore4(select((float4)(3.0e38f), t0, ok), 0, t);
#else
  for (int i = 0; i < 4; i++) {
    float tx1 = (n->bmin_x[i] - o.x) * inv_d.x, tx2 = (n->bmax_x[i] - o.x) * inv_d.x;
    float ty1 = (n->bmin_y[i] - o.y) * inv_d.y, ty2 = (n->bmax_y[i] - o.y) * inv_d.y;
    float tz1 = (n->bmin_z[i] - o.z) * inv_d.z, tz2 = (n->bmax_z[i] - o.z) * inv_d.z;
    float t0 = bvh_max(bvh_max(bvh_min(tx1, tx2), bvh_min(ty1, ty2)), bvh_max(bvh_min(tz1, tz2), tmin));
    float t1 = bvh_min(bvh_min(bvh_max(tx1, tx2), bvh_max(ty1, ty2)), bvh_min(bvh_max(tz1, tz2), tmax));
    t[i] = t0 <= t1 * 1.00000024f ? t0 : 3.0e38f;
  }
#endif
}

/* A node's child references and counts, as two 16-byte loads on the
 * device (aligned as in intersect_box4). */
IBPT_DEVICE void node_links(IBPT_GLOBAL const ibpt_bvh_node_t *n, ibpt_u32 child[4],
                            ibpt_u32 count[4]) {
#ifdef IBPT_KERNEL_CODE
  vstore4(((IBPT_GLOBAL const uint4 *)n)[6], 0, child);
  vstore4(((IBPT_GLOBAL const uint4 *)n)[7], 0, count);
#else
  for (int i = 0; i < 4; i++) {
    child[i] = n->child[i];
    count[i] = n->count[i];
  }
#endif
}

#ifdef BVH_SIMD
/*
 * Moller-Trumbore, as intersect_triangle, on the four lanes of a leaf
 * packet at once: ok[i] is 1 when lane i's triangle is hit with tmin < t
 * < tmax (empty and sphere lanes have zero edges: det 0, no hit); then
 * t[i], u[i], v[i] are its distance and barycentrics. The lanes run as
 * float4 from ten aligned 16-byte loads (the leaf section is 16-byte
 * aligned and a packet is 160 bytes): in kernels built for a CPU only
 * (IBPT_CPU_SIMD, device/device.c). Returns 1 when any lane was hit.
 */
IBPT_DEVICE int intersect_tri4(IBPT_GLOBAL const ibpt_bvh_leaf_t *lf, ray_t r, float tmin,
                               float tmax, int ok[4], float t[4], float u[4], float v[4]) {
  IBPT_GLOBAL const float4 *q = (IBPT_GLOBAL const float4 *)lf;
  float4 e1x = q[3], e1y = q[4], e1z = q[5], e2x = q[6], e2y = q[7], e2z = q[8];
  float4 px = r.d.y * e2z - r.d.z * e2y;
  float4 py = r.d.z * e2x - r.d.x * e2z;
  float4 pz = r.d.x * e2y - r.d.y * e2x;
  float4 det = e1x * px + e1y * py + e1z * pz;
  float4 sgn = select((float4)(-1.0f), (float4)(1.0f), det > 0.0f);
  float4 adet = det * sgn;
  float4 sx = r.o.x - q[0], sy = r.o.y - q[1], sz = r.o.z - q[2];
  float4 uu = (sx * px + sy * py + sz * pz) * sgn;
  float4 qx = sy * e1z - sz * e1y;
  float4 qy = sz * e1x - sx * e1z;
  float4 qz = sx * e1y - sy * e1x;
  float4 vv = (r.d.x * qx + r.d.y * qy + r.d.z * qz) * sgn;
  float4 tt = (e2x * qx + e2y * qy + e2z * qz) * sgn;
  int4 hit = (det != 0.0f) & (uu >= 0.0f) & (uu <= adet) & (vv >= 0.0f) & (uu + vv <= adet) &
             (tt > tmin * adet) & (tt < tmax * adet);
  if (!any(hit)) return 0;
  float4 inv = 1.0f / adet;
  vstore4(-hit, 0, ok);
  vstore4(tt * inv, 0, t);
  vstore4(uu * inv, 0, u);
  vstore4(vv * inv, 0, v);
  return 1;
}

/* 1 when a lane of the packet holds a sphere (empty lanes, IBPT_NO_INDEX,
 * have the sphere bit too). */
IBPT_DEVICE int leaf_has_sphere(IBPT_GLOBAL const ibpt_bvh_leaf_t *lf) {
  uint4 pr = ((IBPT_GLOBAL const uint4 *)lf)[9];
  return any(((pr & IBPT_PRIM_SPHERE_BIT) != 0u) & (pr != IBPT_NO_INDEX));
}
#endif

/*
 * Tests the `count` primitives of the leaf whose packets begin at `first`
 * and lowers hit->t to the closest hit; returns 1 when any was hit. The
 * lanes are accepted in order, each only below the closest so far (as a
 * loop over the primitives would), so ties go to the first.
 */
IBPT_DEVICE int intersect_leaf(const scene_t *sc, ray_t r, float tmin, ibpt_u32 first, ibpt_u32 count,
                               int any_hit, hit_t *hit) {
  int got_any = 0;
  for (ibpt_u32 k = 0; k * IBPT_LEAF_LANES < count; k++) {
    IBPT_GLOBAL const ibpt_bvh_leaf_t *lf = &scene_leaves(sc)[first + k];
#ifdef BVH_SIMD
    int ok[4];
    float t[4], u[4], v[4];
    int tris = intersect_tri4(lf, r, tmin, hit->t, ok, t, u, v);
    int spheres = sc->h->num_spheres > 0 && leaf_has_sphere(lf);
    if (!tris && !spheres) continue;
#endif
    ibpt_u32 lanes = count - k * IBPT_LEAF_LANES;
    if (lanes > IBPT_LEAF_LANES) lanes = IBPT_LEAF_LANES;
    for (ibpt_u32 i = 0; i < lanes; i++) {
      ibpt_u32 ref = lf->prim[i];
      int got;
      float bu = 0.0f, bv = 0.0f;
      if (ref & IBPT_PRIM_SPHERE_BIT) {
        got = intersect_sphere(&scene_spheres(sc)[ref & ~IBPT_PRIM_SPHERE_BIT], r, tmin, &hit->t);
      } else {
        float th = hit->t;
#ifdef BVH_SIMD
        got = tris && ok[i] && t[i] < th;
        if (got) {
          th = t[i];
          bu = u[i];
          bv = v[i];
        }
#else
        /* One lane at a time, with early outs: GPUs and the host. */
        got = intersect_tri(v3(lf->v0x[i], lf->v0y[i], lf->v0z[i]), v3(lf->e1x[i], lf->e1y[i], lf->e1z[i]),
                            v3(lf->e2x[i], lf->e2y[i], lf->e2z[i]), r, tmin, &th, &bu, &bv);
#endif
        /* Alpha cut-outs: a hit the material cuts away does not count. */
        got = got && (!sc->cutouts || tex_hit_kept(sc, ref, bu, bv));
        if (got) hit->t = th;
      }
      if (got) {
        hit->prim = ref;
        hit->u = bu;
        hit->v = bv;
        got_any = 1;
        if (any_hit) return 1;
      }
    }
  }
  return got_any;
}

/* Index of the lowest set bit of x (x != 0). */
IBPT_DEVICE int bvh_lowest_bit(ibpt_u32 x) {
#ifdef IBPT_KERNEL_CODE
  return 31 - (int)clz(x & (0u - x));
#else
  return __builtin_ctz(x);
#endif
}

/*
 * One node of the traversal: the slab tests of its four boxes (as
 * intersect_box4) and its links. Returns the bits (1 << slot) of the
 * interior children whose box the ray enters before tmax, *leaf_bits
 * those of the leaves; t[i], child[i] and count[i] are slot i's entry
 * distance and links (meaningful for the slots with a bit). On CPU
 * devices (IBPT_CPU_SIMD) the masks are float4 and uint4 comparisons, so
 * that no branch depends on which boxes were hit; GPUs and the host test
 * the slots one by one (fewer registers per work-item).
 */
IBPT_DEVICE ibpt_u32 intersect_node(IBPT_GLOBAL const ibpt_bvh_node_t *n, vec3 o, vec3 inv_d,
                                    float tmin, float tmax, float t[4], ibpt_u32 child[4],
                                    ibpt_u32 count[4], ibpt_u32 *leaf_bits) {
#ifdef BVH_SIMD
  float4 t0;
  int4 ok = box4_slabs(n, o, inv_d, tmin, tmax, &t0);
  uint4 ch = ((IBPT_GLOBAL const uint4 *)n)[6], cn = ((IBPT_GLOBAL const uint4 *)n)[7];
  /* Empty slots (inverted boxes) are told by their link. */
  int4 hit = ok & (t0 <= tmax) & (ch != IBPT_NO_INDEX);
  int4 bits = hit & (int4)(1, 2, 4, 8);
  int4 lbits = bits & (cn != 0u);
  vstore4(t0, 0, t);
  vstore4(ch, 0, child);
  vstore4(cn, 0, count);
  ibpt_u32 all = (ibpt_u32)(bits.x | bits.y | bits.z | bits.w);
  *leaf_bits = (ibpt_u32)(lbits.x | lbits.y | lbits.z | lbits.w);
  return all & ~*leaf_bits;
#else
  intersect_box4(n, o, inv_d, tmin, tmax, t);
  node_links(n, child, count);
  ibpt_u32 inner = 0, leaves = 0;
  for (int i = 0; i < 4; i++) {
    if (child[i] == IBPT_NO_INDEX || t[i] > 1e38f || t[i] > tmax) continue;
    if (count[i] > 0)
      leaves |= 1u << i;
    else
      inner |= 1u << i;
  }
  *leaf_bits = leaves;
  return inner;
#endif
}

/*
 * Traverses the 4-wide BVH for the closest hit with tmin < t < tmax
 * (any_hit 0), or for any hit at all (any_hit 1, for shadow rays).
 * Returns 1 on a hit. Leaves are tested when their parent is; of the
 * interior children hit, the nearest is visited next and the others wait
 * on the stack with their entry distances (skipped once beyond the hit).
 * A leaf's primitives lie in leaf packets (ibpt_bvh_leaf_t), four tested
 * at once on CPUs.
 */
IBPT_DEVICE int scene_intersect(const scene_t *sc, ray_t r, float tmin, float tmax, int any_hit,
                                hit_t *hit) {
  vec3 inv_d = v3(safe_inv(r.d.x), safe_inv(r.d.y), safe_inv(r.d.z));
  ibpt_u32 stack[BVH_STACK_SIZE];
  float stack_t[BVH_STACK_SIZE];
  int sp = 0;
  ibpt_u32 node = 0;
  hit->prim = IBPT_NO_INDEX;
  hit->t = tmax;
  hit->u = hit->v = 0.0f;
  for (;;) {
    float t[4];
    ibpt_u32 child[4], count[4], leaves;
    ibpt_u32 inner = intersect_node(&scene_nodes(sc)[node], r.o, inv_d, tmin, hit->t, t, child,
                                    count, &leaves);
    /* Leaves first, each only while it begins before the closest hit. */
    while (leaves) {
      int i = bvh_lowest_bit(leaves);
      leaves &= leaves - 1u;
      if (t[i] <= hit->t && intersect_leaf(sc, r, tmin, child[i], count[i], any_hit, hit) && any_hit)
        return 1;
    }
    ibpt_u32 kid[4];
    float kt[4];
    int nk = 0;
    while (inner) {
      int i = bvh_lowest_bit(inner);
      inner &= inner - 1u;
      if (t[i] > hit->t) continue;
      /* Insert by entry distance, nearest first. */
      int j = nk++;
      while (j > 0 && kt[j - 1] > t[i]) {
        kt[j] = kt[j - 1];
        kid[j] = kid[j - 1];
        j--;
      }
      kt[j] = t[i];
      kid[j] = child[i];
    }
    if (nk > 0) {
      /* The farther ones wait, farthest deepest. */
      for (int j = nk - 1; j >= 1; j--) {
        if (sp < BVH_STACK_SIZE) {
          stack_t[sp] = kt[j];
          stack[sp++] = kid[j];
        }
      }
      node = kid[0];
      continue;
    }
    /* Pop, skipping nodes that begin beyond the closest hit so far. */
    for (;;) {
      if (sp == 0) return hit->prim != IBPT_NO_INDEX;
      --sp;
      if (stack_t[sp] <= hit->t) break;
    }
    node = stack[sp];
  }
}

#endif
