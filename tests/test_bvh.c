/*
 * BVH builder and compiled-blob tests on the host: the tree covers every
 * primitive exactly once, every node bounds its subtree, host traversal
 * (the kernel's code compiled as C) agrees with brute force, and
 * ibpt_scene_validate() refuses corrupted blobs.
 */
#include <stdlib.h>

#include "bvh/intersect.h"
#include "scene_gen.h"
#include "test_util.h"

static int inside(const float *bmin, const float *bmax, const float *p) {
  for (int a = 0; a < 3; a++)
    if (p[a] < bmin[a] - 1e-6f || p[a] > bmax[a] + 1e-6f) return 0;
  return 1;
}

/* Checks the `count` references of the leaf whose packets begin at
 * `first`: in range, each seen once, inside the leaf's box, the packet's
 * lanes holding their triangles' own floats. */
static void check_leaf(const ibpt_scene_blob_view_t *v, uint32_t first, uint32_t count,
                       const float *bmin, const float *bmax, int *seen) {
  for (uint32_t k = 0; k < count; k++) {
    const ibpt_bvh_leaf_t *lf = &v->leaves[first + k / IBPT_LEAF_LANES];
    uint32_t ref = lf->prim[k % IBPT_LEAF_LANES];
    uint32_t slot = ref & IBPT_PRIM_SPHERE_BIT ? v->header->num_triangles + (ref & ~IBPT_PRIM_SPHERE_BIT) : ref;
    ASSERT(slot < v->header->num_triangles + v->header->num_spheres);
    ASSERT_EQ_INT(seen[slot], 0);
    seen[slot] = 1;
    if (ref & IBPT_PRIM_SPHERE_BIT) {
      const ibpt_sphere_t *s = &v->spheres[ref & ~IBPT_PRIM_SPHERE_BIT];
      float lo[3], hi[3];
      for (int a = 0; a < 3; a++) {
        lo[a] = s->center[a] - s->radius;
        hi[a] = s->center[a] + s->radius;
      }
      ASSERT(inside(bmin, bmax, lo) && inside(bmin, bmax, hi));
    } else {
      const ibpt_triangle_t *t = &v->triangles[ref];
      float p1[3], p2[3];
      for (int a = 0; a < 3; a++) {
        p1[a] = t->v0[a] + t->e1[a];
        p2[a] = t->v0[a] + t->e2[a];
      }
      /* The packet's lane holds the triangle's own floats. */
      uint32_t l = k % IBPT_LEAF_LANES;
      ASSERT(lf->v0x[l] == t->v0[0] && lf->v0y[l] == t->v0[1] && lf->v0z[l] == t->v0[2]);
      ASSERT(lf->e1x[l] == t->e1[0] && lf->e1y[l] == t->e1[1] && lf->e1z[l] == t->e1[2]);
      ASSERT(lf->e2x[l] == t->e2[0] && lf->e2y[l] == t->e2[1] && lf->e2z[l] == t->e2[2]);
      ASSERT(inside(bmin, bmax, t->v0));
      ASSERT(inside(bmin, bmax, p1) && inside(bmin, bmax, p2));
    }
  }
}

/* Recursively checks that every child box lies inside its parent's box
 * and bounds its primitives; marks each reference seen once. */
static void check_node(const ibpt_scene_blob_view_t *v, uint32_t ni, const float *pmin,
                       const float *pmax, int *seen, int depth) {
  const ibpt_bvh_node_t *n = &v->nodes[ni];
  ASSERT(depth <= 62);
  for (int i = 0; i < 4; i++) {
    if (n->child[i] == IBPT_NO_INDEX) continue;
    float bmin[3] = {n->bmin_x[i], n->bmin_y[i], n->bmin_z[i]};
    float bmax[3] = {n->bmax_x[i], n->bmax_y[i], n->bmax_z[i]};
    ASSERT(inside(pmin, pmax, bmin) && inside(pmin, pmax, bmax));
    if (n->count[i] == 0) {
      ASSERT(n->child[i] > ni);
      check_node(v, n->child[i], bmin, bmax, seen, depth + 1);
      continue;
    }
    check_leaf(v, n->child[i], n->count[i], bmin, bmax, seen);
  }
}

