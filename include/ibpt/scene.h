/*
 * Scenes: reading `ibpt-scene/1` (JSON plus OBJ/PLY meshes) into a scene
 * description, compiling a description into the flat binary blob that
 * devices consume (BVH included), and validating a blob that came from
 * outside (a file or the network) before anything trusts it.
 */
#ifndef IBPT_SCENE_H
#define IBPT_SCENE_H

#include <stddef.h>
#include <stdint.h>

#include "ibpt/base.h"
#include "ibpt/image.h"
#include "ibpt_types.h"

/*
 * Size caps, documented in the README. A scene JSON larger than
 * IBPT_SCENE_JSON_MAX or a mesh file larger than IBPT_MESH_FILE_MAX is
 * refused from its size alone, before it is read.
 */
#define IBPT_SCENE_JSON_MAX (16u << 20)   /* 16 MiB of JSON */
#define IBPT_MESH_FILE_MAX (512u << 20)   /* 512 MiB per mesh file */
#define IBPT_SCENE_MAX_TRIANGLES (16u << 20) /* 16 M triangles in all */
#define IBPT_SCENE_MAX_SPHERES (1u << 20)
#define IBPT_SCENE_MAX_MATERIALS 4096u
#define IBPT_SCENE_MAX_SHAPES 65536u
#define IBPT_SCENE_MAX_NAME 256u /* bytes of a name or a material key */
/* The warning for a scene without any light (no emitter, no light, no
 * environment): it renders black. ibpt-render prints it, the daemon puts
 * it in a job's "warnings". */
#define IBPT_SCENE_NO_LIGHT_WARNING \
  "the scene has no light (no emissive shape, no light, no environment): the image will be black"
#define IBPT_FILM_MAX 16384u     /* pixels per side, from the format */
#define IBPT_MAX_DEPTH_LIMIT 65536u
/* Punctual lights (point, spot, directional) of one scene: a light is
 * sampled by a binary search over all lights, and far more than this
 * many delta lights is a scene for a many-light method, not this one. */
#define IBPT_SCENE_MAX_LIGHTS 65536u
/* Texels of an environment map: 4096 x 2048 (equirectangular 4k) is 96
 * MiB of RGB float plus 32 MiB of CDFs in every blob a worker caches. */
#define IBPT_ENV_MAX_TEXELS (4096u * 2048u)
#define IBPT_ENV_MAX_SIDE 8192u
/* Textures of one scene: glTF scenes seldom use more than a few hundred,
 * and each costs a table entry the kernel indexes. */
#define IBPT_SCENE_MAX_TEXTURES 4096u
/* Side of one texture: 16k is the largest GPUs sample in hardware and
 * 16k x 16k RGBA8 is already 1 GiB. */
#define IBPT_TEX_MAX_SIDE 16384u
/* Bytes of texels in all of a scene's textures, so that the blob stays
 * within IBPT_SCENE_BLOB_MAX with room for the geometry. */
#define IBPT_SCENE_TEXEL_BYTES_MAX (2048u << 20)
/* PBR materials: each is also a material, so the material cap holds. */
#define IBPT_SCENE_MAX_PBR IBPT_SCENE_MAX_MATERIALS
/* A compiled blob must fit a 32-bit byte offset. */
#define IBPT_SCENE_BLOB_MAX 0xfffffff0u

/* One triangle before compilation, in world space. */
typedef struct {
  float v[3][3];
  float n[3][3]; /* shading normals, valid when has_normals */
  int has_normals;
  /* Texture coordinates (UV set 0) per vertex, valid when has_uv; glTF
   * convention: (0, 0) is the top-left texel's corner, v grows down. */
  float uv[3][2];
  int has_uv;
  /* Tangent per vertex (xyz unit, in world space, w = +1 or -1 the
   * handedness: bitangent = w * cross(n, t)), valid when has_tangents.
   * Without them a normal-mapped triangle derives its own from the UVs. */
  float tangent[3][4];
  int has_tangents;
  uint32_t material;
  float emission[3];
  int emissive;
  /* 1: its own emission (emissive) leaves both faces (IBPT_LIGHT_FLAG_TWO_SIDED). */
  int two_sided;
} ibpt_desc_triangle_t;

typedef struct {
  float center[3];
  float radius;
  int flip;
  uint32_t material;
  float emission[3];
  int emissive;
  int two_sided; /* 1: it emits from both faces, inside and out */
} ibpt_desc_sphere_t;

typedef struct {
  float origin[3], target[3], up[3];
  float fov_y_degrees;
  float aperture_radius;
  float focus_distance;
} ibpt_desc_camera_t;

/* A punctual light before compilation (ibpt_light_t for the meaning of
 * the fields; cone angles as cosines). */
