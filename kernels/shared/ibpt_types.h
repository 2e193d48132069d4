/*
 * The one truth about memory layouts shared by the host (C11) and the
 * device (OpenCL C 1.2). Every struct uses 32-bit scalars only, is padded
 * to a multiple of 16 bytes and has its size checked on both sides.
 *
 * A compiled scene is one flat blob: an ibpt_scene_header_t followed by
 * sections at 16-byte-aligned byte offsets named in the header. The worker
 * uploads the blob to a device as is and the kernels find every section
 * through the header (see ibpt_scene_view_t in kernels/util/scene_view.h).
 */
#ifndef IBPT_TYPES_H
#define IBPT_TYPES_H

#include "compat.h"

/* "IBPS" in little-endian byte order. */
#define IBPT_SCENE_MAGIC 0x53504249u
/* Bumped whenever any struct below or the blob layout changes. */
#define IBPT_SCENE_VERSION 7u

#define IBPT_MAT_DIFFUSE 0u
#define IBPT_MAT_MIRROR 1u
#define IBPT_MAT_DIELECTRIC 2u
#define IBPT_MAT_CONDUCTOR 3u
/* glTF metallic-roughness; the material's `pbr` field indexes the PBR table. */
#define IBPT_MAT_PBR 4u
#define IBPT_MAT_COUNT 5u

#define IBPT_PRIM_TRIANGLE 0u
#define IBPT_PRIM_SPHERE 1u
/* A primitive reference: the top bit says sphere, the rest is the index. */
#define IBPT_PRIM_SPHERE_BIT 0x80000000u
#define IBPT_NO_INDEX 0xffffffffu
/* Entries of the traversal stack in the kernel; the scene compiler and the
 * blob validation make sure no tree needs more. */
#define IBPT_BVH_STACK 64u

/* Kinds of light (ibpt_light_t.type). Point, spot and directional lights
 * are delta lights: nothing can hit them (no implicit strategy). The
 * environment and directional lights lie at infinity. */
#define IBPT_LIGHT_AREA 0u
#define IBPT_LIGHT_POINT 1u
#define IBPT_LIGHT_SPOT 2u
#define IBPT_LIGHT_DIRECTIONAL 3u
#define IBPT_LIGHT_ENV 4u
#define IBPT_LIGHT_TYPES 5u

/* Kinds of environment (ibpt_env_t.type). */
#define IBPT_ENV_NONE 0u
#define IBPT_ENV_CONSTANT 1u
#define IBPT_ENV_MAP 2u

/* Texel formats of a texture (ibpt_desc_texture_t.format, and the blob's
 * texture table). 8-bit sources stay 8 bits per channel; HDR sources are
 * half floats or shared-exponent RGBE (alpha 1). */
#define IBPT_TEX_RGBA8_SRGB 0u   /* 4 bytes: RGB sRGB-encoded, A linear */
#define IBPT_TEX_RGBA8_LINEAR 1u /* 4 bytes: all channels linear */
#define IBPT_TEX_RGBA16F 2u      /* 8 bytes: IEEE half per channel */
#define IBPT_TEX_RGBE 3u         /* 4 bytes: Ward's RGBE, linear */
#define IBPT_TEX_FORMATS 4u

/* Wrap modes of a texture reference (glTF sampler wrapS / wrapT). */
#define IBPT_WRAP_REPEAT 0u
#define IBPT_WRAP_CLAMP 1u
#define IBPT_WRAP_MIRROR 2u
#define IBPT_WRAP_MODES 3u

/* Alpha modes of a PBR material (glTF alphaMode). BLEND is rendered as
 * MASK at the cutoff: an unbiased renderer has no sorted blending. */
#define IBPT_ALPHA_OPAQUE 0u
#define IBPT_ALPHA_MASK 1u
#define IBPT_ALPHA_BLEND 2u
#define IBPT_ALPHA_MODES 3u

#define IBPT_TECH_PT 0u
#define IBPT_TECH_LT 1u


/* Header flags. */
/* Some triangle has a PBR material with an alpha cut-out or one side:
 * traversal then asks the material about every triangle hit. */
