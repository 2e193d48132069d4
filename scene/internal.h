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
 * Fills `xf->cof` and `xf->det` from `xf->lin`. Returns 0, or -1 when the
 * linear part is singular or nearly so (|det| below 1e-12 of the cube of
 * its average column length) or not finite.
 */
int ibpt_xform_finish(ibpt_xform_t *xf);


/*
 * Loads the OBJ or PLY mesh `file` (a path relative to `base_dir`, already
 * checked by the caller to be relative and free of ".." components),
 * transforms it by `xf` and appends its triangles to `desc` with the given
 * material and emission. Zero-area triangles are skipped; a mesh with no
 * triangle left is refused. Vertex normals, when the file has them, become
 * shading normals (transformed by `xf->cof` and renormalised).
 * Returns 0 or a negative code with a reason in `why` (IBPT_WHY_MAX bytes):
 * IBPT_EIO, IBPT_ETOOBIG (file size or triangle cap), IBPT_EPARSE (assimp
 * cannot read the file, or a PLY header declares more elements than the
 * file has bytes), IBPT_ESCENE (bad extension, no triangles,
 * non-finite or out-of-range vertices) or IBPT_ENOMEM. On failure `desc`
 * may hold some of the mesh's triangles; the caller frees `desc`.
 */
int ibpt_mesh_load(const char *base_dir, const char *file,
                   const ibpt_xform_t *xf, uint32_t material,
                   const float emission[3], int emissive,
                   ibpt_scene_desc_t *desc, char *why);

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
int ibpt_mesh_load_memory(char *data, size_t len, const char *hint, const ibpt_xform_t *xf, uint32_t material,
                          const float emission[3], int emissive, ibpt_scene_desc_t *desc, char *why);

/*
 * 1 when every field of a PBR material is in range and its texture
 * indices are below `num_textures` (the checks of
 * ibpt_scene_desc_add_pbr, which the compiler repeats).
 */
int ibpt_desc_pbr_ok(const ibpt_desc_pbr_t *p, uint32_t num_textures);

/* Appends to the PBR table alone (the parser fills the material array
 * itself); returns 0, IBPT_ETOOBIG or IBPT_ENOMEM. */
int ibpt_desc_pbr_push(ibpt_scene_desc_t *desc, const ibpt_desc_pbr_t *pbr, uint32_t *index);

/* A texture file is refused from its size alone beyond this: a 16k x 16k
 * PNG compresses to well under it. */
#define IBPT_TEXTURE_FILE_MAX (256u << 20)
/* Pixels of one decoded texture (IBPT_TEX_MAX_SIDE squared would be 1
 * GiB of RGBA8; 64 M pixels is an 8k x 8k map, 256 MiB). */
#define IBPT_TEXTURE_MAX_PIXELS (64u << 20)

#endif
