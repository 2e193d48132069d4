/*
 * Declarations shared between the scene library's source files and not
 * part of its public interface: transforms and the mesh loader that the
 * scene parser uses.
 */
#ifndef IBPT_SCENE_INTERNAL_H
#define IBPT_SCENE_INTERNAL_H

#include <stddef.h>
#include <stdint.h>

#include "ibpt/scene.h"

/*
 * Largest magnitude accepted for any coordinate, length or radiance that a
 * scene gives (and for every mesh vertex once transformed). 1e18 keeps
 * squared lengths, cross products and areas (at most about 1e37) finite in
 * 32-bit floats, whose largest value is about 3.4e38, so that the compiler
 * and the kernels never see an infinity that the scene did not spell out.
 */
#define IBPT_SCENE_COORD_MAX 1e18

/*
 * An affine transform applied to column vectors: p' = lin * p + trans.
 * `cof` is the cofactor matrix of `lin` (det(lin) * lin^-T): it maps a
 * normal of a surface to the normal of the transformed surface with the
 * orientation that the transformed winding gives, also when `lin` mirrors.
 */
typedef struct {
  double lin[3][3];
  double trans[3];
  double cof[3][3];
  double det;
} ibpt_xform_t;

/* Sets `xf` to the identity. */
void ibpt_xform_identity(ibpt_xform_t *xf);

/*
 * Fills `xf->cof` and `xf->det` from `xf->lin`. Returns 0, or IBPT_EINVAL when the
 * linear part is singular or nearly so (|det| below 1e-12 of the cube of
 * its average column length) or not finite.
 */
int ibpt_xform_finish(ibpt_xform_t *xf);


/*
 * Loads the OBJ or PLY mesh `file` (a path relative to `base_dir`, already
 * checked by the caller to be relative and free of ".." components),
 * transforms it by `xf` and appends its triangles to `desc` with the
 * material, emission and emissive flag of `proto`; when proto->has_uv is
 * set, the file's texture coordinates (OBJ "vt", PLY u/v, s/t,
 * texture_u/_v) become each triangle's UV set 0 (glTF's orientation, v
 * down) and its has_uv flag (clear on triangles of a file without them).
 * Zero-area triangles are skipped; a mesh with no
 * triangle left is refused. Vertex normals, when the file has them, become
 * shading normals (transformed by `xf->cof` and renormalised).
 * Returns 0 or a negative code with a reason in `why` (IBPT_WHY_MAX bytes):
 * IBPT_EIO, IBPT_ETOOBIG (file size or triangle cap), IBPT_EPARSE (assimp
 * cannot read the file, or a PLY header declares more elements than the
 * file has bytes), IBPT_ESCENE (bad extension, no triangles,
 * non-finite or out-of-range vertices) or IBPT_ENOMEM. On failure `desc`
 * may hold some of the mesh's triangles; the caller frees `desc`.
 */
int ibpt_mesh_load(const char *base_dir, const char *file, const ibpt_xform_t *xf,
                   const ibpt_desc_triangle_t *proto, ibpt_scene_desc_t *desc, char *why);

/*
 * Corners of one mesh face, at most: assimp's triangulation is quadratic in
 * them (a 150,000-corner face took 40 s); real n-gons have far fewer.
 */
#define IBPT_MESH_POLYGON_MAX 1024u

/*
 * The part of ibpt_mesh_load() after the file is read: imports the `len`
 * bytes at `data` (NUL-terminated one byte past `len`; modified in place:
 * an OBJ's material lines become comments) with the reader that `hint`
 * names ("obj" or "ply"). Same outputs and codes as ibpt_mesh_load(),
 * plus IBPT_EPARSE for a truncated binary PLY or a face index out of range
 * and IBPT_ESCENE for a face of more than IBPT_MESH_POLYGON_MAX corners.
 * The fuzz target fuzz_mesh calls this very function.
 */
int ibpt_mesh_load_memory(char *data, size_t len, const char *hint, const ibpt_xform_t *xf,
                          const ibpt_desc_triangle_t *proto, ibpt_scene_desc_t *desc, char *why);

/* ---- Shared between the OBJ/PLY and the glTF readers (mesh.c) ---- */