#define IBPT_SCENE_FLAG_CUTOUTS 1u

/*
 * A material. For IBPT_MAT_PBR the blob's entry names its PBR record in
 * `pbr`; at a hit the kernel resolves textures into a private copy whose
 * reflectance is the base colour, roughness the GGX alpha, and metallic
 * and transmission their factors.
 */
typedef struct {
  float reflectance[3];
  ibpt_u32 type;
  float ior;       /* dielectric, PBR: index of refraction against vacuum */
  float roughness; /* conductor, PBR: GGX alpha; 0 means a perfect mirror */
  float metallic;  /* PBR: 0 dielectric, 1 metal */
  float transmission; /* PBR: share of the dielectric base that refracts */
  ibpt_u32 pbr;    /* PBR: index into the PBR table, else IBPT_NO_INDEX */
  ibpt_u32 flags;  /* PBR at a hit: IBPT_PBR_* */
  ibpt_u32 pad[2];
} ibpt_material_t;

/* ibpt_material_t.flags of a resolved PBR material. */
#define IBPT_PBR_ONE_SIDED 1u /* not double-sided: the back side absorbs */

/* Texture reference slots of a PBR record. */
#define IBPT_TEXSLOT_BASE 0u
#define IBPT_TEXSLOT_MR 1u
#define IBPT_TEXSLOT_NORMAL 2u
#define IBPT_TEXSLOT_EMISSIVE 3u
#define IBPT_TEXSLOT_TRANSMISSION 4u
#define IBPT_TEXSLOTS 5u

/* A texture reference: uv' = (m[0] u + m[1] v + m[2], m[3] u + m[4] v + m[5]). */
typedef struct {
  ibpt_u32 texture; /* index into the texture table, or IBPT_NO_INDEX */
  ibpt_u32 wrap_s, wrap_t;
  float m[6];
  ibpt_u32 pad[3];
} ibpt_texref_t;

/* A texture: `width * height` texels in `format` (IBPT_TEX_*), top row
 * first, from byte `offset` of the texel section. */
typedef struct {
  ibpt_u32 format;
  ibpt_u32 width, height;
  ibpt_u32 offset;
} ibpt_texture_t;

/* The glTF metallic-roughness material (see ibpt_desc_pbr_t). */
typedef struct {
  float base_color[4];
  float emission[3]; /* emissive factor times strength */
  float alpha_cutoff;
  float metallic, roughness, transmission, ior;
  ibpt_u32 alpha_mode, double_sided;
  float normal_scale;
  ibpt_u32 pad;
  ibpt_texref_t tex[IBPT_TEXSLOTS];
} ibpt_pbr_t;

/* Texture coordinates and tangents of one triangle's vertices. */
typedef struct {
  float uv[3][2];
  ibpt_u32 has_tangents;
  ibpt_u32 pad;
  float tangent[3][4]; /* xyz unit, w the handedness */
} ibpt_tri_uv_t;

/* A triangle as v0 and two edges (what Moller-Trumbore wants). */
typedef struct {
  float v0[3];
  ibpt_u32 material;
  float e1[3];
  ibpt_u32 light; /* index into the light table, or IBPT_NO_INDEX */
  float e2[3];
  ibpt_u32 normals; /* index into the shading-normal table, or IBPT_NO_INDEX */
} ibpt_triangle_t;

/* Per-vertex shading normals of one triangle (unit length), and the index
 * of its texture coordinates (a triangle with UVs but no normals has its
 * geometric normal here). */
typedef struct {
  float n[3][3];
  ibpt_u32 uv; /* index into the UV table, or IBPT_NO_INDEX */
  ibpt_u32 pad[2];
} ibpt_tri_normals_t;

typedef struct {
  float center[3];
  float radius;
  ibpt_u32 material;
  ibpt_u32 light; /* index into the light table, or IBPT_NO_INDEX */
  ibpt_u32 flip;  /* 1: the normal points inward */
  ibpt_u32 pad;
} ibpt_sphere_t;