typedef struct {
  uint32_t type; /* IBPT_LIGHT_POINT, _SPOT or _DIRECTIONAL */
  float pos[3];
  float dir[3]; /* unit */
  float emission[3];
  float cos_outer, cos_blend;
} ibpt_desc_light_t;

/* The environment before compilation. A map owns `rgb` (width * height
 * RGB texels, top row first). */
typedef struct {
  uint32_t type; /* IBPT_ENV_NONE, _CONSTANT or _MAP */
  float radiance[3]; /* constant: radiance; map: strength */
  float rotation_degrees; /* about +y */
  uint32_t width, height;
  float *rgb;
} ibpt_desc_env_t;

/*
 * A texture before compilation: `width * height` texels, top row first,
 * in `format` (IBPT_TEX_*: 4 bytes a texel for RGBA8 and RGBE, 8 for
 * RGBA16F). The description owns `texels` (malloc'ed).
 */
typedef struct {
  uint32_t format;
  uint32_t width, height;
  void *texels;
} ibpt_desc_texture_t;

/*
 * A reference from a material parameter to a texture: which texture, the
 * UV set (0 is the only one), wrap modes (IBPT_WRAP_*) and the
 * KHR_texture_transform (uv' = T(offset) R(rotation) S(scale) uv, glTF
 * order, rotation in radians counter-clockwise in UV space). The lookup is
 * bilinear. `texture` is IBPT_NO_INDEX when the parameter has none.
 */
typedef struct {
  uint32_t texture;
  uint32_t uv_set;
  uint32_t wrap_s, wrap_t;
  float offset[2];
  float scale[2];
  float rotation;
} ibpt_desc_texref_t;

/*
 * The glTF metallic-roughness material (with KHR_materials_transmission,
 * _ior and _emissive_strength). Factors multiply their texture's texels:
 * base colour RGBA (sRGB texture), metallic from the B channel and
 * roughness (perceptual: GGX alpha = roughness^2) from the G channel of
 * `metallic_roughness_tex`, transmission from the R channel of
 * `transmission_tex`, emission = emissive * emissive_strength times the
 * sRGB `emissive_tex` (each emissive triangle is an area light, its points
 * sampled by the texture: kernels/light/emitter.h). `normal_tex` is a tangent-space normal map scaled
 * by `normal_scale` in x and y. Alpha (base colour alpha) cuts the
 * surface away below `alpha_cutoff` for IBPT_ALPHA_MASK and BLEND, in
 * traversal. A surface that is not double-sided absorbs on its back side
 * (it still occludes, so visibility stays symmetric); transmissive
 * materials scatter on both sides. Transmission refracts (a closed mesh
 * is a solid of index `ior`), rough with the GGX alpha.
 */
typedef struct {
  float base_color[4]; /* linear RGBA */
  float metallic, roughness;
  float emissive[3];
  float emissive_strength;
  float transmission;
  float ior;
  uint32_t alpha_mode; /* IBPT_ALPHA_* */
  float alpha_cutoff;
  int double_sided;
  /* 1: its emission leaves both faces of its triangles (glTF doubleSided:
   * double-sided lighting), 0: the front face only. */
  int emissive_two_sided;
  float normal_scale;
  ibpt_desc_texref_t base_color_tex;
  ibpt_desc_texref_t metallic_roughness_tex;
  ibpt_desc_texref_t normal_tex;
  ibpt_desc_texref_t emissive_tex;
  ibpt_desc_texref_t transmission_tex;
} ibpt_desc_pbr_t;

/*
 * A parsed scene, in world space, before the BVH. Owns all its arrays;
 * free with ibpt_scene_desc_free().
 */
typedef struct {
  char name[IBPT_SCENE_MAX_NAME];
  uint32_t width, height;
  ibpt_desc_camera_t camera;
  uint32_t max_depth, rr_depth;
  ibpt_material_t *materials;
  char (*material_names)[IBPT_SCENE_MAX_NAME];
  uint32_t num_materials, cap_materials;
  /* PBR materials: a material of type IBPT_MAT_PBR names its entry here
   * in `pbr` (other materials have pbr = IBPT_NO_INDEX or 0: unused). */
  ibpt_desc_pbr_t *pbr;
  uint32_t num_pbr, cap_pbr;
  ibpt_desc_texture_t *textures;
  uint32_t num_textures, cap_textures;
  uint64_t texel_bytes; /* of all textures, against the cap */
  ibpt_desc_triangle_t *triangles;
  uint32_t num_triangles, cap_triangles;
  ibpt_desc_sphere_t *spheres;
  uint32_t num_spheres, cap_spheres;
  ibpt_desc_light_t *lights; /* punctual lights */
  uint32_t num_lights;
  ibpt_desc_env_t env;
  /* Warnings of the readers, one per line (each at most once), e.g. a
   * glTF extension that is not rendered; NULL when there are none. */
  char *warnings;
  size_t warnings_len;
} ibpt_scene_desc_t;