struct aiScene;
struct aiMesh;

/* One file that the in-memory file system serves to assimp: `name` is the
 * exact name assimp asks for (a glTF buffer's URI), `data` is not owned. */
typedef struct {
  const char *name;
  const char *data;
  size_t len;
} ibpt_memfile_t;

/*
 * Reads files[0] through assimp with an in-memory file system that serves
 * the `count` files given and refuses every other name, checks the faces
 * (ibpt_mesh_check_faces) and applies the post-processing `steps` (aiProcess_*
 * flags, 0 for none). On success `*out` is the scene, which the caller
 * releases with aiReleaseImport(); else returns IBPT_EPARSE or IBPT_ESCENE
 * with a reason in `why` and `*out` is NULL.
 */
int ibpt_assimp_read(const ibpt_memfile_t *files, size_t count, unsigned steps, const struct aiScene **out,
                     char *why);

/*
 * Checks every face of a scene read without post-processing: at least one
 * corner, at most IBPT_MESH_POLYGON_MAX, every index in range. Returns 0,
 * IBPT_EPARSE or IBPT_ESCENE with a reason.
 */
int ibpt_mesh_check_faces(const struct aiScene *scene, char *why);

/*
 * Appends the triangles of `mesh` transformed by `xf`, each a copy of
 * `proto` (material, emission) with its vertices and shading normals (and
 * UV set 0 when proto->has_uv is set and the mesh has one, the file's
 * tangents with their handedness when proto->has_tangents is set and the
 * mesh has them), and
 * counts them in `*added`; points, lines and zero-area triangles are
 * skipped. Returns 0, IBPT_ETOOBIG (triangle cap), IBPT_ESCENE (a vertex
 * not finite or out of range), IBPT_EPARSE or IBPT_ENOMEM with a reason.
 */
int ibpt_mesh_add_triangles(const struct aiMesh *mesh, const ibpt_xform_t *xf, const ibpt_desc_triangle_t *proto,
                            ibpt_scene_desc_t *desc, uint32_t *added, char *why);

/*
 * Sets a spot light's cone from glTF's half-angles in degrees (0 <= inner
 * < outer <= 90) as Blender's importer and Cycles do: see
 * docs/scene-format.md.
 */
void ibpt_light_spot_cone(double outer_deg, double inner_deg, ibpt_desc_light_t *light);

/* One entry of ibpt-scene/1's "import" list, for gltf.c. */
typedef struct {
  const ibpt_xform_t *xf; /* placement of the whole glTF scene */
  const char *camera_name; /* the glTF camera to use, by name; or NULL */
  long camera_index;       /* by index when camera_name is NULL; -1: none wanted */
  int camera_default;      /* 1: the first camera, else a framing one */
  double *aspect;          /* NULL, or receives the camera's aspectRatio (0: none given) */
  const ibpt_scene_frame_t *frame; /* animations sampled at its time; NULL: none */
} ibpt_gltf_opts_t;

/*
 * Imports the glTF 2.0 file `file` (relative to `base_dir`, checked by the
 * caller; .gltf with its buffers, or .glb) into `desc`: its materials
 * (appended), the triangles of every primitive of every node of its scene
 * (with the node transforms, then opts->xf), its KHR_lights_punctual
 * lights (appended, photometric units converted). When a camera is asked
 * for, it goes into `*camera` and `*has_camera` is set (a framing camera
 * when the file has none and opts->camera_default). Warnings (each
 * unsupported feature once) are appended to desc->warnings. Returns 0 or a
 * negative code with "<file>: <part>: <reason>" in `why`.
 */
int ibpt_gltf_load(const char *base_dir, const char *file, const ibpt_gltf_opts_t *opts, ibpt_scene_desc_t *desc,
                   ibpt_desc_camera_t *camera, int *has_camera, char *why);

/*
 * The part of ibpt_gltf_load() after the files are read: `main` is the
 * .gltf or .glb (`is_glb`), `files` the buffers it names (by URI, as
 * written in it). `label` names the file in messages. The fuzz target
 * fuzz_gltf calls this.
 */