/* check_node for the 8-wide tree: boxes inside their parent's, every
 * leaf's references (in the packets the 4-wide tree checked) seen once. */
static void check_node8(const ibpt_scene_blob_view_t *v, uint32_t ni, const float *pmin,
                        const float *pmax, int *seen, int depth) {
  const ibpt_bvh_node8_t *n = &v->nodes8[ni];
  ASSERT(ni < v->header->num_nodes8 && depth <= 62);
  for (int i = 0; i < 8; i++) {
    if (n->child[i] == IBPT_NO_INDEX) {
      ASSERT_EQ_INT(n->count[i], 0);
      continue;
    }
    float bmin[3] = {n->bmin_x[i], n->bmin_y[i], n->bmin_z[i]};
    float bmax[3] = {n->bmax_x[i], n->bmax_y[i], n->bmax_z[i]};
    ASSERT(inside(pmin, pmax, bmin) && inside(pmin, pmax, bmax));
    if (n->count[i] == 0) {
      ASSERT(n->child[i] > ni);
      check_node8(v, n->child[i], bmin, bmax, seen, depth + 1);
      continue;
    }
    check_leaf(v, n->child[i], n->count[i], bmin, bmax, seen);
  }
}

static void test_tree_and_traversal(void) {
  ibpt_scene_desc_t d;
  ASSERT(gen_random_scene(&d, 3000, 200, 42) == 0);
  ibpt_buf_t blob;
  ibpt_diag_t diag = {{0}};
  ASSERT_EQ_INT(ibpt_scene_compile(&d, 0, 0, &blob, &diag), 0);
  ibpt_scene_desc_free(&d);
  ASSERT_EQ_INT(ibpt_scene_validate(blob.base, blob.len, &diag), 0);
  ibpt_scene_blob_view_t v;
  ibpt_scene_blob_view(blob.base, &v);
  uint32_t nprims = v.header->num_triangles + v.header->num_spheres;
  ASSERT_EQ_INT(nprims, 3200);
  /* Leaves fill their packets: fewer packets than primitives. */
  ASSERT(v.header->num_leaves > nprims / IBPT_LEAF_LANES && v.header->num_leaves < nprims);
  int *seen = calloc(nprims, sizeof(int));
  float big_lo[3] = {-1e30f, -1e30f, -1e30f}, big_hi[3] = {1e30f, 1e30f, 1e30f};
  check_node(&v, 0, big_lo, big_hi, seen, 0);
  for (uint32_t i = 0; i < nprims; i++) ASSERT_EQ_INT(seen[i], 1);
  free(seen);

  scene_t sc = scene_view((const unsigned char *)blob.base);
  uint64_t s = 7;
  int hits = 0;
  for (int i = 0; i < 20000; i++) {
    ray_t r;
    r.o = v3(4 * gen_float(&s) - 2, 4 * gen_float(&s) - 2, 4 * gen_float(&s) - 2);
    r.d = v3_normalize(v3(2 * gen_float(&s) - 1, 2 * gen_float(&s) - 1, 2 * gen_float(&s) - 1));
    hit_t h;
    float tb;
    uint32_t pb;
    int gb = gen_brute_force(&sc, r, 1e30f, &tb, &pb);
    int gh = scene_intersect(&sc, r, 0.0f, 1e30f, 0, &h);
    ASSERT_EQ_INT(gh, gb);
    if (gb) {
      hits++;
      ASSERT_NEAR(h.t, tb, 1e-5 * tb);
      if (h.prim != pb) ASSERT_NEAR(h.t, tb, 1e-6 * tb); /* a tie */
    }
  }
  printf("host traversal: %d of 20000 rays hit, all agree with brute force\n", hits);
  ASSERT(hits > 2000);

  /* The 8-wide tree (CPU devices'): every primitive once, every box inside
   * its parent's, fewer nodes; its traversal (the host form of the
   * kernels') agrees with brute force, closest and any hit. */
  ASSERT(v.header->num_nodes8 > 0 && v.header->num_nodes8 < v.header->num_nodes);
  seen = calloc(nprims, sizeof(int));
  check_node8(&v, 0, big_lo, big_hi, seen, 0);
  for (uint32_t i = 0; i < nprims; i++) ASSERT_EQ_INT(seen[i], 1);
  free(seen);
  int hits8 = 0, occluded8 = 0;
  for (int i = 0; i < 20000; i++) {
    ray_t r;
    r.o = v3(4 * gen_float(&s) - 2, 4 * gen_float(&s) - 2, 4 * gen_float(&s) - 2);
    r.d = v3_normalize(v3(2 * gen_float(&s) - 1, 2 * gen_float(&s) - 1, 2 * gen_float(&s) - 1));
    float tmax = i % 2 ? 1e30f : 2 * gen_float(&s);
    hit_t h;
    float tb;
    uint32_t pb;
    int gb = gen_brute_force(&sc, r, tmax, &tb, &pb);
    ASSERT_EQ_INT(bvh_closest8(&sc, r, 0.0f, tmax, &h), gb);
    if (gb) {
      ASSERT_NEAR(h.t, tb, 1e-5 * tb);
      if (h.prim != pb) ASSERT_NEAR(h.t, tb, 1e-6 * tb);
    }
    ASSERT_EQ_INT(bvh_traverse(&sc, r, 0.0f, tmax, 0, 1, &h), gb);
    if (gb) {
      hits8++;
      ASSERT_NEAR(h.t, tb, 1e-5 * tb);
      if (h.prim != pb) ASSERT_NEAR(h.t, tb, 1e-6 * tb); /* a tie */
    }
    ASSERT_EQ_INT(bvh_traverse(&sc, r, 0.0f, tmax, 1, 1, &h), gb);
    if (gb) ASSERT(h.t < tmax && h.prim != IBPT_NO_INDEX);
    occluded8 += gb;
  }
  printf("8-wide tree: %u nodes (4-wide %u), %d of 20000 rays hit, all agree with brute force\n",
         v.header->num_nodes8, v.header->num_nodes, hits8);
  ASSERT(hits8 > 2000 && occluded8 == hits8);
  free(blob.base);
}