/*
 * Parses the scene file at `path` (mesh paths resolve against its folder).
 * A path ending in .gltf or .glb is read as a glTF 2.0 scene of its own
 * (its first camera, else a framing one; film 1024 wide at the camera's
 * aspect ratio, default render settings, no environment).
 * On success fills `*desc` (the caller frees it with ibpt_scene_desc_free)
 * and returns 0. On failure returns a negative code, leaves nothing to
 * free, and `diag` names the offending key as a JSON path and the reason,
 * e.g. "shapes[3].radius: must be > 0".
 */
int ibpt_scene_load(const char *path, ibpt_scene_desc_t *desc,
                    ibpt_diag_t *diag);

/*
 * An animation frame at which a scene is read (docs/scene-format.md,
 * "Animation"): ibpt-scene/1 camera keyframes are interpolated at `frame`;
 * glTF animations are sampled at time frame / fps seconds (Blender's
 * exporter writes frame f at f / fps). NULL for "no frame": keyframed
 * cameras at their first key, glTF nodes at their own transforms.
 */
typedef struct {
  int32_t frame;
  double fps;
} ibpt_scene_frame_t;
/* Frames lie in [-IBPT_FRAME_MAX, IBPT_FRAME_MAX]: 11.5 days at 24 fps,
 * and every frame number stays exact in a float and an int32. */
#define IBPT_FRAME_MAX 1000000
#define IBPT_FPS_DEFAULT 24.0
#define IBPT_FPS_MAX 1000.0 /* far above any film or game rate */
/* Camera keyframes of one scene: a key for every frame of an hour at 24
 * fps is 86,400; they are read in order, once per frame compiled. */
#define IBPT_CAMERA_KEYS_MAX 100000u

/*
 * ibpt_scene_load() at an animation frame (NULL: none); the frame must lie
 * within IBPT_FRAME_MAX with fps in (0, IBPT_FPS_MAX], else IBPT_EINVAL.
 * Same contract otherwise.
 */
int ibpt_scene_load_frame(const char *path, const ibpt_scene_frame_t *frame, ibpt_scene_desc_t *desc,
                          ibpt_diag_t *diag);

/*
 * Parses scene JSON held in memory (`len` bytes, no NUL needed). Mesh
 * paths resolve against `base_dir` (NULL: meshes are refused). Same
 * contract as ibpt_scene_load().
 */
int ibpt_scene_parse(const char *json, size_t len, const char *base_dir,
                     ibpt_scene_desc_t *desc, ibpt_diag_t *diag);
/* ibpt_scene_parse() at an animation frame (see ibpt_scene_load_frame). */
int ibpt_scene_parse_frame(const char *json, size_t len, const char *base_dir, const ibpt_scene_frame_t *frame,
                           ibpt_scene_desc_t *desc, ibpt_diag_t *diag);

/* Frees what a description owns and zeroes it; NULL-safe. */
void ibpt_scene_desc_free(ibpt_scene_desc_t *desc);

/* Appends a triangle or a sphere, growing the arrays. Returns 0,
 * IBPT_ENOMEM, IBPT_ETOOBIG at the caps above, or IBPT_EINVAL for NULL. */
int ibpt_scene_desc_add_triangle(ibpt_scene_desc_t *desc,
                                 const ibpt_desc_triangle_t *tri);
int ibpt_scene_desc_add_sphere(ibpt_scene_desc_t *desc,
                               const ibpt_desc_sphere_t *sphere);

/*
 * Fills `*pbr` with the glTF defaults: white opaque base, metallic 1,
 * roughness 1, no emission (strength 1), no transmission, ior 1.5, alpha
 * cutoff 0.5, single-sided, normal scale 1, no textures (every texref
 * with texture IBPT_NO_INDEX, scale 1, repeat wrap). NULL-safe.
 */
void ibpt_desc_pbr_init(ibpt_desc_pbr_t *pbr);

/* Bytes of one texel in `format` (IBPT_TEX_*), 0 for an unknown one. */
uint32_t ibpt_texture_texel_bytes(uint32_t format);

/*
 * Appends a PBR material called `name` (at most IBPT_SCENE_MAX_NAME - 1
 * bytes; the caller keeps names unique) and stores its material index in
 * `*index` when not NULL. Checks every field (finite factors in range,
 * known modes, texture indices below desc->num_textures, uv_set 0).
 * Returns 0, IBPT_EINVAL for a NULL or a bad field, IBPT_ETOOBIG at the
 * material cap, or IBPT_ENOMEM; on failure the description is unchanged.
 */
