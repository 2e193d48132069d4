/*
 * Mesh files (OBJ and PLY) for scene descriptions, read through assimp's C
 * interface, and the small pieces of file and transform handling that the
 * scene parser shares with the mesh loader.
 *
 * The mesh file is read by us, after its size has been checked against
 * IBPT_MESH_FILE_MAX, and handed to assimp through an in-memory file system
 * that serves that one file and refuses every other name. assimp's own
 * aiImportFileFromMemory() would instead pass any other name (an OBJ's
 * "mtllib", for instance) to the real file system relative to the current
 * directory; scenes will arrive over the network in bundles, so a mesh must
 * not be able to make the reader open files of its choosing. An OBJ whose
 * material library is refused this way still loads (assimp warns and uses
 * a default material, which the scene's own material replaces anyway).
 */
#include <ctype.h>
#include <errno.h>
#include <fcntl.h>
#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/stat.h>
#include <unistd.h>

#include <assimp/cfileio.h>
#include <assimp/cimport.h>
#include <assimp/postprocess.h>
#include <assimp/scene.h>

#include "internal.h"

/*
 * Longest path that base_dir and a mesh path may make together. PATH_MAX
 * (4096 on Linux) is what open() accepts; a longer one is refused here
 * with a reason instead of failing later with ENAMETOOLONG.
 */
#define MESH_PATH_MAX 4096u

/* Linear part singular when |det| is below this fraction of the cube of the
 * average column length: about 1e-4 per axis, far below any useful scale. */
#define XFORM_SINGULAR_REL 1e-12

/* Sets `xf` to the identity transform (its cofactors included). */
void ibpt_xform_identity(ibpt_xform_t *xf) {
  memset(xf, 0, sizeof(*xf));
  for (int i = 0; i < 3; i++) xf->lin[i][i] = 1.0;
  ibpt_xform_finish(xf);
}

/*
 * Computes the cofactor matrix and the determinant of `xf->lin`; returns 0,
 * or IBPT_EINVAL when the linear part is singular, nearly singular or not
 * finite.
 */
int ibpt_xform_finish(ibpt_xform_t *xf) {
  const double(*m)[3] = xf->lin;
  /* cof[i][j] is the cofactor of m[i][j]; det = sum_j m[0][j] cof[0][j]. */
  for (int i = 0; i < 3; i++) {
    int i1 = (i + 1) % 3, i2 = (i + 2) % 3;
    for (int j = 0; j < 3; j++) {
      int j1 = (j + 1) % 3, j2 = (j + 2) % 3;
      xf->cof[i][j] = m[i1][j1] * m[i2][j2] - m[i1][j2] * m[i2][j1];
    }
  }
  xf->det = m[0][0] * xf->cof[0][0] + m[0][1] * xf->cof[0][1] +
            m[0][2] * xf->cof[0][2];
  double frob = 0.0;
  for (int i = 0; i < 3; i++)
    for (int j = 0; j < 3; j++) frob += m[i][j] * m[i][j];
  double avg = sqrt(frob / 3.0);
  if (!isfinite(xf->det) || !isfinite(avg) || xf->det == 0.0 ||
      fabs(xf->det) <= XFORM_SINGULAR_REL * avg * avg * avg)
    return IBPT_EINVAL;
  return 0;
}

/*
 * Reads a whole regular file no larger than `cap` into a malloc'ed,
 * NUL-terminated buffer that the caller frees; see internal.h for the codes.
 */

/* ---- An in-memory file system for assimp that serves a fixed list of
 * files (one mesh; a glTF file and the buffers it names) and nothing else. ---- */

/* The files served: the first is the one assimp is asked to read. */
typedef struct {
  const ibpt_memfile_t *files;
  size_t count;
} memfs_t;

typedef struct {
  struct aiFile file; /* first, so that a struct aiFile * converts back */
  const char *data;
  size_t len, pos;
} memfile_t;