/*
 * A 4-wide BVH node (the binary SAH tree collapsed). Slot i holds a child
 * box; child[i] is the index of an interior node when count[i] == 0, the
 * first of the ceil(count[i] / 4) consecutive leaf packets that hold its
 * count[i] primitives when count[i] > 0, and IBPT_NO_INDEX for an empty
 * slot (whose box is empty). Children always come after their parent;
 * node 0 is the root.
 */
typedef struct {
  float bmin_x[4], bmin_y[4], bmin_z[4];
  float bmax_x[4], bmax_y[4], bmax_z[4];
  ibpt_u32 child[4];
  ibpt_u32 count[4];
} ibpt_bvh_node_t;

/* Primitives per leaf packet: one float4 lane each. */
#define IBPT_LEAF_LANES 4u

/*
 * A leaf packet: up to four primitives of one BVH leaf, their triangles
 * copied in structure-of-arrays form (lane i: v0 and the edges e1 = v1 -
 * v0, e2 = v2 - v0, exactly the ibpt_triangle_t's floats), so that a
 * ray is tested against all four with float4 arithmetic from ten aligned
 * 16-byte loads and no indirection. prim[i] is lane i's primitive
 * reference (IBPT_PRIM_SPHERE_BIT for a sphere, whose lane data are 0 so
 * that the triangle test misses it), IBPT_NO_INDEX for an empty lane
 * (data 0); the used lanes come first.
 */
typedef struct {
  float v0x[4], v0y[4], v0z[4];
  float e1x[4], e1y[4], e1z[4];
  float e2x[4], e2y[4], e2z[4];
  ibpt_u32 prim[4];
} ibpt_bvh_leaf_t;

/*
 * A light. Lights are chosen in proportion to power. `emission` is, by
 * type: area, radiance; point and spot, radiant intensity (W/sr); 
 * directional, irradiance on a surface facing it (W/m^2); environment,
 * unused (the radiance is in ibpt_env_t).
 */
typedef struct {
  float emission[3];
  ibpt_u32 prim;    /* area: primitive reference (with IBPT_PRIM_SPHERE_BIT); else IBPT_NO_INDEX */
  float area;       /* area lights; 0 for the others */
  float pdf_select; /* probability of choosing this light */
  float cdf;        /* sum of pdf_select over lights 0..this one */
  ibpt_u32 type;    /* IBPT_LIGHT_* */
  float pos[3];     /* point, spot: position */
  float cos_outer;  /* spot: cosine of the outer half-angle (no light beyond) */
  float dir[3];     /* spot: unit axis; directional: unit direction the light travels */
  float cos_blend;  /* spot: width in cosine of the smooth edge, (1 - cos_outer) * blend */
  /* Area lights on a triangle of an emissive PBR material (the emission
   * times its emissive texture): 0 when untextured, else the cells per
   * edge of the triangle's subdivision (kernels/light/emitter.h); with 2
   * or more, `dist` is the first of cells^2 + 1 floats of the cells' CDF
   * in the light-distribution section. */
  ibpt_u32 cells;
  ibpt_u32 dist;
  float peak; /* the largest radiance (intensity, irradiance) of any channel anywhere */
  ibpt_u32 flags; /* IBPT_LIGHT_FLAG_*; area lights (the environment: NO_DIRECT_LE), else 0 */
} ibpt_light_t;

/* ibpt_light_t.flags. A two-sided area light (glTF doubleSided) emits its
 * radiance from both faces: cosine-weighted on either side with
 * probability 1/2 each, so its emission density per unit projected solid
 * angle is 1 / (2 pi) and its power 2 pi A L. */
#define IBPT_LIGHT_FLAG_TWO_SIDED 1u
/* Set by the compiler (scene/direct_le.c) where the LT pass's path of
 * one segment (the light point connected to the lens, LE of k = 1) is
 * not a strategy beside a PT pass: the light is left to the PT pass's
 * implicit hits (VI of k = 1), whose weights then leave it out too
 * (mis_direct_le). Light tracing alone (n_PT = 0) keeps it. */
#define IBPT_LIGHT_FLAG_NO_DIRECT_LE 2u
#define IBPT_LIGHT_FLAGS_ALL 3u

/* Cells per edge of a textured emitter's subdivision, at most: 128^2
 * cells (64 KiB of CDF) resolve a texture finely on the few large
 * triangles of a panel; the scene's total is capped as well. */