int ibpt_scene_desc_add_pbr(ibpt_scene_desc_t *desc, const char *name,
                            const ibpt_desc_pbr_t *pbr, uint32_t *index);

/*
 * Appends a texture, copying its texels, and stores its index in `*index`
 * when not NULL. Returns 0, IBPT_EINVAL for a NULL, an unknown format or
 * a zero side, IBPT_ETOOBIG beyond IBPT_TEX_MAX_SIDE,
 * IBPT_SCENE_MAX_TEXTURES or IBPT_SCENE_TEXEL_BYTES_MAX, or IBPT_ENOMEM;
 * on failure the description is unchanged.
 */
int ibpt_scene_desc_add_texture(ibpt_scene_desc_t *desc, const ibpt_desc_texture_t *tex,
                                uint32_t *index);

/*
 * Builds the BVH and light table and lays everything out as one blob.
 * `*blob` receives a malloc'ed buffer that the caller frees with free().
 * `width`/`height` of 0 keep the scene's film size; others override it.
 */
int ibpt_scene_compile(const ibpt_scene_desc_t *desc, uint32_t width,
                       uint32_t height, ibpt_buf_t *blob, ibpt_diag_t *diag);

/*
 * Reads a scene file and compiles it (ibpt_scene_load, then
 * ibpt_scene_compile with the same film override). `*blob` receives the
 * malloc'ed blob the caller frees; the scene's name (or the path, when it
 * has none) is copied into `name` when it is not NULL.
 */
int ibpt_scene_load_blob(const char *path, uint32_t width, uint32_t height, ibpt_buf_t *blob,
                         char *name, size_t name_len, ibpt_diag_t *diag);

/*
 * ibpt_scene_load_blob() at an animation frame (ibpt_scene_load_frame):
 * every frame of an animation is an ordinary compiled blob.
 */
int ibpt_scene_compile_frame(const char *path, const ibpt_scene_frame_t *frame, uint32_t width, uint32_t height,
                             ibpt_buf_t *blob, char *name, size_t name_len, ibpt_diag_t *diag);

/*
 * Checks that `len` bytes at `data` are a well-formed compiled scene:
 * magic, version, sizes, section bounds and alignment, every index in
 * range, the BVH a tree, finite numbers. Returns 0 or IBPT_EFORMAT with a
 * reason. Nothing is allocated; the blob is never read out of bounds.
 */
int ibpt_scene_validate(const void *data, size_t len, ibpt_diag_t *diag);

/* The oldest blob version ibpt_scene_upgrade() converts: 8 (the current
 * one). Version 7 replaced the BVH's reference table by leaf packets, a
 * larger section, and version 8 added the 8-wide tree CPU devices
 * traverse (made from the binary SAH tree, which the blob does not
 * keep): no conversion in place, so blobs of 5 to 7 are refused here,
 * and the daemon recompiles their stored jobs from the kept input
 * (daemon/store.c; quarantined, with the reason, when it cannot). */
#define IBPT_SCENE_VERSION_OLDEST 8u

/*
 * Converts, in place, a blob of an older version this build still reads
 * (IBPT_SCENE_VERSION_OLDEST up to IBPT_SCENE_VERSION - 1) to
 * IBPT_SCENE_VERSION with the same meaning (no step at present: see
 * IBPT_SCENE_VERSION_OLDEST), so that a stored job
 * renders on across an upgrade; its bytes, so its SHA-256, change. Any
 * other blob (current, newer, too old, too short, misaligned) is left as
 * it is for ibpt_scene_validate() to judge, which must follow. *from (may
 * be NULL) gets the version the header had (0 when it has none). Returns
 * 0, or IBPT_EFORMAT (nothing changed) when an old blob's size or light
 * section is out of bounds.
 */
int ibpt_scene_upgrade(void *data, size_t len, uint32_t *from, ibpt_diag_t *diag);

/* A typed view into a validated blob; points into it, owns nothing. */
typedef struct {
  const ibpt_scene_header_t *header;
#define IBPT_BLOB_VIEW_FIELD_(name, type, num) const type *name;
  IBPT_BLOB_SECTIONS(IBPT_BLOB_VIEW_FIELD_) /* every section (ibpt_types.h) */
#undef IBPT_BLOB_VIEW_FIELD_
} ibpt_scene_blob_view_t;

/* Fills `view` from a blob that ibpt_scene_validate() accepted. */
void ibpt_scene_blob_view(const void *data, ibpt_scene_blob_view_t *view);

/* The camera of a validated blob, as a render EXR records it. */
void ibpt_scene_blob_exr_camera(const void *data, ibpt_exr_camera_t *camera);


#endif