static size_t memfile_read(struct aiFile *f, char *buf, size_t size,
                           size_t count) {
  memfile_t *m = (memfile_t *)(void *)f;
  if (size == 0 || count == 0) return 0;
  size_t whole = (m->len - m->pos) / size;
  if (count > whole) count = whole;
  memcpy(buf, m->data + m->pos, count * size);
  m->pos += count * size;
  return count;
}

static size_t memfile_write(struct aiFile *f, const char *buf, size_t size,
                            size_t count) {
  (void)f, (void)buf, (void)size, (void)count;
  return 0;
}

static size_t memfile_tell(struct aiFile *f) {
  return ((memfile_t *)(void *)f)->pos;
}

static size_t memfile_size(struct aiFile *f) {
  return ((memfile_t *)(void *)f)->len;
}

static void memfile_flush(struct aiFile *f) { (void)f; }

static enum aiReturn memfile_seek(struct aiFile *f, size_t off,
                                  enum aiOrigin origin) {
  memfile_t *m = (memfile_t *)(void *)f;
  size_t base;
  switch (origin) {
  case aiOrigin_SET:
    base = 0;
    break;
  case aiOrigin_CUR:
    base = m->pos;
    break;
  case aiOrigin_END:
    base = m->len;
    break;
  default:
    return aiReturn_FAILURE;
  }
  /* assimp passes negative offsets from the end as a wrapped size_t. */
  size_t to = base + off;
  if (to > m->len) return aiReturn_FAILURE;
  m->pos = to;
  return aiReturn_SUCCESS;
}

static struct aiFile *memfs_open(struct aiFileIO *io, const char *name,
                                 const char *mode) {
  const memfs_t *fs = (const memfs_t *)(void *)io->UserData;
  if (name == NULL) return NULL;
  /* assimp's glTF reader prefixes buffer URIs with the model's folder,
   * which is "" or "./" for the names served here. */
  while (name[0] == '.' && name[1] == '/') name += 2;
  const ibpt_memfile_t *hit = NULL;
  for (size_t i = 0; i < fs->count && hit == NULL; i++)
    if (strcmp(name, fs->files[i].name) == 0) hit = &fs->files[i];
  if (hit == NULL) return NULL;
  if (mode != NULL && strpbrk(mode, "wa+") != NULL) return NULL;
  memfile_t *m = calloc(1, sizeof(*m));
  if (m == NULL) return NULL;
  m->file.ReadProc = memfile_read;
  m->file.WriteProc = memfile_write;
  m->file.TellProc = memfile_tell;
  m->file.FileSizeProc = memfile_size;
  m->file.SeekProc = memfile_seek;
  m->file.FlushProc = memfile_flush;
  m->file.UserData = NULL;
  m->data = hit->data;
  m->len = hit->len;
  return &m->file;
}

static void memfs_close(struct aiFileIO *io, struct aiFile *f) {
  (void)io;
  free(f);
}

/* ---- Pre-checks on the file's bytes, before assimp sees them ---- */

/* Bytes of one PLY scalar of type `t` (n bytes long), 0 if unknown. */
static unsigned ply_type_size(const char *t, size_t n) {
  static const struct {
    const char *name;
    unsigned size;
  } types[] = {{"char", 1},   {"uchar", 1},  {"int8", 1},   {"uint8", 1},    {"short", 2},
               {"ushort", 2}, {"int16", 2},  {"uint16", 2}, {"int", 4},      {"uint", 4},
               {"int32", 4},  {"uint32", 4}, {"float", 4},  {"float32", 4},  {"double", 8},
               {"float64", 8}};
  for (size_t i = 0; i < sizeof(types) / sizeof(types[0]); i++)
    if (strlen(types[i].name) == n && memcmp(types[i].name, t, n) == 0) return types[i].size;
  return 0;
}