/* Corrupting any of these fields must make validation fail. */
static void test_validate_rejects(void) {
  ibpt_scene_desc_t d;
  ASSERT(gen_random_scene(&d, 100, 10, 3) == 0);
  d.triangles[5].emissive = 1;
  d.triangles[5].emission[0] = 1;
  ibpt_buf_t blob;
  ibpt_diag_t diag = {{0}};
  ASSERT_EQ_INT(ibpt_scene_compile(&d, 0, 0, &blob, &diag), 0);
  ibpt_scene_desc_free(&d);
  ASSERT_EQ_INT(ibpt_scene_validate(blob.base, blob.len, &diag), 0);
  char *copy = aligned_alloc(16, (blob.len + 15) / 16 * 16);
  ibpt_scene_header_t *h = (ibpt_scene_header_t *)copy;
  struct {
    const char *what;
    size_t off;
    uint32_t value;
    const char *expect;
  } cases[] = {
      {"magic", offsetof(ibpt_scene_header_t, magic), 0x12345678u, "bad magic"},
      {"version", offsetof(ibpt_scene_header_t, version), 99u, "version 99"},
      {"total_size", offsetof(ibpt_scene_header_t, total_size), 17u, "header says"},
      {"num_materials", offsetof(ibpt_scene_header_t, num_materials), 0u, "0 materials"},
      {"num_triangles", offsetof(ibpt_scene_header_t, num_triangles), 0x7fffffffu, "caps"},
      {"num_leaves", offsetof(ibpt_scene_header_t, num_leaves), 0u, "leaf packets"},
      {"num_leaves short", offsetof(ibpt_scene_header_t, num_leaves), 5u, "leaf packets"},
      {"off_nodes misaligned", offsetof(ibpt_scene_header_t, off_nodes), 20u, "section"},
      {"off_lights past end", offsetof(ibpt_scene_header_t, off_lights), 0xfffffff0u, "section"},
      {"num_nodes", offsetof(ibpt_scene_header_t, num_nodes), 0u, "BVH nodes"},
      {"max_depth", offsetof(ibpt_scene_header_t, max_depth), 0u, "max_depth"},
      {"film width", offsetof(ibpt_scene_header_t, camera) + offsetof(ibpt_camera_t, width), 0u,
       "film"},
  };
  for (size_t i = 0; i < sizeof(cases) / sizeof(cases[0]); i++) {
    memcpy(copy, blob.base, blob.len);
    memcpy(copy + cases[i].off, &cases[i].value, 4);
    diag.msg[0] = 0;
    ASSERT_EQ_INT(ibpt_scene_validate(copy, blob.len, &diag), IBPT_EFORMAT);
    ASSERT_STR_CONTAINS(diag.msg, cases[i].expect);
  }
  /* Element-level corruption. */
  ibpt_scene_blob_view_t v;
  memcpy(copy, blob.base, blob.len);
  ibpt_scene_blob_view(copy, &v);
  ((ibpt_triangle_t *)v.triangles)[3].material = 7;
  ASSERT_EQ_INT(ibpt_scene_validate(copy, blob.len, &diag), IBPT_EFORMAT);
  ASSERT_STR_CONTAINS(diag.msg, "triangle 3");
  /* A packet's reference out of range, twice the same primitive, a gap
   * before a used lane, a lane whose floats are not its triangle's. */
  ibpt_bvh_leaf_t *lv = (ibpt_bvh_leaf_t *)v.leaves;
  uint32_t full = 0;
  while (full < v.header->num_leaves && lv[full].prim[1] == IBPT_NO_INDEX) full++;
  ASSERT(full < v.header->num_leaves);
  memcpy(copy, blob.base, blob.len);
  lv[0].prim[0] = 100000;
  ASSERT_EQ_INT(ibpt_scene_validate(copy, blob.len, &diag), IBPT_EFORMAT);
  ASSERT_STR_CONTAINS(diag.msg, "leaf packet 0");
  memcpy(copy, blob.base, blob.len);
  lv[full].prim[1] = lv[full].prim[0]; /* lane 1 a faithful copy of lane 0 */
  for (int f = 0; f < 9; f++) ((float *)&lv[full])[4 * f + 1] = ((float *)&lv[full])[4 * f];
  ASSERT_EQ_INT(ibpt_scene_validate(copy, blob.len, &diag), IBPT_EFORMAT);
  ASSERT_STR_CONTAINS(diag.msg, "leaf packet");
  memcpy(copy, blob.base, blob.len);
  lv[full].prim[0] = IBPT_NO_INDEX;
  ASSERT_EQ_INT(ibpt_scene_validate(copy, blob.len, &diag), IBPT_EFORMAT);
  ASSERT_STR_CONTAINS(diag.msg, "leaf packet");
  for (int f = 0; f < 9; f++) {
    memcpy(copy, blob.base, blob.len);
    uint32_t l = (lv[full].prim[0] & IBPT_PRIM_SPHERE_BIT) ? 1u : 0u;
    ((float *)&lv[full])[4 * f + l] += 0.25f;
    ASSERT_EQ_INT(ibpt_scene_validate(copy, blob.len, &diag), IBPT_EFORMAT);
    ASSERT_STR_CONTAINS(diag.msg, "leaf packet");
  }
  memcpy(copy, blob.base, blob.len);
  {
    ibpt_bvh_node_t *root = (ibpt_bvh_node_t *)v.nodes;
    int slot = 0;
    while (slot < 4 && root->count[slot] != 0) slot++;
    ASSERT(slot < 4); /* 110 primitives: the root has an interior child */
    root->child[slot] = 0; /* a cycle back to the root */
  }
  ASSERT_EQ_INT(ibpt_scene_validate(copy, blob.len, &diag), IBPT_EFORMAT);
  ASSERT_STR_CONTAINS(diag.msg, "BVH");
  memcpy(copy, blob.base, blob.len);
  ((ibpt_bvh_node_t *)v.nodes)[0].bmin_x[0] = NAN;
  ASSERT_EQ_INT(ibpt_scene_validate(copy, blob.len, &diag), IBPT_EFORMAT);
  /* The 8-wide tree's fields, as outside bytes: a cycle, a child out of
   * range, a NaN bound, a leaf naming a packet twice or past the end, a
   * leaf count its packets do not hold, an offset off its 64-byte line,
   * too many nodes. */
  ASSERT(v.header->num_nodes8 > 1);
  {
    const ibpt_bvh_node8_t *r8 = v.nodes8, *l8 = v.nodes8;
    int inner = 0, leaf = 0;
    while (inner < 8 && !(r8->child[inner] != IBPT_NO_INDEX && r8->count[inner] == 0)) inner++;
    ASSERT(inner < 8);
    /* A node with a leaf: the first after the root's interior child. */
    for (uint32_t k = 0; k < v.header->num_nodes8; k++, leaf = 0) {
      l8 = &v.nodes8[k];
      while (leaf < 8 && l8->count[leaf] == 0) leaf++;
      if (leaf < 8) break;
    }
    ASSERT(leaf < 8);
    size_t lo = (size_t)((const char *)l8 - (const char *)r8);
    struct {
      size_t off;
      uint32_t value;
      const char *expect;
    } c8[] = {
        {offsetof(ibpt_bvh_node8_t, child) + 4 * inner, 0u, "BVH8"},
        {offsetof(ibpt_bvh_node8_t, child) + 4 * inner, 1000000u, "BVH8"},
        {offsetof(ibpt_bvh_node8_t, bmin_y) + 4 * inner, 0x7fc00000u, "BVH8"},
        {lo + offsetof(ibpt_bvh_node8_t, child) + 4 * leaf, l8->child[leaf] ? l8->child[leaf] - 1 : 1, "leaf"},
        {lo + offsetof(ibpt_bvh_node8_t, child) + 4 * leaf, 0xfffffff0u, "BVH8 leaf"},
        {lo + offsetof(ibpt_bvh_node8_t, count) + 4 * leaf, l8->count[leaf] + 1, "leaf"},
        {offsetof(ibpt_bvh_node8_t, count) + 4 * inner, 3u, "leaf"},
    };
    for (size_t i = 0; i < sizeof(c8) / sizeof(c8[0]); i++) {
      memcpy(copy, blob.base, blob.len);
      memcpy((char *)v.nodes8 + c8[i].off, &c8[i].value, 4);
      diag.msg[0] = 0;
      ASSERT_EQ_INT(ibpt_scene_validate(copy, blob.len, &diag), IBPT_EFORMAT);
      ASSERT_STR_CONTAINS(diag.msg, c8[i].expect);
    }
    memcpy(copy, blob.base, blob.len);
    h->off_nodes8 += 16;
    ASSERT_EQ_INT(ibpt_scene_validate(copy, blob.len, &diag), IBPT_EFORMAT);
    ASSERT_STR_CONTAINS(diag.msg, "BVH8 nodes");
    memcpy(copy, blob.base, blob.len);
    h->num_nodes8 = 2 * (h->num_triangles + h->num_spheres) + 2;
    ASSERT_EQ_INT(ibpt_scene_validate(copy, blob.len, &diag), IBPT_EFORMAT);
    memcpy(copy, blob.base, blob.len);
    h->num_nodes8 -= 1; /* a node left out */
    ASSERT_EQ_INT(ibpt_scene_validate(copy, blob.len, &diag), IBPT_EFORMAT);
    ASSERT_STR_CONTAINS(diag.msg, "BVH8");
    /* No 8-wide tree at all is valid (CPU devices traverse the 4-wide). */
    memcpy(copy, blob.base, blob.len);
    h->num_nodes8 = 0;
    ASSERT_EQ_INT(ibpt_scene_validate(copy, blob.len, &diag), 0);
  }
  memcpy(copy, blob.base, blob.len);
  ((ibpt_light_t *)v.lights)[0].prim = 6;
  ASSERT_EQ_INT(ibpt_scene_validate(copy, blob.len, &diag), IBPT_EFORMAT);
  ASSERT_STR_CONTAINS(diag.msg, "light 0");
  memcpy(copy, blob.base, blob.len);
  ((ibpt_sphere_t *)v.spheres)[2].radius = -1;
  ASSERT_EQ_INT(ibpt_scene_validate(copy, blob.len, &diag), IBPT_EFORMAT);
  ASSERT_STR_CONTAINS(diag.msg, "sphere 2");
  /* Every truncation is refused without reading past the end. */
  for (size_t len = 0; len < blob.len; len += 1 + len / 3) {
    char *t = aligned_alloc(16, (len + 16) / 16 * 16);
    memcpy(t, blob.base, len);
    ASSERT(ibpt_scene_validate(t, len, &diag) != 0);
    free(t);
  }
  (void)h;
  free(copy);
  free(blob.base);
  printf("validate: every corruption refused\n");
}