#define IBPT_LIGHT_CELLS_MAX 128u
/* Floats of the light-distribution section, at most (16 MiB): 256
 * emitters at the finest tables, or a million small ones at 2x2. */
#define IBPT_LIGHT_DIST_MAX (4u << 20)

/*
 * The environment: radiance arriving from infinitely far away, constant
 * or an equirectangular map (see docs/scene-format.md for the mapping).
 * A map's data are `width * height` RGB texels (top row first), then the
 * marginal CDF over rows (height + 1 floats, from 0 to 1), then one
 * conditional CDF per row (width + 1 floats each), of luminance times
 * sin(theta): the 2D piecewise-constant distribution that directions are
 * sampled from.
 */
typedef struct {
  ibpt_u32 type;     /* IBPT_ENV_* */
  ibpt_u32 light;    /* its index in the light table */
  ibpt_u32 width, height; /* map texels; 0 for a constant */
  float radiance[3]; /* constant: radiance; map: strength per channel */
  float cos_rot;     /* rotation about +y */
  float sin_rot;
  ibpt_u32 pad[3];
} ibpt_env_t;

/* Thin-lens camera; the film lies at unit distance along `forward`. */
typedef struct {
  float origin[3];
  float aperture_radius; /* 0: pinhole */
  float forward[3];
  float focus_distance;
  float right[3];
  float tan_half_w; /* half film width at unit distance */
  float up[3];
  float tan_half_h; /* half film height at unit distance */
  ibpt_u32 width;
  ibpt_u32 height;
  ibpt_u32 pad[2];
} ibpt_camera_t;

/*
 * The blob's sections, in layout order, as one list that every reader and
 * writer expands (Cycles' KERNEL_DATA_ARRAY): X(name, element type, count
 * field). Section `name` has the header fields `count field` (its
 * elements) and off_<name> (its byte offset, 16-byte aligned). Expanded by
 * the header below, the writer (scene/compile.c), the validator and the
 * host view (scene/validate.c), the kernels' view (kernels/util/
 * scene_view.h) and the fuzz target (tests/fuzz/fuzz_blob.c): a new
 * section is one line in IBPT_BLOB_SECTIONS_B (it takes one of the
 * header's spare slots, so the header keeps its size) and its count in
 * the writer. Two lists only because the header's first seven pairs come
 * before max_depth (the layout of version 5).
 */
#define IBPT_BLOB_SECTIONS_A(X)                                         \
  X(materials, ibpt_material_t, num_materials)                          \
  X(triangles, ibpt_triangle_t, num_triangles)                          \
  X(normals, ibpt_tri_normals_t, num_normals)                           \
  X(spheres, ibpt_sphere_t, num_spheres)                                \
  X(nodes, ibpt_bvh_node_t, num_nodes)                                  \
  X(leaves, ibpt_bvh_leaf_t, num_leaves)                                \
  X(lights, ibpt_light_t, num_lights)
#define IBPT_BLOB_SECTIONS_B(X)                                         \
  X(env_data, float, num_env_data) /* floats of the environment map */  \
  X(pbr, ibpt_pbr_t, num_pbr)                                           \
  X(textures, ibpt_texture_t, num_textures)                             \
  X(texels, unsigned char, num_texel_bytes)                             \
  X(uvs, ibpt_tri_uv_t, num_uvs)                                        \
  X(light_dist, float, num_light_dist) /* CDFs of textured emitters' cells */
#define IBPT_BLOB_SECTIONS(X) IBPT_BLOB_SECTIONS_A(X) IBPT_BLOB_SECTIONS_B(X)

/* Section indices (IBPT_BLOB_SEC_materials, ...) and their number. */
#define IBPT_BLOB_SEC_ENUM_(name, type, num) IBPT_BLOB_SEC_##name,
enum { IBPT_BLOB_SECTIONS(IBPT_BLOB_SEC_ENUM_) IBPT_BLOB_NUM_SECTIONS };
#undef IBPT_BLOB_SEC_ENUM_