/* The `k`-th (from 0) blank-separated word of a line: its start and length. */
static size_t line_word(const char *line, size_t n, int k, const char **w) {
  size_t i = 0;
  for (int j = 0;; j++) {
    while (i < n && isspace((unsigned char)line[i])) i++;
    size_t b = i;
    while (i < n && !isspace((unsigned char)line[i])) i++;
    if (j == k) {
      *w = line + b;
      return i - b;
    }
    if (i >= n) return 0;
  }
}

/* A PLY header has at most this many elements and properties per element;
 * real files have two or three elements of a dozen properties. */
#define PLY_ELEMENTS_MAX 64
#define PLY_PROPERTIES_MAX 256

static int word_is(const char *w, size_t n, const char *s) { return n == strlen(s) && memcmp(w, s, n) == 0; }

/*
 * The PLY header, checked strictly before assimp sees the file: its reader
 * crashes on malformed headers (fuzz_mesh found several: a second
 * "format" line, a property with a broken type), reserves memory for the
 * element counts the header declares before it reads them, and reads a
 * binary file cut short past its end into faces whose indices point
 * anywhere (the post-processing then dereferenced them: the daemon's
 * segfault of issue 9). So the header must be "ply", one "format" line
 * (ascii, binary_little_endian or binary_big_endian, 1.0), then only
 * comment/obj_info lines, "element NAME COUNT" and "property TYPE NAME" or
 * "property list CTYPE TYPE NAME" of the known types after an element, up
 * to "end_header"; every element takes at least one byte (a count above
 * the file size is a lie); and in a binary file the elements' fixed-size
 * parts (every scalar property and the count of every list) must fit in
 * the bytes after the header. Returns 0 or IBPT_EPARSE with a reason in
 * `why`.
 */
