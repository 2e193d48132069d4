/*
 * A binned SAH BVH builder (after Wald, "On fast construction of SAH-based
 * bounding volume hierarchies", 2007). Each node bins the centroids of its
 * primitives into IBPT_BVH_BINS slabs per axis, evaluates the surface area
 * heuristic at every slab boundary and partitions in place, so every level
 * costs O(n) and the whole build O(n log n).
 */
#include "bvh_build.h"

#include <float.h>
#include <stdlib.h>
#include <string.h>

#include "ibpt/base.h"

/* Relative costs of one traversal step and one leaf packet test (up to
 * IBPT_LEAF_LANES primitives at once, kernels/bvh/intersect.h): a leaf's
 * cost grows with its packets, not its primitives (Embree's SAH counts
 * its 4-triangle blocks the same way). */
#define SAH_TRAVERSAL_COST 1.0f
#define SAH_INTERSECT_COST 1.0f

/* Leaf packets that n primitives fill. */
static float sah_blocks(uint32_t n) {
  return (float)((n + IBPT_LEAF_LANES - 1) / IBPT_LEAF_LANES);
}

typedef struct {
  uint32_t parent; /* interior node whose right child this is, or none */
  uint32_t begin, end;
  uint32_t depth;
} build_task_t;

typedef struct {
  ibpt_aabb_t box;
  uint32_t count;
} bin_t;

static void aabb_empty(ibpt_aabb_t *b) {
  for (int a = 0; a < 3; a++) {
    b->bmin[a] = FLT_MAX;
    b->bmax[a] = -FLT_MAX;
  }
}

static void aabb_grow(ibpt_aabb_t *b, const ibpt_aabb_t *o) {
  for (int a = 0; a < 3; a++) {
    if (o->bmin[a] < b->bmin[a]) b->bmin[a] = o->bmin[a];
    if (o->bmax[a] > b->bmax[a]) b->bmax[a] = o->bmax[a];
  }
}

static float aabb_half_area(const ibpt_aabb_t *b) {
  float dx = b->bmax[0] - b->bmin[0];
  float dy = b->bmax[1] - b->bmin[1];
  float dz = b->bmax[2] - b->bmin[2];
  if (dx < 0 || dy < 0 || dz < 0) return 0;
  return dx * dy + dy * dz + dz * dx;
}

static int bin_of(float c, float lo, float scale) {
  int b = (int)((c - lo) * scale);
  if (b < 0) b = 0;
  if (b >= IBPT_BVH_BINS) b = IBPT_BVH_BINS - 1;
  return b;
}