int ibpt_gltf_load_memory(const char *label, const char *main, size_t len, int is_glb, const ibpt_memfile_t *files,
                          size_t nfiles, const ibpt_gltf_opts_t *opts, ibpt_scene_desc_t *desc,
                          ibpt_desc_camera_t *camera, int *has_camera, char *why);

/* A node's animated local transform at one time: the properties whose
 * bit is set in `has` (1 translation, 2 rotation, 4 scale) replace the
 * node's own. */
typedef struct {
  double t[3], r[4], s[3]; /* r: unit quaternion (x, y, z, w) */
  unsigned has;
} ibpt_gltf_trs_t;

struct cJSON;
/*
 * Reads accessor `accessor` as doubles, `comps` per element (float or
 * normalised integer components), at most `max` elements: `*out` (the
 * caller frees it) and `*count`. Returns 0, a positive value when the
 * accessor cannot be read here (a warning is made; the channel is
 * skipped), or a negative code with a reason in `why`.
 */
typedef int (*ibpt_gltf_read_fn)(void *ctx, int accessor, int comps, size_t max, double **out, size_t *count,
                                 char *why);

/*
 * Samples every animation channel of the glTF document `root` (a file of
 * `n_nodes` nodes and `n_accessors` accessors, already checked) at `time`
 * seconds into `trs` (n_nodes entries, zeroed by the caller); see
 * gltf_anim.c for the rules. Warnings go to `desc`. Returns 0 or a
 * negative code with "<label>: <part>: <reason>" in `why`.
 */
int ibpt_gltf_animate(const struct cJSON *root, int n_nodes, int n_accessors, double time, ibpt_gltf_read_fn read,
                      void *ctx, ibpt_gltf_trs_t *trs, ibpt_scene_desc_t *desc, const char *label, char *why);

/* Appends one line to desc->warnings (no effect on a line already there,
 * so that each warning appears once); quietly drops it past a cap. */
void ibpt_scene_desc_warn(ibpt_scene_desc_t *desc, const char *fmt, ...) __attribute__((format(printf, 2, 3)));

/*
 * 1 when every field of a PBR material is in range and its texture
 * indices are below `num_textures` (the checks of
 * ibpt_scene_desc_add_pbr, which the compiler repeats).
 */
int ibpt_desc_pbr_ok(const ibpt_desc_pbr_t *p, uint32_t num_textures);

/* Appends to the PBR table alone (the parser fills the material array
 * itself); returns 0, IBPT_ETOOBIG or IBPT_ENOMEM. */
int ibpt_desc_pbr_push(ibpt_scene_desc_t *desc, const ibpt_desc_pbr_t *pbr, uint32_t *index);

/*
 * Sets IBPT_LIGHT_FLAG_NO_DIRECT_LE on each of the first `narea` lights
 * (the area lights, their pdf_select set) where the LT pass's path of one
 * segment does not lower the variance of the light's pixels (the rule in
 * direct_le.c, from `cam`, the film's size and the primitives), and
 * clears it on the others. Returns 0 or IBPT_ENOMEM (no flag set).
 */
int ibpt_scene_direct_le_rule(ibpt_light_t *lights, uint32_t narea, const ibpt_triangle_t *tris,
                              const ibpt_sphere_t *spheres, const ibpt_camera_t *cam);

/*
 * The same for the environment's light `env_light` (its pdf_select set)
 * of environment type `env_type`: a constant environment is left to VI
 * where VI's density is at least DIRECT_R_MIN times LE's over the whole
 * film (LE's weight below 1% on every path of one segment); a map keeps
 * LE. Returns 0.
 */
int ibpt_scene_direct_le_env(ibpt_light_t *env_light, uint32_t env_type, const ibpt_camera_t *cam);

/* A texture file is refused from its size alone beyond this: a 16k x 16k
 * PNG compresses to well under it. */
#define IBPT_TEXTURE_FILE_MAX (256u << 20)
/* Pixels of one decoded texture (IBPT_TEX_MAX_SIDE squared would be 1
 * GiB of RGBA8; 64 M pixels is an 8k x 8k map, 256 MiB). */
#define IBPT_TEXTURE_MAX_PIXELS (64u << 20)

#endif