static int ply_check_header(const char *data, size_t len, char *why) {
  size_t pos = 0;
  int binary = 0, elements = 0, properties = 0;
  unsigned long long need = 0, count = 0, elem_min = 0;
  for (unsigned lineno = 1; pos < len; lineno++) {
    size_t end = pos;
    while (end < len && data[end] != '\n') end++;
    const char *line = data + pos;
    size_t n = end - pos;
    const char *w[6];
    size_t wn[6], nw = 0;
    for (; nw < 6; nw++)
      if ((wn[nw] = line_word(line, n, (int)nw, &w[nw])) == 0) break;
    if (lineno == 1) {
      if (nw != 1 || !word_is(w[0], wn[0], "ply")) return snprintf(why, IBPT_WHY_MAX, "not a PLY file"), IBPT_EPARSE;
    } else if (lineno == 2) {
      if (nw != 3 || !word_is(w[0], wn[0], "format") || !word_is(w[2], wn[2], "1.0") ||
          !(word_is(w[1], wn[1], "ascii") || word_is(w[1], wn[1], "binary_little_endian") ||
            word_is(w[1], wn[1], "binary_big_endian")))
        return snprintf(why, IBPT_WHY_MAX,
                        "PLY line 2 must be \"format ascii|binary_little_endian|binary_big_endian 1.0\""),
               IBPT_EPARSE;
      binary = !word_is(w[1], wn[1], "ascii");
    } else if (nw > 0 && (word_is(w[0], wn[0], "comment") || word_is(w[0], wn[0], "obj_info"))) {
      /* free text */
    } else if (nw > 0 && (word_is(w[0], wn[0], "element") || word_is(w[0], wn[0], "end_header"))) {
      /* The previous element is complete: count * its fixed bytes. */
      unsigned long long bytes;
      if (__builtin_mul_overflow(count, elem_min, &bytes) || __builtin_add_overflow(need, bytes, &need))
        need = ULLONG_MAX;
      count = elem_min = 0;
      properties = 0;
      if (word_is(w[0], wn[0], "end_header")) {
        if (nw != 1) return snprintf(why, IBPT_WHY_MAX, "PLY line %u: \"end_header\" takes nothing", lineno), IBPT_EPARSE;
        size_t body = end < len ? len - end - 1 : 0;
        if (binary && need > body) {
          snprintf(why, IBPT_WHY_MAX,
                   "binary PLY is truncated: its header declares elements of at least %llu bytes but only "
                   "%zu bytes follow the header",
                   need, body);
          return IBPT_EPARSE;
        }
        return 0;
      }
      if (nw != 3 || ++elements > PLY_ELEMENTS_MAX)
        return snprintf(why, IBPT_WHY_MAX, "PLY line %u: must be \"element NAME COUNT\" (at most %d elements)",
                        lineno, PLY_ELEMENTS_MAX),
               IBPT_EPARSE;
      int over = 0;
      for (size_t i = 0; i < wn[2]; i++) {
        if (!isdigit((unsigned char)w[2][i]))
          return snprintf(why, IBPT_WHY_MAX, "PLY line %u: the element count must be a number", lineno), IBPT_EPARSE;
        if (count > (ULLONG_MAX - 9) / 10) over = 1;
        else count = count * 10 + (unsigned)(w[2][i] - '0');
      }
      if (over || count > (unsigned long long)len) {
        snprintf(why, IBPT_WHY_MAX,
                 "PLY header declares %s%llu elements but the file has "
                 "only %zu bytes",
                 over ? "over " : "", count, len);
        return IBPT_EPARSE;
      }
    } else if (nw > 0 && word_is(w[0], wn[0], "property")) {
      int list = nw >= 2 && word_is(w[1], wn[1], "list");
      unsigned cs = list && nw == 5 ? ply_type_size(w[2], wn[2]) : 0;
      unsigned ts = list ? (nw == 5 ? ply_type_size(w[3], wn[3]) : 0) : (nw == 3 ? ply_type_size(w[1], wn[1]) : 0);
      int ok = elements > 0 && ++properties <= PLY_PROPERTIES_MAX && ts > 0 && (!list || (cs > 0 && cs <= 4)) &&
               !(list && (word_is(w[2], wn[2], "float") || word_is(w[2], wn[2], "float32") ||
                          word_is(w[2], wn[2], "double") || word_is(w[2], wn[2], "float64")));
      if (!ok)
        return snprintf(why, IBPT_WHY_MAX,
                        "PLY line %u: must be \"property TYPE NAME\" or \"property list COUNT_TYPE TYPE NAME\" "
                        "of the PLY types, after an element (at most %d per element)",
                        lineno, PLY_PROPERTIES_MAX),
               IBPT_EPARSE;
      elem_min += list ? cs : ts;
    } else {
      return snprintf(why, IBPT_WHY_MAX, "PLY line %u: not a header line (no \"end_header\" before it?)", lineno),
             IBPT_EPARSE;
    }
    pos = end + 1;
  }
  snprintf(why, IBPT_WHY_MAX, "PLY header without \"end_header\"");
  return IBPT_EPARSE;
}

/*
 * Turns an OBJ's "usemtl" and "mtllib" lines into comments, in place.
 * The scene gives each mesh its material, so an OBJ's own materials are
 * never used; and assimp's OBJ reader looks each material name up
 * linearly and its PreTransformVertices step pairs meshes with materials,
 * so a few hundred KB of "usemtl mN" lines took tens of seconds
 * (quadratic: 40,000 of them, 860 KB, 5 s to read and 28 s to
 * post-process). Without them the file reads in linear time.
 */
static void obj_drop_materials(char *data, size_t len) {
  size_t pos = 0;
  while (pos < len) {
    size_t b = pos;
    while (b < len && (data[b] == ' ' || data[b] == '\t')) b++;
    if ((len - b >= 7 && memcmp(data + b, "usemtl", 6) == 0 && isspace((unsigned char)data[b + 6])) ||
        (len - b >= 7 && memcmp(data + b, "mtllib", 6) == 0 && isspace((unsigned char)data[b + 6])))
      data[b] = '#';
    const char *nl = memchr(data + pos, '\n', len - pos);
    if (!nl) break;
    pos = (size_t)(nl - data) + 1;
  }
}