int ibpt_bvh_build(const ibpt_aabb_t *boxes, uint32_t n,
                   bvh2_node_t **nodes_out, uint32_t *num_nodes_out,
                   uint32_t **order_out) {
  *nodes_out = NULL;
  *order_out = NULL;
  *num_nodes_out = 0;
  if (n == 0) return IBPT_EINVAL;

  /* A binary tree with at least one primitive per leaf has < 2n nodes. */
  bvh2_node_t *nodes = malloc(sizeof(*nodes) * (2 * (size_t)n));
  uint32_t *order = malloc(sizeof(*order) * (size_t)n);
  float (*centroid)[3] = malloc(sizeof(*centroid) * (size_t)n);
  build_task_t *stack = malloc(sizeof(*stack) * (IBPT_BVH_MAX_DEPTH + 2) * 2);
  if (!nodes || !order || !centroid || !stack) {
    free(nodes);
    free(order);
    free(centroid);
    free(stack);
    return IBPT_ENOMEM;
  }
  for (uint32_t i = 0; i < n; i++) {
    order[i] = i;
    for (int a = 0; a < 3; a++)
      centroid[i][a] = 0.5f * (boxes[i].bmin[a] + boxes[i].bmax[a]);
  }

  /* Nodes are numbered when their task is popped. A left child is pushed
   * last, so it is popped right after its parent and lands at parent + 1;
   * a right child is numbered after the whole left subtree and patches its
   * index into the parent. */
  uint32_t num_nodes = 0;
  int sp = 0;
  stack[sp++] = (build_task_t){UINT32_MAX, 0, n, 0};

  while (sp > 0) {
    build_task_t t = stack[--sp];
    uint32_t self = num_nodes++;
    if (t.parent != UINT32_MAX) nodes[t.parent].index = self;
    uint32_t count = t.end - t.begin;

    ibpt_aabb_t box, cbox;
    aabb_empty(&box);
    aabb_empty(&cbox);
    for (uint32_t i = t.begin; i < t.end; i++) {
      uint32_t p = order[i];
      aabb_grow(&box, &boxes[p]);
      ibpt_aabb_t c = {{centroid[p][0], centroid[p][1], centroid[p][2]},
                       {centroid[p][0], centroid[p][1], centroid[p][2]}};
      aabb_grow(&cbox, &c);
    }
    bvh2_node_t *node = &nodes[self];
    memcpy(node->bmin, box.bmin, sizeof(node->bmin));
    memcpy(node->bmax, box.bmax, sizeof(node->bmax));

    /* Find the cheapest split over all axes and bin boundaries. */
    float best_cost = FLT_MAX;
    int best_axis = -1, best_bin = 0;
    for (int a = 0; a < 3 && count > 1; a++) {
      float lo = cbox.bmin[a], extent = cbox.bmax[a] - lo;
      if (!(extent > 0)) continue;
      float scale = (float)IBPT_BVH_BINS / extent;
      bin_t bins[IBPT_BVH_BINS];
      for (int b = 0; b < IBPT_BVH_BINS; b++) {
        aabb_empty(&bins[b].box);
        bins[b].count = 0;
      }
      for (uint32_t i = t.begin; i < t.end; i++) {
        uint32_t p = order[i];
        int b = bin_of(centroid[p][a], lo, scale);
        bins[b].count++;
        aabb_grow(&bins[b].box, &boxes[p]);
      }
      /* Sweep from the right to get right-side areas, then from the left. */
      float right_area[IBPT_BVH_BINS];
      uint32_t right_count[IBPT_BVH_BINS];
      ibpt_aabb_t acc;
      aabb_empty(&acc);
      uint32_t acc_n = 0;
      for (int b = IBPT_BVH_BINS - 1; b > 0; b--) {
        aabb_grow(&acc, &bins[b].box);
        acc_n += bins[b].count;
        right_area[b] = aabb_half_area(&acc);
        right_count[b] = acc_n;
      }
      aabb_empty(&acc);
      acc_n = 0;
      for (int b = 0; b < IBPT_BVH_BINS - 1; b++) {
        aabb_grow(&acc, &bins[b].box);
        acc_n += bins[b].count;
        if (acc_n == 0 || right_count[b + 1] == 0) continue;
        float cost = aabb_half_area(&acc) * sah_blocks(acc_n) +
                     right_area[b + 1] * sah_blocks(right_count[b + 1]);
        if (cost < best_cost) {
          best_cost = cost;
          best_axis = a;
          best_bin = b;
        }
      }
    }

    float parent_area = aabb_half_area(&box);
    float split_cost =
        best_axis < 0 ? FLT_MAX
                      : SAH_TRAVERSAL_COST +
                            SAH_INTERSECT_COST * best_cost /
                                (parent_area > 0 ? parent_area : 1.0f);
    float leaf_cost = SAH_INTERSECT_COST * sah_blocks(count);
    int make_leaf = count == 1 || t.depth >= IBPT_BVH_MAX_DEPTH ||
                    (count <= IBPT_BVH_MAX_LEAF && leaf_cost <= split_cost);

    uint32_t mid = 0;
    if (!make_leaf) {
      if (best_axis >= 0) {
        float lo = cbox.bmin[best_axis];
        float scale = (float)IBPT_BVH_BINS / (cbox.bmax[best_axis] - lo);
        uint32_t i = t.begin, j = t.end;
        while (i < j) {
          if (bin_of(centroid[order[i]][best_axis], lo, scale) <= best_bin) {
            i++;
          } else {
            uint32_t tmp = order[i];
            order[i] = order[--j];
            order[j] = tmp;
          }
        }
        mid = i;
      }
      if (mid <= t.begin || mid >= t.end) {
        /* All centroids coincide: split by count, order is arbitrary. */
        mid = t.begin + count / 2;
      }
    }

    if (make_leaf) {
      node->index = t.begin;
      node->count = count;
      continue;
    }
    node->count = 0;
    stack[sp++] = (build_task_t){self, mid, t.end, t.depth + 1};
    stack[sp++] = (build_task_t){UINT32_MAX, t.begin, mid, t.depth + 1};
  }
  free(centroid);
  free(stack);
  *nodes_out = nodes;
  *order_out = order;
  *num_nodes_out = num_nodes;
  return 0;
}

/* ---- collapsing into 4- and 8-wide nodes ---- */

_Static_assert(sizeof(ibpt_bvh_node_t) == 32 * 4 && sizeof(ibpt_bvh_node8_t) == 32 * 8,
               "a node of width w: 6 w floats, 2 w links");

typedef struct {
  const bvh2_node_t *b;
  uint32_t width;       /* 4 or 8 */
  void *out;            /* ibpt_bvh_node_t or ibpt_bvh_node8_t */
  uint32_t used;
  bvh_packet_t *packets;
  uint32_t npackets;
  uint32_t *packet_of;  /* per binary node: its leaf's first packet, or UINT32_MAX */
} collapse_t;

static float node_area(const bvh2_node_t *n) {
  ibpt_aabb_t a;
  memcpy(a.bmin, n->bmin, sizeof(a.bmin));
  memcpy(a.bmax, n->bmax, sizeof(a.bmax));
  return aabb_half_area(&a);
}

/* Builds the wide node for binary node `bi`; returns its index and the
 * worst stack below it in *stack. */