/* A ray through the point origin + s edge_u + t edge_v of pbr-mis.json's
 * alpha-masked quad (mask.png: opaque for s < 1/2, cut away beyond), along
 * its normal: closest hit and shadow rays. */
static int leaf_ray(const scene_t *sc, float s, float t, int any_hit, ibpt_u32 *material) {
  vec3 o = v3(0.2f, 0.2f, 0.4f), eu = v3(0.6f, 0.0f, -0.2f), ev = v3(0.0f, 0.7f, 0.0f);
  vec3 p = v3_add(o, v3_add(v3_scale(eu, s), v3_scale(ev, t)));
  vec3 n = v3_normalize(v3_cross(eu, ev));
  ray_t r;
  r.o = v3_madd(p, n, 0.05f);
  r.d = v3_neg(n);
  hit_t h;
  int got = scene_intersect(sc, r, 0.0f, any_hit ? 0.1f : 3e38f, any_hit, &h);
  *material = got && !(h.prim & IBPT_PRIM_SPHERE_BIT) ? scene_triangles(sc)[h.prim].material : IBPT_NO_INDEX;
  return got;
}

static void test_alpha_cutouts(void) {
  char path[2048];
  snprintf(path, sizeof(path), "%s/scenes/pbr-mis.json", test_source_dir());
  ibpt_buf_t blob;
  ibpt_diag_t diag = {{0}};
  ASSERT_EQ_INT(ibpt_scene_load_blob(path, 0, 0, &blob, NULL, 0, &diag), 0);
  scene_t sc = scene_view((const unsigned char *)blob.base);
  ASSERT(sc.cutouts);
  ibpt_u32 leaf = IBPT_NO_INDEX, m;
  for (ibpt_u32 i = 0; i < sc.h->num_materials; i++)
    if (scene_materials(&sc)[i].type == IBPT_MAT_PBR && scene_pbr(&sc)[scene_materials(&sc)[i].pbr].alpha_mode == IBPT_ALPHA_MASK)
      leaf = i;
  ASSERT(leaf != IBPT_NO_INDEX);
  int kept = 0, cut = 0;
  for (int i = 0; i < 8; i++) {
    float t = (i + 0.5f) / 8;
    /* Texel centres of the opaque half, then of the cut half; bilinear
     * alpha is 1 up to s = 3/8 and 0 from s = 5/8. */
    ASSERT(leaf_ray(&sc, 0.2f, t, 0, &m) && m == leaf);
    ASSERT(leaf_ray(&sc, 0.8f, t, 0, &m) && m != leaf);
    ASSERT(leaf_ray(&sc, 0.2f, t, 1, &m));
    ASSERT(!leaf_ray(&sc, 0.8f, t, 1, &m));
    kept += 2;
    cut += 2;
  }
  /* Without the flag traversal ignores alpha: the cut half is hit. */
  sc.cutouts = 0;
  ASSERT(leaf_ray(&sc, 0.8f, 0.5f, 0, &m) && m == leaf);
  printf("alpha cut-outs: %d rays kept, %d passed through the cut half\n", kept, cut);
  free(blob.base);
}