/*
 * Checks the faces of a scene that assimp read without post-processing:
 * every index in range (a truncated or corrupt file can hold faces that
 * point past the vertices, and the post-processing steps index with them
 * unchecked), at least one corner, and at most IBPT_MESH_POLYGON_MAX corners per face (assimp's
 * triangulation of a polygon is quadratic in its corners: one face of
 * 60,000 corners, 120 KB of OBJ, took 6 s, of 150,000 about 40 s). Returns
 * 0 or IBPT_EPARSE / IBPT_ESCENE with a reason.
 */
int ibpt_mesh_check_faces(const struct aiScene *scene, char *why) {
  for (unsigned m = 0; m < scene->mNumMeshes; m++) {
    const struct aiMesh *mesh = scene->mMeshes ? scene->mMeshes[m] : NULL;
    if (mesh == NULL || mesh->mFaces == NULL) continue;
    for (unsigned f = 0; f < mesh->mNumFaces; f++) {
      const struct aiFace *face = &mesh->mFaces[f];
      if (face->mNumIndices > IBPT_MESH_POLYGON_MAX) {
        snprintf(why, IBPT_WHY_MAX,
                 "face %u has %u corners, more than %u (IBPT_MESH_POLYGON_MAX; triangulate it beforehand)", f,
                 face->mNumIndices, IBPT_MESH_POLYGON_MAX);
        return IBPT_ESCENE;
      }
      /* assimp's SortByPType indexed a table with mNumIndices - 1. */
      if (face->mNumIndices == 0 || face->mIndices == NULL) {
        snprintf(why, IBPT_WHY_MAX, "face %u has no corners", f);
        return IBPT_EPARSE;
      }
      for (unsigned k = 0; k < face->mNumIndices; k++)
        if (face->mIndices[k] >= mesh->mNumVertices || mesh->mVertices == NULL) {
          snprintf(why, IBPT_WHY_MAX, "face %u refers to vertex %u of %u (a truncated or corrupt file?)", f,
                   face->mIndices[k], mesh->mNumVertices);
          return IBPT_EPARSE;
        }
    }
  }
  return 0;
}

/* ---- Loading ---- */

static int vec_finite_in_range(const double v[3]) {
  for (int i = 0; i < 3; i++)
    if (!isfinite(v[i]) || fabs(v[i]) > IBPT_SCENE_COORD_MAX) return 0;
  return 1;
}

/*
 * Transforms the normal `n` with the cofactor matrix and normalises it
 * into `out`. Returns 0, or IBPT_EINVAL when the normal is zero or not
 * finite.
 */
static int xform_normal(const ibpt_xform_t *xf, const struct aiVector3D *n,
                        float out[3]) {
  double in[3] = {n->x, n->y, n->z}, r[3], len2 = 0.0;
  for (int i = 0; i < 3; i++) {
    r[i] = xf->cof[i][0] * in[0] + xf->cof[i][1] * in[1] +
           xf->cof[i][2] * in[2];
    len2 += r[i] * r[i];
  }
  if (!isfinite(len2) || !(len2 > 0.0)) return IBPT_EINVAL;
  double inv = 1.0 / sqrt(len2);
  for (int i = 0; i < 3; i++) out[i] = (float)(r[i] * inv);
  return 0;
}