static uint32_t collapse(collapse_t *c, uint32_t bi, uint32_t *stack) {
  const bvh2_node_t *b = c->b;
  uint32_t kids[IBPT_BVH8_WIDTH], nk = 0, w = c->width;
  if (b[bi].count > 0) {
    kids[nk++] = bi;
  } else {
    kids[nk++] = bi + 1;
    kids[nk++] = b[bi].index;
  }
  while (nk < w) {
    int best = -1;
    float area = -1;
    for (uint32_t i = 0; i < nk; i++)
      if (b[kids[i]].count == 0 && node_area(&b[kids[i]]) > area) {
        area = node_area(&b[kids[i]]);
        best = (int)i;
      }
    if (best < 0) break;
    uint32_t open = kids[best];
    kids[best] = open + 1;
    kids[nk++] = b[open].index;
  }
  uint32_t self = c->used++;
  /* Both layouts are float[6][w] (bmin xyz, bmax xyz), then child[w]
   * and count[w]. */
  float pl[6 * IBPT_BVH8_WIDTH];
  uint32_t links[2 * IBPT_BVH8_WIDTH] = {0}, *child = links, *count = links + w;
  uint32_t interior = 0, deepest = 0;
  for (uint32_t i = 0; i < w; i++) {
    child[i] = IBPT_NO_INDEX;
    for (int a = 0; a < 3; a++) {
      pl[a * w + i] = FLT_MAX;
      pl[(3 + a) * w + i] = -FLT_MAX;
    }
  }
  for (uint32_t i = 0; i < nk; i++) {
    const bvh2_node_t *k = &b[kids[i]];
    for (int a = 0; a < 3; a++) {
      pl[a * w + i] = k->bmin[a];
      pl[(3 + a) * w + i] = k->bmax[a];
    }
    if (k->count > 0) {
      /* The leaf's primitives, four to a packet, in order; a leaf the
       * other width's tree already placed keeps its packets. */
      if (c->packet_of[kids[i]] == UINT32_MAX) {
        c->packet_of[kids[i]] = c->npackets;
        for (uint32_t f = 0; f < k->count; f += IBPT_LEAF_LANES) {
          uint32_t left = k->count - f;
          c->packets[c->npackets].first = k->index + f;
          c->packets[c->npackets++].count = left < IBPT_LEAF_LANES ? left : IBPT_LEAF_LANES;
        }
      }
      child[i] = c->packet_of[kids[i]];
      count[i] = k->count;
    } else {
      uint32_t below;
      child[i] = collapse(c, kids[i], &below);
      interior++;
      if (below > deepest) deepest = below;
    }
  }
  char *dst = (char *)c->out + (size_t)32 * w * self;
  memcpy(dst, pl, sizeof(float) * 6 * w);
  memcpy(dst + sizeof(float) * 6 * w, links, sizeof(uint32_t) * 2 * w);
  /* The kernel keeps all but the nearest interior child on its stack; in
   * the 8-wide tree's closest-hit traversal all but the nearest child,
   * leaves too (bvh_closest8). */
  uint32_t waiting = w == 4 ? interior : nk;
  *stack = (waiting > 0 ? waiting - 1 : 0) + deepest;
  return self;
}

int ibpt_bvh_collapse(const bvh2_node_t *nodes, uint32_t num_nodes, ibpt_bvh_node_t **out,
                      uint32_t *num_out, uint32_t *stack, ibpt_bvh_node8_t **out8,
                      uint32_t *num_out8, uint32_t *stack8, bvh_packet_t **packets,
                      uint32_t *num_packets) {
  /* Every wide node consumes at least one binary interior node (or is
   * the single root leaf), so num_nodes bounds the count; each binary
   * leaf fills ceil(count / 4) packets. */
  size_t npk = 0;
  for (uint32_t i = 0; i < num_nodes; i++)
    npk += (nodes[i].count + IBPT_LEAF_LANES - 1) / IBPT_LEAF_LANES;
  ibpt_bvh_node_t *o4 = malloc(sizeof(ibpt_bvh_node_t) * (num_nodes + 1));
  ibpt_bvh_node8_t *o8 = malloc(sizeof(ibpt_bvh_node8_t) * (num_nodes + 1));
  bvh_packet_t *pk = malloc(sizeof(bvh_packet_t) * (npk ? npk : 1));
  uint32_t *packet_of = malloc(sizeof(uint32_t) * (num_nodes ? num_nodes : 1));
  *out = NULL;
  *out8 = NULL;
  *num_out = *num_out8 = 0;
  *packets = NULL;
  *num_packets = 0;
  if (!o4 || !o8 || !pk || !packet_of) {
    free(o4);
    free(o8);
    free(pk);
    free(packet_of);
    return IBPT_ENOMEM;
  }
  for (uint32_t i = 0; i < num_nodes; i++) packet_of[i] = UINT32_MAX;
  /* The 4-wide tree places the packets; the 8-wide one names the same. */
  collapse_t c = {nodes, 4, o4, 0, pk, 0, packet_of};
  collapse(&c, 0, stack);
  *num_out = c.used;
  c.width = IBPT_BVH8_WIDTH;
  c.out = o8;
  c.used = 0;
  collapse(&c, 0, stack8);
  *num_out8 = c.used;
  free(packet_of);
  *out = o4;
  *out8 = o8;
  *packets = pk;
  *num_packets = c.npackets;
  return 0;
}