/* Header slots of the second list: 7 pairs, the unused ones padding. */
#define IBPT_BLOB_SLOTS_B 7
#define IBPT_BLOB_ONE_(name, type, num) +1
#define IBPT_BLOB_HEADER_FIELDS_(name, type, num) ibpt_u32 num, off_##name;

typedef struct {
  ibpt_u32 magic;
  ibpt_u32 version;
  ibpt_u32 total_size; /* bytes of the whole blob */
  ibpt_u32 flags;
  IBPT_BLOB_SECTIONS_A(IBPT_BLOB_HEADER_FIELDS_)
  ibpt_u32 max_depth, rr_depth;
  float total_power;  /* sum over lights of their luminous power */
  float scene_extent; /* largest coordinate magnitude, for ray offsets */
  IBPT_BLOB_SECTIONS_B(IBPT_BLOB_HEADER_FIELDS_)
  ibpt_u32 pad_sections[2 * (IBPT_BLOB_SLOTS_B - (0 IBPT_BLOB_SECTIONS_B(IBPT_BLOB_ONE_)))];
  /* A sphere around every primitive and the lens: lights at infinity
   * emit from a disk of this radius that covers it. */
  float bound_center[3];
  float bound_radius;
  ibpt_env_t env;
  ibpt_camera_t camera;
} ibpt_scene_header_t;

/*
 * Arguments of one kernel launch, passed by value. `n_pt` and `n_lt` are
 * the relative numbers of PT samples and LT passes of the job (1 and 1 at
 * the default ratio); the power heuristic weighs each strategy's density
 * by its pass's count. A count of 0 removes that pass's strategies from
 * the weights: `pt` alone is MIS path tracing, `lt` alone light tracing.
 *
 * `pt_boost` > 1 turns on the per-pixel PT multiplier map m(p) in 1..
 * pt_boost (ibpt_pt_map_compute): one PT sample index is then m(p) paths
 * at pixel p, averaged, and every weight of a path through pixel p (PT
 * or LT) counts n_pt * m(p) PT samples. 0 or 1: no map (m = 1).
 */
typedef struct {
  ibpt_u32 seed;
  ibpt_u32 pt_boost;
  ibpt_u32 sample_begin; /* first global sample index of this launch */
  ibpt_u32 sample_count; /* samples per pixel (PT) or light passes (LT) */
  ibpt_u32 width, height;
  ibpt_u32 max_depth, rr_depth;
  float n_pt, n_lt;
  ibpt_u32 pad1[2];
} ibpt_pass_params_t;

IBPT_STATIC_ASSERT(sizeof(ibpt_material_t) == 48, material_size);
IBPT_STATIC_ASSERT(sizeof(ibpt_texref_t) == 48, texref_size);
IBPT_STATIC_ASSERT(sizeof(ibpt_texture_t) == 16, texture_size);
IBPT_STATIC_ASSERT(sizeof(ibpt_pbr_t) == 64 + 5 * 48, pbr_size);
IBPT_STATIC_ASSERT(sizeof(ibpt_tri_uv_t) == 80, tri_uv_size);
IBPT_STATIC_ASSERT(sizeof(ibpt_triangle_t) == 48, triangle_size);
IBPT_STATIC_ASSERT(sizeof(ibpt_tri_normals_t) == 48, tri_normals_size);
IBPT_STATIC_ASSERT(sizeof(ibpt_sphere_t) == 32, sphere_size);
IBPT_STATIC_ASSERT(sizeof(ibpt_bvh_node_t) == 128, bvh_node_size);
IBPT_STATIC_ASSERT(sizeof(ibpt_bvh_leaf_t) == 160, bvh_leaf_size);
IBPT_STATIC_ASSERT(sizeof(ibpt_light_t) == 80, light_size);
IBPT_STATIC_ASSERT(sizeof(ibpt_env_t) == 48, env_size);
IBPT_STATIC_ASSERT(sizeof(ibpt_camera_t) == 80, camera_size);
IBPT_STATIC_ASSERT(sizeof(ibpt_scene_header_t) == 128 + 32 + 48 + 80, scene_header_size);
IBPT_STATIC_ASSERT(sizeof(ibpt_pass_params_t) == 48, pass_params_size);

#endif