/* Appends the triangles of one assimp mesh; see internal.h. */
int ibpt_mesh_add_triangles(const struct aiMesh *mesh, const ibpt_xform_t *xf, const ibpt_desc_triangle_t *proto,
                            ibpt_scene_desc_t *desc, uint32_t *added, char *why) {
  if (mesh->mVertices == NULL || mesh->mFaces == NULL) return 0;
  for (unsigned f = 0; f < mesh->mNumFaces; f++) {
    const struct aiFace *face = &mesh->mFaces[f];
    if (face->mNumIndices != 3 || face->mIndices == NULL) continue;
    ibpt_desc_triangle_t tri = *proto;
    int normals_ok = mesh->mNormals != NULL;
    for (int k = 0; k < 3; k++) {
      unsigned idx = face->mIndices[k];
      if (idx >= mesh->mNumVertices) {
        snprintf(why, IBPT_WHY_MAX,
                 "face %u refers to vertex %u of %u", f, idx,
                 mesh->mNumVertices);
        return IBPT_EPARSE;
      }
      const struct aiVector3D *p = &mesh->mVertices[idx];
      double in[3] = {p->x, p->y, p->z}, w[3];
      if (!vec_finite_in_range(in)) {
        snprintf(why, IBPT_WHY_MAX,
                 "triangle %u has a vertex that is not finite or exceeds "
                 "+-%g",
                 f, IBPT_SCENE_COORD_MAX);
        return IBPT_ESCENE;
      }
      for (int i = 0; i < 3; i++)
        w[i] = xf->lin[i][0] * in[0] + xf->lin[i][1] * in[1] +
               xf->lin[i][2] * in[2] + xf->trans[i];
      if (!vec_finite_in_range(w)) {
        snprintf(why, IBPT_WHY_MAX,
                 "triangle %u has a vertex outside +-%g once transformed", f,
                 IBPT_SCENE_COORD_MAX);
        return IBPT_ESCENE;
      }
      for (int i = 0; i < 3; i++) tri.v[k][i] = (float)w[i];
      if (normals_ok && xform_normal(xf, &mesh->mNormals[idx], tri.n[k]))
        normals_ok = 0;
      /* UV set 0 when the caller asks for it (proto->has_uv) and the mesh
       * has it; assimp flipped glTF's v (v' = 1 - v), which is undone. */
      if (proto->has_uv && mesh->mTextureCoords[0] != NULL) {
        tri.uv[k][0] = mesh->mTextureCoords[0][idx].x;
        tri.uv[k][1] = 1.0f - mesh->mTextureCoords[0][idx].y;
      }
    }
    tri.has_normals = normals_ok;
    if (!normals_ok) memset(tri.n, 0, sizeof(tri.n));
    /* Tangents from the file when the caller asks (proto->has_tangents)
     * and the mesh has them with normals: xyz through the linear part,
     * the handedness w from the (transformed) bitangent, which assimp
     * built as w * cross(n, t). */
    tri.has_tangents = proto->has_tangents && normals_ok && mesh->mTangents != NULL && mesh->mBitangents != NULL;
    for (int k = 0; k < 3 && tri.has_tangents; k++) {
      unsigned idx = face->mIndices[k];
      const struct aiVector3D *t = &mesh->mTangents[idx], *b = &mesh->mBitangents[idx];
      double tw[3], bw[3], l2 = 0;
      for (int i = 0; i < 3; i++) {
        tw[i] = xf->lin[i][0] * t->x + xf->lin[i][1] * t->y + xf->lin[i][2] * t->z;
        bw[i] = xf->lin[i][0] * b->x + xf->lin[i][1] * b->y + xf->lin[i][2] * b->z;
        l2 += tw[i] * tw[i];
      }
      const float *n = tri.n[k];
      double c[3] = {n[1] * tw[2] - n[2] * tw[1], n[2] * tw[0] - n[0] * tw[2], n[0] * tw[1] - n[1] * tw[0]};
      double hand = c[0] * bw[0] + c[1] * bw[1] + c[2] * bw[2];
      if (!isfinite(l2) || !(l2 > 0.0) || !isfinite(hand)) {
        tri.has_tangents = 0;
        break;
      }
      for (int i = 0; i < 3; i++) tri.tangent[k][i] = (float)(tw[i] / sqrt(l2));
      tri.tangent[k][3] = hand < 0 ? -1.0f : 1.0f;
    }
    if (!tri.has_tangents) memset(tri.tangent, 0, sizeof(tri.tangent));
    tri.has_uv = proto->has_uv && mesh->mTextureCoords[0] != NULL;
    if (!tri.has_uv) memset(tri.uv, 0, sizeof(tri.uv));
    for (int k = 0; k < 6 && tri.has_uv; k++)
      if (!isfinite(tri.uv[k / 2][k % 2]) || fabsf(tri.uv[k / 2][k % 2]) > 1e6f) tri.has_uv = 0;
    /* Zero-area test on the float vertices that the renderer will see. */
    double e1[3], e2[3];
    for (int i = 0; i < 3; i++) {
      e1[i] = (double)tri.v[1][i] - tri.v[0][i];
      e2[i] = (double)tri.v[2][i] - tri.v[0][i];
    }
    double c0 = e1[1] * e2[2] - e1[2] * e2[1];
    double c1 = e1[2] * e2[0] - e1[0] * e2[2];
    double c2 = e1[0] * e2[1] - e1[1] * e2[0];
    if (c0 == 0.0 && c1 == 0.0 && c2 == 0.0) continue;
    int err = ibpt_scene_desc_add_triangle(desc, &tri);
    if (err == IBPT_ETOOBIG) {
      snprintf(why, IBPT_WHY_MAX,
               "the scene would exceed the cap of %u triangles "
               "(IBPT_SCENE_MAX_TRIANGLES)",
               IBPT_SCENE_MAX_TRIANGLES);
      return err;
    }
    if (err) {
      snprintf(why, IBPT_WHY_MAX, "out of memory");
      return err;
    }
    (*added)++;
  }
  return 0;
}

