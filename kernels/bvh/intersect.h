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

/* Index of the lowest set bit of x (x != 0). */
IBPT_DEVICE int bvh_lowest_bit(ibpt_u32 x) {
#ifdef IBPT_KERNEL_CODE
  return 31 - (int)clz(x & (0u - x));
#else
  return __builtin_ctz(x);
#endif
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

#ifdef BVH_SIMD
/* Starts bringing the cache line at p in (a hint; CPUs only, where the
 * OpenCL prefetch() of PoCL does nothing). */
#define BVH_PREFETCH(p) __builtin_prefetch((const void *)(size_t)(p))
#else
#define BVH_PREFETCH(p) ((void)(p))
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
 * packet at once: lane i of the mask returned is set when lane i's
 * triangle is hit with tmin < t < tmax (empty and sphere lanes have zero
 * edges: det 0, no hit); then lane i of *t, *u, *v is its distance and
 * barycentrics (left unset when no lane is hit). The lanes run as float4
 * from ten aligned 16-byte loads (the leaf section is 16-byte aligned
 * and a packet is 160 bytes): in kernels built for a CPU only
 * (IBPT_CPU_SIMD, device/device.c).
 */
IBPT_DEVICE int4 tri4_test(IBPT_GLOBAL const ibpt_bvh_leaf_t *lf, ray_t r, float tmin, float tmax,
                           float4 *t, float4 *u, float4 *v) {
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
  if (!any(hit)) return hit;
  float4 inv = 1.0f / adet;
  *t = tt * inv;
  *u = uu * inv;
  *v = vv * inv;
  /* The divided distance below tmax too, as intersect_tri's caller
   * compares it. */
  return hit & (*t < tmax);
}

/* tri4_test with the lanes stored: ok[i] 1 for a hit of lane i. Returns
 * 1 when any lane was hit. */
IBPT_DEVICE int intersect_tri4(IBPT_GLOBAL const ibpt_bvh_leaf_t *lf, ray_t r, float tmin,
                               float tmax, int ok[4], float t[4], float u[4], float v[4]) {
  float4 tt, uu, vv;
  int4 hit = tri4_test(lf, r, tmin, tmax, &tt, &uu, &vv);
  if (!any(hit)) return 0;
  vstore4(-hit, 0, ok);
  vstore4(tt, 0, t);
  vstore4(uu, 0, u);
  vstore4(vv, 0, v);
  return 1;
}

/* The bits (1 << lane) of an int4 mask's set lanes. */
IBPT_DEVICE ibpt_u32 mask4_bits(int4 m) {
  int4 b = m & (int4)(1, 2, 4, 8);
  return (ibpt_u32)(b.x | b.y | b.z | b.w);
}

/* 1 when a lane of the packet holds a sphere (empty lanes, IBPT_NO_INDEX,
 * have the sphere bit too). */
IBPT_DEVICE int leaf_has_sphere(IBPT_GLOBAL const ibpt_bvh_leaf_t *lf) {
  uint4 pr = ((IBPT_GLOBAL const uint4 *)lf)[9];
  return any(((pr & IBPT_PRIM_SPHERE_BIT) != 0u) & (pr != IBPT_NO_INDEX));
}
#endif

#ifdef BVH_SIMD
/*
 * intersect_leaf for a scene of triangles without cut-outs, on CPUs: each
 * packet's hits reduced as float4, the lane of the least distance (the
 * first of equal ones, as a loop over the lanes in order takes) below the
 * closest hit so far; for any_hit the first lane hit. Lanes beyond
 * `count` are left out whatever they hold.
 */
IBPT_DEVICE int leaf4_intersect(const scene_t *sc, ray_t r, float tmin, ibpt_u32 first,
                                ibpt_u32 count, int any_hit, hit_t *hit) {
  int got = 0;
  IBPT_GLOBAL const ibpt_bvh_leaf_t *lf = &scene_leaves(sc)[first];
  for (ibpt_u32 k = 0; k * IBPT_LEAF_LANES < count; k++, lf++) {
    float4 t, u, v;
    int4 m = tri4_test(lf, r, tmin, hit->t, &t, &u, &v) &
             ((int4)(0, 1, 2, 3) < (int4)((int)(count - k * IBPT_LEAF_LANES)));
    if (!any(m)) continue;
    ibpt_u32 lanes = mask4_bits(m);
    if (!any_hit) {
      float4 tm = select((float4)(3.4e38f), t, m);
      float best = min(min(tm.x, tm.y), min(tm.z, tm.w));
      lanes &= mask4_bits(tm == (float4)(best));
    }
    int i = bvh_lowest_bit(lanes);
    float ta[4], ua[4], va[4];
    vstore4(t, 0, ta);
    vstore4(u, 0, ua);
    vstore4(v, 0, va);
    hit->t = ta[i];
    hit->u = ua[i];
    hit->v = va[i];
    hit->prim = lf->prim[i];
    got = 1;
    if (any_hit) return 1;
  }
  return got;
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
#ifdef BVH_SIMD
  if (!sc->cutouts && sc->h->num_spheres == 0)
    return leaf4_intersect(sc, r, tmin, first, count, any_hit, hit);
#endif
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

/*
 * One node of the traversal: the slab tests of its four boxes (as
 * intersect_box4) and its links. Returns the bits (1 << slot) of the
 * interior children whose box the ray enters before tmax, *leaf_bits
 * those of the leaves; t[i], child[i] and count[i] are slot i's entry
 * distance and links (meaningful for the slots with a bit). GPUs and the
 * host test the slots one by one (fewer registers per work-item); CPU
 * devices (IBPT_CPU_SIMD) use node4_slabs and float4 masks instead.
 */
IBPT_DEVICE ibpt_u32 intersect_node(IBPT_GLOBAL const ibpt_bvh_node_t *n, vec3 o, vec3 inv_d,
                                    float tmin, float tmax, float t[4], ibpt_u32 child[4],
                                    ibpt_u32 count[4], ibpt_u32 *leaf_bits) {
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
}

/*
 * One 8-wide node of the traversal, as intersect_node: the slab tests of
 * its eight boxes and its links, the bits of the interior children
 * entered before tmax returned and those of the leaves in *leaf_bits. In
 * kernels the eight run as float8 (one AVX instruction per step on a
 * CPU: only CPU devices traverse this tree), on the host slot by slot
 * with the same floats.
 */
IBPT_DEVICE ibpt_u32 intersect_node8(IBPT_GLOBAL const ibpt_bvh_node8_t *n, vec3 o, vec3 inv_d,
                                     float tmin, float tmax, float t[8], ibpt_u32 child[8],
                                     ibpt_u32 count[8], ibpt_u32 *leaf_bits) {
#ifdef IBPT_KERNEL_CODE
  /* Eight 32-byte loads of boxes and links: the section starts on a
   * 64-byte line (scene/compile.c, ibpt_scene_validate) and a node is
   * 256 bytes. */
  IBPT_GLOBAL const float8 *q = (IBPT_GLOBAL const float8 *)n;
  float8 tx1 = (q[0] - o.x) * inv_d.x, tx2 = (q[3] - o.x) * inv_d.x;
  float8 ty1 = (q[1] - o.y) * inv_d.y, ty2 = (q[4] - o.y) * inv_d.y;
  float8 tz1 = (q[2] - o.z) * inv_d.z, tz2 = (q[5] - o.z) * inv_d.z;
  float8 t0 = max(max(min(tx1, tx2), min(ty1, ty2)), max(min(tz1, tz2), (float8)(tmin)));
  float8 t1 = min(min(max(tx1, tx2), max(ty1, ty2)), min(max(tz1, tz2), (float8)(tmax)));
  uint8 ch = ((IBPT_GLOBAL const uint8 *)n)[6], cn = ((IBPT_GLOBAL const uint8 *)n)[7];
  /* Empty slots (inverted boxes) are told by their link. */
  int8 hit = (t0 <= t1 * 1.00000024f) & (t0 <= tmax) & (ch != IBPT_NO_INDEX);
  int8 bits = hit & (int8)(1, 2, 4, 8, 16, 32, 64, 128);
  int8 lbits = bits & (cn != 0u);
  vstore8(t0, 0, t);
  vstore8(ch, 0, child);
  vstore8(cn, 0, count);
  int4 b4 = bits.lo | bits.hi, l4 = lbits.lo | lbits.hi;
  ibpt_u32 all = (ibpt_u32)(b4.x | b4.y | b4.z | b4.w);
  *leaf_bits = (ibpt_u32)(l4.x | l4.y | l4.z | l4.w);
  return all & ~*leaf_bits;
#else
  ibpt_u32 inner = 0, leaves = 0;
  for (int i = 0; i < 8; i++) {
    float tx1 = (n->bmin_x[i] - o.x) * inv_d.x, tx2 = (n->bmax_x[i] - o.x) * inv_d.x;
    float ty1 = (n->bmin_y[i] - o.y) * inv_d.y, ty2 = (n->bmax_y[i] - o.y) * inv_d.y;
    float tz1 = (n->bmin_z[i] - o.z) * inv_d.z, tz2 = (n->bmax_z[i] - o.z) * inv_d.z;
    float t0 = bvh_max(bvh_max(bvh_min(tx1, tx2), bvh_min(ty1, ty2)), bvh_max(bvh_min(tz1, tz2), tmin));
    float t1 = bvh_min(bvh_min(bvh_max(tx1, tx2), bvh_max(ty1, ty2)), bvh_min(bvh_max(tz1, tz2), tmax));
    t[i] = t0;
    child[i] = n->child[i];
    count[i] = n->count[i];
    if (child[i] == IBPT_NO_INDEX || !(t0 <= t1 * 1.00000024f) || t0 > tmax) continue;
    if (count[i] > 0)
      leaves |= 1u << i;
    else
      inner |= 1u << i;
  }
  *leaf_bits = leaves;
  return inner;
#endif
}

/* Inserts entry e of entry distance te into the nk entries kt/kid
 * sorted nearest first; returns the new count. */
IBPT_DEVICE int bvh_insert(float *kt, ibpt_u32 *kid, int nk, float te, ibpt_u32 e) {
  int j = nk;
  while (j > 0 && kt[j - 1] > te) {
    kt[j] = kt[j - 1];
    kid[j] = kid[j - 1];
    j--;
  }
  kt[j] = te;
  kid[j] = e;
  return nk + 1;
}

/* Slots of a node the traversal holds: GPUs only ever traverse the
 * 4-wide tree (their registers and stack stay as they were), CPU devices
 * and the host the 8-wide one too. */
#if defined(IBPT_KERNEL_CODE) && !defined(BVH_SIMD)
#define BVH_SLOTS 4
#define BVH_WIDE(wide) 0
#else
#define BVH_SLOTS 8
#define BVH_WIDE(wide) (wide)
#endif

/*
 * Traverses the BVH for the closest hit with tmin < t < tmax (any_hit
 * 0), or for any hit at all (any_hit 1, for shadow rays): the 4-wide
 * tree (wide 0) or the 8-wide one (wide 1, which the scene must have).
 * Returns 1 on a hit. Leaves are tested when their parent is; of the
 * interior children hit, the nearest is visited next and the others wait
 * on the stack with their entry distances (skipped once beyond the hit).
 * A leaf's primitives lie in leaf packets (ibpt_bvh_leaf_t), four tested
 * at once on CPUs. `wide` is a constant at every call (and on CPUs
 * any_hit too), so each use compiles to its own loop.
 */
IBPT_DEVICE_INLINE int bvh_traverse_on(const scene_t *sc, ray_t r, float tmin, float tmax,
                                       int any_hit, int wide, ibpt_u32 *stack, float *stack_t,
                                       int cap, hit_t *hit) {
  vec3 inv_d = v3(safe_inv(r.d.x), safe_inv(r.d.y), safe_inv(r.d.z));
  int sp = 0;
  ibpt_u32 node = 0;
  hit->prim = IBPT_NO_INDEX;
  hit->t = tmax;
  hit->u = hit->v = 0.0f;
  for (;;) {
    float t[BVH_SLOTS];
    ibpt_u32 child[BVH_SLOTS], count[BVH_SLOTS], leaves;
    ibpt_u32 inner = BVH_WIDE(wide) ? intersect_node8(&scene_nodes8(sc)[node], r.o, inv_d, tmin, hit->t, t,
                                            child, count, &leaves)
                          : intersect_node(&scene_nodes(sc)[node], r.o, inv_d, tmin, hit->t, t,
                                           child, count, &leaves);
#ifdef BVH_SIMD
    if (wide) {
      /* Every child's cache lines asked for before any is tested, so
       * that their misses overlap. */
      for (ibpt_u32 b = inner; b; b &= b - 1u) {
        IBPT_GLOBAL const unsigned char *c =
            (IBPT_GLOBAL const unsigned char *)&scene_nodes8(sc)[child[bvh_lowest_bit(b)]];
        BVH_PREFETCH(c);
        BVH_PREFETCH(c + 64);
        BVH_PREFETCH(c + 128);
        BVH_PREFETCH(c + 192);
      }
      for (ibpt_u32 b = leaves; b; b &= b - 1u) {
        int i = bvh_lowest_bit(b);
        IBPT_GLOBAL const unsigned char *c =
            (IBPT_GLOBAL const unsigned char *)&scene_leaves(sc)[child[i]];
        BVH_PREFETCH(c);
        BVH_PREFETCH(c + 64);
        BVH_PREFETCH(c + 128);
        BVH_PREFETCH(c + 159);
      }
    }
#endif
    /* Leaves first, each only while it begins before the closest hit. */
    while (leaves) {
      int i = bvh_lowest_bit(leaves);
      leaves &= leaves - 1u;
      if (t[i] <= hit->t && intersect_leaf(sc, r, tmin, child[i], count[i], any_hit, hit) && any_hit)
        return 1;
    }
    ibpt_u32 kid[BVH_SLOTS];
    float kt[BVH_SLOTS];
    int nk = 0;
    while (inner) {
      int i = bvh_lowest_bit(inner);
      inner &= inner - 1u;
      if (t[i] > hit->t) continue;
      nk = bvh_insert(kt, kid, nk, t[i], child[i]);
    }
    if (nk > 0) {
      /* The farther ones wait, farthest deepest. */
      for (int j = nk - 1; j >= 1; j--) {
        if (sp < cap) {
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

/* bvh_traverse_on with a stack of the tree's bound: IBPT_BVH_STACK
 * entries for the 4-wide tree, IBPT_BVH8_STACK for the 8-wide one. */
IBPT_DEVICE_INLINE int bvh_traverse(const scene_t *sc, ray_t r, float tmin, float tmax,
                                    int any_hit, int wide, hit_t *hit) {
  if (BVH_WIDE(wide)) {
    ibpt_u32 stack[IBPT_BVH8_STACK];
    float stack_t[IBPT_BVH8_STACK];
    return bvh_traverse_on(sc, r, tmin, tmax, any_hit, 1, stack, stack_t, (int)IBPT_BVH8_STACK, hit);
  }
  ibpt_u32 stack[BVH_STACK_SIZE];
  float stack_t[BVH_STACK_SIZE];
  return bvh_traverse_on(sc, r, tmin, tmax, any_hit, 0, stack, stack_t, BVH_STACK_SIZE, hit);
}

/* A stack entry of bvh_closest8 naming a leaf: its first packet (below
 * 2^25: the scene caps keep packets below 17 M) and count (1..8). */
#define BVH8_LEAF_BIT 0x80000000u
#define BVH8_LEAF_SHIFT 25

/*
 * The closest hit in the 8-wide tree (CPU devices), as bvh_traverse but
 * with a node's children, leaves and interior alike, visited nearest
 * first: the leaves before the nearest interior child are tested at
 * once, the rest wait on the stack (a leaf entry tagged BVH8_LEAF_BIT),
 * so a near hit culls the farther leaves as it culls farther nodes. The
 * compiler counts every child but the nearest of an 8-wide node as
 * stack (ibpt_bvh_collapse, ibpt_scene_validate), so the stack never
 * overflows. The kernels' form on CPUs; the host runs it for the tests.
 */
IBPT_DEVICE int bvh_closest8(const scene_t *sc, ray_t r, float tmin, float tmax, hit_t *hit) {
  vec3 inv_d = v3(safe_inv(r.d.x), safe_inv(r.d.y), safe_inv(r.d.z));
  ibpt_u32 stack[IBPT_BVH8_STACK];
  float stack_t[IBPT_BVH8_STACK];
  int sp = 0;
  ibpt_u32 node = 0;
  hit->prim = IBPT_NO_INDEX;
  hit->t = tmax;
  hit->u = hit->v = 0.0f;
  for (;;) {
    float t[8];
    ibpt_u32 child[8], count[8], leaves;
    ibpt_u32 all = intersect_node8(&scene_nodes8(sc)[node], r.o, inv_d, tmin, hit->t, t, child,
                                   count, &leaves);
    all |= leaves;
    /* Every child's cache lines asked for before any is tested, so that
     * their misses overlap; then all of them sorted by entry distance. */
    ibpt_u32 kid[8];
    float kt[8];
    int nk = 0;
    while (all) {
      int i = bvh_lowest_bit(all);
      all &= all - 1u;
      IBPT_GLOBAL const unsigned char *c;
      ibpt_u32 e = child[i];
      if (count[i] > 0) {
        c = (IBPT_GLOBAL const unsigned char *)&scene_leaves(sc)[child[i]];
        e = BVH8_LEAF_BIT | (count[i] << BVH8_LEAF_SHIFT) | child[i];
      } else {
        c = (IBPT_GLOBAL const unsigned char *)&scene_nodes8(sc)[child[i]];
        BVH_PREFETCH(c + 192);
      }
      BVH_PREFETCH(c);
      BVH_PREFETCH(c + 64);
      BVH_PREFETCH(c + 128);
      nk = bvh_insert(kt, kid, nk, t[i], e);
    }
    /* The nearest run of leaves now. */
    int k = 0;
    for (; k < nk && (kid[k] & BVH8_LEAF_BIT); k++)
      if (kt[k] <= hit->t)
        intersect_leaf(sc, r, tmin, kid[k] & ((1u << BVH8_LEAF_SHIFT) - 1u),
                       (kid[k] & ~BVH8_LEAF_BIT) >> BVH8_LEAF_SHIFT, 0, hit);
    if (k < nk) {
      /* The farther ones wait, farthest deepest. */
      for (int j = nk - 1; j > k; j--) {
        if (kt[j] > hit->t) continue;
        if (sp < (int)IBPT_BVH8_STACK) {
          stack_t[sp] = kt[j];
          stack[sp++] = kid[j];
        }
      }
      node = kid[k];
      continue;
    }
    /* Pop, skipping entries that begin beyond the closest hit so far and
     * testing the leaves popped. */
    for (;;) {
      if (sp == 0) return hit->prim != IBPT_NO_INDEX;
      --sp;
      if (stack_t[sp] > hit->t) continue;
      if (!(stack[sp] & BVH8_LEAF_BIT)) break;
      intersect_leaf(sc, r, tmin, stack[sp] & ((1u << BVH8_LEAF_SHIFT) - 1u),
                     (stack[sp] & ~BVH8_LEAF_BIT) >> BVH8_LEAF_SHIFT, 0, hit);
    }
    node = stack[sp];
  }
}

/*
 * The closest hit with tmin < t < tmax (any_hit 0), or any hit at all
 * (any_hit 1, for shadow rays), as bvh_traverse; returns 1 on a hit. CPU
 * devices (IBPT_CPU_SIMD) traverse the 8-wide tree where the scene has
 * one, GPUs and the host the 4-wide one ($IBPT_KERNEL_DEFINES
 * -DIBPT_NO_CPU_SIMD gives a CPU device the GPUs' form, to test it).
 */
IBPT_DEVICE int scene_intersect(const scene_t *sc, ray_t r, float tmin, float tmax, int any_hit,
                                hit_t *hit) {
#ifdef BVH_SIMD
  if (sc->h->num_nodes8 > 0)
    return any_hit ? bvh_traverse(sc, r, tmin, tmax, 1, 1, hit) : bvh_closest8(sc, r, tmin, tmax, hit);
#endif
  return bvh_traverse(sc, r, tmin, tmax, any_hit, 0, hit);
}

#endif