/* Texel decoding and wrapping of kernels/texture/texture.h on the host:
 * half floats (normal, subnormal, largest), RGBE, the sRGB table, and the
 * three wrap modes for indices far outside the texture. */
static void test_texel_formats(void) {
  ASSERT(tex_half(0x3c00u) == 1.0f && tex_half(0xc000u) == -2.0f);
  ASSERT(tex_half(0x7bffu) == 65504.0f && tex_half(0x0001u) == 0x1p-24f);
  ASSERT_NEAR(tex_half(0x3555u), 1.0 / 3.0, 1e-4);
  ASSERT(!ibpt_isfinite(tex_half(0x7c00u)));
  /* Texels: RGBA8 sRGB, RGBA8 linear, RGBE, RGBA16F (1, 0.5, 0.25, 1). */
  _Alignas(16) unsigned char blob[sizeof(ibpt_scene_header_t) + 64];
  memset(blob, 0, sizeof(blob));
  ibpt_scene_header_t *h = (ibpt_scene_header_t *)blob;
  h->off_texels = sizeof(ibpt_scene_header_t);
  ibpt_u32 *w = (ibpt_u32 *)(blob + h->off_texels);
  w[0] = 0xff4080ffu;                 /* a 255, b 64, g 128, r 255 */
  w[1] = (129u << 24) | (32u << 16) | (64u << 8) | 128u;
  w[2] = 0x38003c00u;                 /* g 0.5, r 1 */
  w[3] = 0x3c003400u;                 /* a 1, b 0.25 */
  scene_t sc = scene_view(blob);
  ibpt_texture_t t = {IBPT_TEX_RGBA8_SRGB, 1, 1, 0};
  float a;
  vec3 c = tex_texel(&sc, &t, 0, 0, &a);
  ASSERT(c.x == 1.0f && a == 1.0f);
  ASSERT_NEAR(c.y, pow((128 / 255.0 + 0.055) / 1.055, 2.4), 1e-7);
  ASSERT_NEAR(c.z, pow((64 / 255.0 + 0.055) / 1.055, 2.4), 1e-7);
  t.format = IBPT_TEX_RGBA8_LINEAR;
  c = tex_texel(&sc, &t, 0, 0, &a);
  ASSERT_NEAR(c.y, 128 / 255.0, 1e-7);
  t.format = IBPT_TEX_RGBE;
  t.offset = 4;
  c = tex_texel(&sc, &t, 0, 0, &a);
  ASSERT(c.x == 1.0f && c.y == 0.5f && c.z == 0.25f && a == 1.0f);
  t.format = IBPT_TEX_RGBA16F;
  t.offset = 8;
  c = tex_texel(&sc, &t, 0, 0, &a);
  ASSERT(c.x == 1.0f && c.y == 0.5f && c.z == 0.25f && a == 1.0f);
  ASSERT_EQ_INT(tex_wrap_index(-1, 4, IBPT_WRAP_REPEAT), 3);
  ASSERT_EQ_INT(tex_wrap_index(9, 4, IBPT_WRAP_REPEAT), 1);
  ASSERT_EQ_INT(tex_wrap_index(-1, 4, IBPT_WRAP_MIRROR), 0);
  ASSERT_EQ_INT(tex_wrap_index(4, 4, IBPT_WRAP_MIRROR), 3);
  ASSERT_EQ_INT(tex_wrap_index(9, 4, IBPT_WRAP_MIRROR), 1);
  ASSERT_EQ_INT(tex_wrap_index(-5, 4, IBPT_WRAP_CLAMP), 0);
  ASSERT_EQ_INT(tex_wrap_index(7, 4, IBPT_WRAP_CLAMP), 3);
  /* Huge coordinates reduce to one period before they become integers. */
  ASSERT(tex_wrap_coord(1e30f, IBPT_WRAP_REPEAT) >= 0.0f && tex_wrap_coord(-1e30f, IBPT_WRAP_MIRROR) < 2.0f);
  ASSERT(tex_wrap_coord(-1e30f, IBPT_WRAP_CLAMP) == -1.0f);
  printf("texels: half, RGBE, sRGB and linear 8-bit decoded; wrap modes\n");
}

int main(void) {
  test_tree_and_traversal();
  test_texel_formats();
  test_alpha_cutouts();
  test_validate_rejects();
  printf("test_bvh: all passed\n");
  return 0;
}
