/*
 * Private to the protocol library: the SAH-binned BVH builder that
 * ibpt_scene_compile() runs over all primitives of a scene.
 */
#ifndef IBPT_BVH_BUILD_H
#define IBPT_BVH_BUILD_H

#include <stdint.h>

#include "ibpt_types.h"

typedef struct {
  float bmin[3];
  float bmax[3];
} ibpt_aabb_t;

/* A node of the binary tree, in depth-first order. Interior (count == 0):
 * the left child is the next node, the right child at `index`. Leaf:
 * `count` primitives from slot `index` of the order. */
typedef struct {
  float bmin[3];
  uint32_t index;
  float bmax[3];
  uint32_t count;
} bvh2_node_t;

/* Leaves hold at most this many primitives (two leaf packets, tested
 * from contiguous memory): the SAH, which counts a leaf's packets, takes
 * a second packet where that saves a node; more left the 2M-triangle
 * benchmark scene's traversal no faster. */
#define IBPT_BVH_MAX_LEAF 8
/* SAH bins per axis and split: 32 visit about 10% fewer nodes per ray
 * than 16 on glasses (bench/embree_rays), for a build still O(n log n). */
#define IBPT_BVH_BINS 32
/* The kernel's traversal stack holds this many entries, so the builder
 * never makes a tree deeper than this (it makes a leaf instead). */
#define IBPT_BVH_MAX_DEPTH 60

/*
 * Builds a BVH over `n` primitive boxes (n >= 1). On success `*nodes`
 * receives a malloc'ed array of `*num_nodes` nodes in depth-first order
 * (leaves index into `*order`), and `*order` a malloc'ed
 * permutation of 0..n-1 giving the primitive of each leaf slot. The caller
 * frees both. Runs in O(n log n). Returns 0 or IBPT_ENOMEM.
 */
int ibpt_bvh_build(const ibpt_aabb_t *boxes, uint32_t n,
                   bvh2_node_t **nodes, uint32_t *num_nodes,
                   uint32_t **order);

/* A leaf packet to fill (ibpt_bvh_leaf_t): `count` (1..IBPT_LEAF_LANES)
 * primitives from slot `first` of the build's order. */
typedef struct {
  uint32_t first, count;
} bvh_packet_t;

/*
 * Collapses a binary tree into 4-wide and 8-wide nodes: each node takes
 * the children of its binary node and keeps opening the interior child
 * with the largest surface area until it has four (eight). `*out`
 * (`*out8`) receives a malloc'ed array of `*num_out` (`*num_out8`) nodes
 * (root first, children after parents); `*stack` (`*stack8`) the
 * traversal stack a ray needs in the worst case; `*packets` a malloc'ed
 * array of `*num_packets` leaf packets, a leaf's in a row, numbered as
 * the node slots of both trees name them. The caller frees the three
 * arrays. Returns 0 or IBPT_ENOMEM.
 */
int ibpt_bvh_collapse(const bvh2_node_t *nodes, uint32_t num_nodes, ibpt_bvh_node_t **out,
                      uint32_t *num_out, uint32_t *stack, ibpt_bvh_node8_t **out8,
                      uint32_t *num_out8, uint32_t *stack8, bvh_packet_t **packets,
                      uint32_t *num_packets);

#endif