/*
 * Loads one OBJ or PLY mesh, transforms it and appends its triangles to
 * `desc`; the assimp scene and the file buffer are released before it
 * returns. Codes and ownership as described in internal.h.
 */
int ibpt_mesh_load(const char *base_dir, const char *file, const ibpt_xform_t *xf,
                   const ibpt_desc_triangle_t *proto, ibpt_scene_desc_t *desc, char *why) {
  /* The extension decides the reader: the last '.' of the last component. */
  const char *slash = strrchr(file, '/');
  const char *dot = strrchr(slash ? slash + 1 : file, '.');
  const char *hint = NULL;
  if (dot != NULL && strcasecmp(dot + 1, "obj") == 0) hint = "obj";
  else if (dot != NULL && strcasecmp(dot + 1, "ply") == 0) hint = "ply";
  if (hint == NULL) {
    snprintf(why, IBPT_WHY_MAX,
             "unsupported mesh file extension (expected .obj or .ply)");
    return IBPT_ESCENE;
  }

  char path[MESH_PATH_MAX];
  int n = snprintf(path, sizeof(path), "%s/%s", base_dir, file);
  if (n < 0 || (size_t)n >= sizeof(path)) {
    snprintf(why, IBPT_WHY_MAX, "path is longer than %u bytes",
             MESH_PATH_MAX - 1);
    return IBPT_ESCENE;
  }
  char *data = NULL;
  size_t len = 0;
  int err = ibpt_file_read_capped(path, IBPT_MESH_FILE_MAX, &data, &len,
                                  why);
  if (err) {
    size_t used = strlen(why);
    if (err == IBPT_ETOOBIG && used < IBPT_WHY_MAX)
      snprintf(why + used, IBPT_WHY_MAX - used, " (IBPT_MESH_FILE_MAX)");
    return err;
  }
  err = ibpt_mesh_load_memory(data, len, hint, xf, proto, desc, why);
  free(data);
  return err;
}

/*
 * Imports the mesh in `data` (`len` bytes, modified in place) with the
 * reader that `hint` ("obj" or "ply") names; see internal.h.
 */
int ibpt_mesh_load_memory(char *data, size_t len, const char *hint, const ibpt_xform_t *xf,
                          const ibpt_desc_triangle_t *proto, ibpt_scene_desc_t *desc, char *why) {
  int err;
  if (strcmp(hint, "ply") == 0) {
    if ((err = ply_check_header(data, len, why)) != 0) return err;
  } else if (strcmp(hint, "obj") == 0) {
    obj_drop_materials(data, len);
  } else {
    snprintf(why, IBPT_WHY_MAX, "unsupported mesh format \"%.16s\" (expected obj or ply)", hint);
    return IBPT_ESCENE;
  }

  /* The name only carries the extension that selects assimp's reader. */
  char name[16];
  snprintf(name, sizeof(name), "ibpt-mesh.%s", hint);
  ibpt_memfile_t file = {name, data, len};
  const struct aiScene *scene = NULL;
  if ((err = ibpt_assimp_read(&file, 1, aiProcess_Triangulate | aiProcess_PreTransformVertices, &scene, why)))
    return err;

  /* The caller's material, emission and UV wish; no file tangents (the
   * kernels derive them from the UVs). OBJ "vt" and PLY u/v, s/t,
   * texture_u/texture_v (and _s/_t) are assimp's UV set 0, with v up
   * (OpenGL's convention), which ibpt_mesh_add_triangles turns into
   * glTF's v down as for glTF meshes. */
  ibpt_desc_triangle_t tp;
  memset(&tp, 0, sizeof(tp));
  tp.material = proto->material;
  tp.emissive = proto->emissive;
  tp.two_sided = proto->two_sided;
  memcpy(tp.emission, proto->emission, sizeof(tp.emission));
  tp.has_uv = proto->has_uv;
  uint32_t added = 0;
  err = 0;
  for (unsigned m = 0; m < scene->mNumMeshes && err == 0; m++)
    if (scene->mMeshes != NULL && scene->mMeshes[m] != NULL)
      err = ibpt_mesh_add_triangles(scene->mMeshes[m], xf, &tp, desc, &added, why);
  aiReleaseImport(scene);
  if (err) return err;
  if (added == 0) {
    snprintf(why, IBPT_WHY_MAX, "no triangle of nonzero area");
    return IBPT_ESCENE;
  }
  return 0;
}

/*
 * Reads files[0] through assimp with an in-memory file system serving
 * `files` only, checks its faces and applies `steps`; see internal.h.
 */
int ibpt_assimp_read(const ibpt_memfile_t *files, size_t count, unsigned steps, const struct aiScene **out,
                     char *why) {
  *out = NULL;
  memfs_t fs = {files, count};
  struct aiFileIO io = {memfs_open, memfs_close, (aiUserData)(void *)&fs};
  /* Read with assimp's own validation but without post-processing: the
   * faces are checked before any step indexes vertices with them (see
   * ibpt_mesh_check_faces). The validation must run here, in the import:
   * when it fails inside aiApplyPostProcessing(), assimp 5.2 frees the
   * scene and then reads it again (a use after free, found by fuzz_mesh). */
  const struct aiScene *scene = aiImportFileExWithProperties(files[0].name, aiProcess_ValidateDataStructure, &io, NULL);
  if (scene == NULL) {
    const char *ai = aiGetErrorString();
    snprintf(why, IBPT_WHY_MAX, "cannot read the mesh: %.200s", ai && *ai ? ai : "unknown assimp error");
    return IBPT_EPARSE;
  }
  int err = ibpt_mesh_check_faces(scene, why);
  if (err) {
    aiReleaseImport(scene);
    return err;
  }
  /* These steps do not fail (only the validation can). Points and lines
   * are skipped by the callers, so the meshes need no sorting by primitive
   * type (aiProcess_SortByPType, which crashed on faces without corners). */
  if (steps) scene = aiApplyPostProcessing(scene, steps);
  if (scene == NULL) {
    const char *ai = aiGetErrorString();
    snprintf(why, IBPT_WHY_MAX, "cannot read the mesh: %.200s", ai && *ai ? ai : "unknown assimp error");
    return IBPT_EPARSE;
  }
  *out = scene;
  return 0;
}
