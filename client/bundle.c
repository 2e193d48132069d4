/*
 * Scene bundles for upload. A scene that names mesh files travels as a
 * tar built in memory with libarchive: "scene.json" (the scene file as it
 * is, byte for byte) and then each mesh file under the relative path the
 * scene gives it, so that the daemon can unpack the tar into a folder and
 * load "scene.json" from there. A scene without meshes travels as its
 * JSON.
 *
 * Mesh paths follow the scene reader's rules (scene/parse.c):
 * relative to the scene's folder, no ".." components. They are checked
 * here again because the bundle is built from the raw JSON, before and
 * apart from the reader.
 *
 * Entries are written deterministically (mode 0644, owner 0, time 0,
 * pax/ustar format, each file once in the order the shapes name them), so
 * the same scene always gives the same bytes.
 */
#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/stat.h>
#include <unistd.h>

#include <archive.h>
#include <archive_entry.h>
#include <cjson/cJSON.h>

#include "ibpt/scene.h"
#include "ibpt/client.h"

/* Bytes copied from a mesh file into the tar at a time. */
#define COPY_CHUNK (256u << 10)

/* The tar being written: a growing buffer under the bundle's cap. */
typedef struct {
  char *base;
  size_t len, alloc, cap;
  int too_big, nomem;
} tar_buf_t;

/* libarchive's write callback: the bytes written, or -1 (libarchive's
 * failure value, not an IBPT_E* code) with the cause in too_big or nomem
 * and archive_set_error(). */
static la_ssize_t tar_write(struct archive *a, void *user, const void *data, size_t n) {
  tar_buf_t *t = user;
  if (n > t->cap - t->len) {
    t->too_big = 1;
    archive_set_error(a, EFBIG, "bundle exceeds its cap");
    return -1;
  }
  if (t->len + n > t->alloc) {
    size_t c = t->alloc ? t->alloc : (size_t)1 << 16;
    while (c < t->len + n) c *= 2;
    if (c > t->cap) c = t->cap;
    char *p = realloc(t->base, c);
    if (p == NULL) {
      t->nomem = 1;
      archive_set_error(a, ENOMEM, "out of memory");
      return -1;
    }
    t->base = p;
    t->alloc = c;
  }
  memcpy(t->base + t->len, data, n);
  t->len += n;
  return (la_ssize_t)n;
}

int ibpt_bundle_check_path(const char *file, const char *where, ibpt_diag_t *diag) {
  if (file == NULL || file[0] == '\0')
    return ibpt_diag_set(diag, IBPT_ESCENE, "%s: must not be empty", where);
  if (file[0] == '/')
    return ibpt_diag_set(diag, IBPT_ESCENE,
                         "%s: \"%s\" must be a path relative to the scene's folder (absolute "
                         "paths are refused)",
                         where, file);
  for (const char *p = file; *p; p++)
    if ((unsigned char)*p < 0x20 || *p == 0x7f)
      return ibpt_diag_set(diag, IBPT_ESCENE, "%s: contains a control character", where);
  for (const char *p = file; *p;) {
    const char *e = strchr(p, '/');
    size_t n = e ? (size_t)(e - p) : strlen(p);
    if (n == 2 && p[0] == '.' && p[1] == '.')
      return ibpt_diag_set(diag, IBPT_ESCENE,
                           "%s: \"%s\" must not contain \"..\" components (mesh files must lie "
                           "inside the scene's folder)",
                           where, file);
    p += n;
    if (*p == '/') p++;
  }
  if (strcmp(file, IBPT_BUNDLE_SCENE_NAME) == 0)
    return ibpt_diag_set(diag, IBPT_ESCENE,
                         "%s: a mesh cannot be called \"%s\", the name of the bundle's scene",
                         where, IBPT_BUNDLE_SCENE_NAME);
  return 0;
}

/* Reads a whole regular file of at most `cap` bytes into a malloc'ed
 * buffer (NUL-terminated, not counted). */
static int read_capped(const char *path, size_t cap, char **out, size_t *len,
                       ibpt_diag_t *diag) {
  int fd = open(path, O_RDONLY | O_CLOEXEC);
  if (fd < 0) return ibpt_diag_set(diag, IBPT_EIO, "%s: %s", path, strerror(errno));
  struct stat st;
  if (fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
    close(fd);
    return ibpt_diag_set(diag, IBPT_EIO, "%s: not a regular file", path);
  }
  if ((unsigned long long)st.st_size > cap) {
    close(fd);
    return ibpt_diag_set(diag, IBPT_ETOOBIG, "%s: %lld bytes exceed the cap of %zu", path,
                         (long long)st.st_size, cap);
  }
  size_t n = (size_t)st.st_size;
  char *buf = malloc(n + 1);
  if (buf == NULL) {
    close(fd);
    return ibpt_diag_set(diag, IBPT_ENOMEM, "%s: out of memory", path);
  }
  size_t got = 0;
  while (got < n) {
    ssize_t r = read(fd, buf + got, n - got);
    if (r < 0 && errno == EINTR) continue;
    if (r <= 0) {
      int e = r < 0 ? errno : 0;
      free(buf);
      close(fd);
      return ibpt_diag_set(diag, IBPT_EIO, "%s: %s", path,
                           e ? strerror(e) : "file shrank while being read");
    }
    got += (size_t)r;
  }
  close(fd);
  buf[n] = '\0';
  *out = buf;
  *len = n;
  return 0;
}

/* Writes one regular-file header of `size` bytes. */
static int write_header(struct archive *a, const char *name, size_t size) {
  struct archive_entry *e = archive_entry_new();
  if (e == NULL) return ARCHIVE_FATAL;
  archive_entry_set_pathname(e, name);
  archive_entry_set_size(e, (la_int64_t)size);
  archive_entry_set_filetype(e, AE_IFREG);
  archive_entry_set_perm(e, 0644);
  archive_entry_set_mtime(e, 0, 0);
  int r = archive_write_header(a, e);
  archive_entry_free(e);
  return r;
}

/* The reason libarchive failed, told from the buffer's flags first. */
static int tar_error(struct archive *a, const tar_buf_t *t, const char *scene, size_t cap,
                     ibpt_diag_t *diag) {
  if (t->too_big)
    return ibpt_diag_set(diag, IBPT_ETOOBIG,
                         "%s: the bundle (scene and meshes) exceeds the client's cap of %zu bytes",
                         scene, cap);
  if (t->nomem) return ibpt_diag_set(diag, IBPT_ENOMEM, "%s: out of memory", scene);
  return ibpt_diag_set(diag, IBPT_EIO, "%s: building the bundle: %s", scene,
                       archive_error_string(a) ? archive_error_string(a) : "libarchive failed");
}

/* Appends the file `name` (resolved against `dir`) to the tar; `from` is
 * the part of the scene that names it (its messages say so), NULL for the
 * model sent as the scene. */
static int add_mesh(struct archive *a, const tar_buf_t *t, const char *scene, size_t cap,
                    const char *dir, const char *name, const char *from, const char *entry, char *chunk,
                    ibpt_diag_t *diag) {
  char what[160];
  snprintf(what, sizeof(what), "%s%s", from ? from : "", from ? ": " : "");
  size_t pn = strlen(dir) + strlen(name) + 2;
  char *path = malloc(pn);
  if (path == NULL) return ibpt_diag_set(diag, IBPT_ENOMEM, "out of memory");
  snprintf(path, pn, "%s/%s", dir, name);
  int err = 0;
  int fd = open(path, O_RDONLY | O_CLOEXEC);
  struct stat st;
  if (fd < 0) {
    err = ibpt_diag_set(diag, IBPT_EIO, "%s: %s\"%s\": %s", scene, what, name, strerror(errno));
  } else if (fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
    err = ibpt_diag_set(diag, IBPT_EIO, "%s: %s\"%s\": not a regular file", scene, what, name);
  } else if ((unsigned long long)st.st_size > IBPT_MESH_FILE_MAX) {
    err = ibpt_diag_set(diag, IBPT_ETOOBIG,
                        "%s: %s\"%s\": %lld bytes exceed the cap of %u (IBPT_MESH_FILE_MAX)",
                        scene, what, name, (long long)st.st_size, IBPT_MESH_FILE_MAX);
  } else if ((unsigned long long)st.st_size > cap - t->len) {
    err = ibpt_diag_set(diag, IBPT_ETOOBIG,
                        "%s: the bundle (scene and meshes) exceeds the client's cap of %zu bytes",
                        scene, cap);
  } else {
    size_t size = (size_t)st.st_size, done = 0;
    if (write_header(a, entry ? entry : name, size) != ARCHIVE_OK) err = tar_error(a, t, scene, cap, diag);
    while (!err && done < size) {
      size_t want = size - done < COPY_CHUNK ? size - done : COPY_CHUNK;
      ssize_t r = read(fd, chunk, want);
      if (r < 0 && errno == EINTR) continue;
      if (r <= 0) {
        err = ibpt_diag_set(diag, IBPT_EIO, "%s: %s\"%s\": %s", scene, what, name,
                            r < 0 ? strerror(errno) : "file shrank while being read");
        break;
      }
      if (archive_write_data(a, chunk, (size_t)r) != r) err = tar_error(a, t, scene, cap, diag);
      done += (size_t)r;
    }
  }
  if (fd >= 0) close(fd);
  free(path);
  return err;
}

/* The files of a bundle, each once, in the order they are named, each
 * with the first part of the scene that names it (NULL: the model). */
typedef struct {
  char **v, **from;
  size_t n, cap;
} names_t;

static int names_add(names_t *l, const char *s, const char *from, ibpt_diag_t *diag) {
  for (size_t k = 0; k < l->n; k++)
    if (strcmp(l->v[k], s) == 0) return 0;
  if (l->n == l->cap) {
    size_t c = l->cap ? 2 * l->cap : 16;
    char **v = realloc(l->v, c * sizeof(*v));
    if (v == NULL) return ibpt_diag_set(diag, IBPT_ENOMEM, "out of memory");
    l->v = v;
    char **f = realloc(l->from, c * sizeof(*f));
    if (f == NULL) return ibpt_diag_set(diag, IBPT_ENOMEM, "out of memory");
    l->from = f;
    l->cap = c;
  }
  l->from[l->n] = NULL;
  if ((l->v[l->n] = strdup(s)) == NULL || (from && (l->from[l->n] = strdup(from)) == NULL)) {
    free(l->v[l->n]);
    return ibpt_diag_set(diag, IBPT_ENOMEM, "out of memory");
  }
  l->n++;
  return 0;
}

static void names_free(names_t *l) {
  for (size_t k = 0; k < l->n; k++) {
    free(l->v[k]);
    free(l->from[k]);
  }
  free(l->v);
  free(l->from);
}

/* Says whether `f` ends in `ext` (any case). */
static int has_ext(const char *f, const char *ext) {
  size_t n = strlen(f), e = strlen(ext);
  return n > e && strcasecmp(f + n - e, ext) == 0;
}

/* Bytes of a .gltf's JSON that the client reads to find its files (the
 * reader's own cap, GLTF_JSON_MAX in scene/gltf.c). */
#define GLTF_JSON_CAP (64u << 20)

/*
 * Adds the files that the .gltf `rel` (relative to `dir`) names: its
 * buffers' and images' URIs that are not data: URIs, %-decoded, relative
 * to the .gltf's folder, each checked like a mesh path. A .glb carries
 * its own buffer and is added as it is.
 */
static int add_gltf_files(names_t *l, const char *dir, const char *rel, const char *scene, ibpt_diag_t *diag) {
  if (!has_ext(rel, ".gltf")) return 0;
  size_t pn = strlen(dir) + strlen(rel) + 2;
  char *path = malloc(pn);
  if (path == NULL) return ibpt_diag_set(diag, IBPT_ENOMEM, "out of memory");
  snprintf(path, pn, "%s/%s", dir, rel);
  char *json = NULL;
  size_t len = 0;
  int err = read_capped(path, GLTF_JSON_CAP, &json, &len, diag);
  free(path);
  if (err) return err;
  cJSON *root = cJSON_ParseWithLength(json, len);
  free(json);
  if (root == NULL) return ibpt_diag_set(diag, IBPT_EPARSE, "%s: \"%s\": not valid JSON", scene, rel);
  const char *slash = strrchr(rel, '/');
  int prefix = slash ? (int)(slash - rel) + 1 : 0;
  static const char *const arrays[] = {"buffers", "images"};
  for (int a = 0; a < 2 && !err; a++) {
    int i = 0;
    const cJSON *it;
    cJSON_ArrayForEach(it, cJSON_GetObjectItemCaseSensitive(root, arrays[a])) {
      const cJSON *u = cJSON_GetObjectItemCaseSensitive(it, "uri");
      if (cJSON_IsString(u) && strncmp(u->valuestring, "data:", 5) != 0) {
        size_t ul = strlen(u->valuestring);
        char *name = malloc((size_t)prefix + ul + 1), where[96];
        if (name == NULL) {
          err = ibpt_diag_set(diag, IBPT_ENOMEM, "out of memory");
          break;
        }
        memcpy(name, rel, (size_t)prefix);
        size_t o = (size_t)prefix;
        int bad = strchr(u->valuestring, ':') != NULL || strchr(u->valuestring, '\\') != NULL;
        for (const char *p = u->valuestring; *p && !bad; p++) {
          if (*p == '%') {
            if (p[1] == '\0' || p[2] == '\0') {
              bad = 1;
              break;
            }
            char hex[3] = {p[1], p[2], 0};
            char *end;
            long ch = strtol(hex, &end, 16);
            if (end != hex + 2 || ch == 0 || ch == '/') bad = 1;
            name[o++] = (char)ch;
            p += 2;
          } else {
            name[o++] = *p;
          }
        }
        name[o] = '\0';
        snprintf(where, sizeof(where), "%.40s: %s[%d].uri", rel, arrays[a], i);
        ibpt_diag_t d = {{0}};
        if (bad)
          err = ibpt_diag_set(diag, IBPT_ESCENE, "%s: %s: must be a relative file name (no scheme, no "
                              "backslash, no escaped '/')", scene, where);
        else if ((err = ibpt_bundle_check_path(name + prefix, where, &d)) != 0)
          ibpt_diag_set(diag, err, "%s: %s", scene, d.msg);
        else
          err = names_add(l, name, where, diag);
        free(name);
        if (err) break;
      }
      i++;
    }
  }
  cJSON_Delete(root);
  return err;
}

/* The folder of `path` ("." when it has none), malloc'ed. */
static char *dir_of(const char *path) {
  const char *slash = strrchr(path, '/');
  if (slash == NULL) return strdup(".");
  if (slash == path) return strdup("/");
  return strndup(path, (size_t)(slash - path));
}

int ibpt_bundle_build(const char *scene_path, size_t cap, ibpt_bundle_t *out,
                      ibpt_diag_t *diag) {
  if (out != NULL) memset(out, 0, sizeof(*out));
  if (scene_path == NULL || out == NULL)
    return ibpt_diag_set(diag, IBPT_EINVAL, "no scene or no bundle given");
  char *json = NULL;
  size_t json_len = 0;
  names_t names = {NULL, NULL, 0, 0};
  char *dir = dir_of(scene_path);
  if (dir == NULL) return ibpt_diag_set(diag, IBPT_ENOMEM, "out of memory");
  int err = 0;
  const char *model_entry = NULL;
  cJSON *root = NULL;
  if (has_ext(scene_path, ".glb") || has_ext(scene_path, ".gltf")) {
    /* A glTF model as the scene: under scene.glb or scene.gltf, with the
     * files it names (relative to its folder, which the bundle's top is). */
    const char *slash = strrchr(scene_path, '/');
    const char *base = slash ? slash + 1 : scene_path;
    model_entry = has_ext(base, ".glb") ? "scene.glb" : "scene.gltf";
    if (!(err = names_add(&names, base, NULL, diag))) err = add_gltf_files(&names, dir, base, scene_path, diag);
    if (err) goto out;
    goto build;
  }
  size_t json_cap = cap < IBPT_SCENE_JSON_MAX ? cap : IBPT_SCENE_JSON_MAX;
  err = read_capped(scene_path, json_cap, &json, &json_len, diag);
  if (err) goto out;
  root = cJSON_ParseWithLength(json, json_len);
  if (root == NULL) {
    err = ibpt_diag_set(diag, IBPT_EPARSE, "%s: not valid JSON", scene_path);
    goto out;
  }

  /* The mesh files, each once, in the order the shapes name them. */
  const cJSON *shapes = cJSON_GetObjectItemCaseSensitive(root, "shapes");
  if (!cJSON_IsArray(shapes)) shapes = NULL;
  int idx = 0;
  const cJSON *s;
  cJSON_ArrayForEach(s, shapes) {
    if (err) break;
    const cJSON *type = cJSON_GetObjectItemCaseSensitive(s, "type");
    const cJSON *file = cJSON_GetObjectItemCaseSensitive(s, "file");
    if (cJSON_IsString(type) && strcmp(type->valuestring, "mesh") == 0) {
      char where[48];
      snprintf(where, sizeof(where), "shapes[%d].file", idx);
      if (!cJSON_IsString(file)) {
        err = ibpt_diag_set(diag, IBPT_ESCENE, "%s: %s: must be a string", scene_path, where);
        break;
      }
      ibpt_diag_t d = {{0}};
      if ((err = ibpt_bundle_check_path(file->valuestring, where, &d))) {
        ibpt_diag_set(diag, err, "%s: %s", scene_path, d.msg);
        break;
      }
      err = names_add(&names, file->valuestring, where, diag);
    }
    idx++;
  }
  /* Imported glTF files, each with the files it names. */
  idx = 0;
  cJSON_ArrayForEach(s, cJSON_GetObjectItemCaseSensitive(root, "import")) {
    if (err) break;
    const cJSON *file = cJSON_GetObjectItemCaseSensitive(s, "file");
    char where[48];
    snprintf(where, sizeof(where), "import[%d].file", idx++);
    ibpt_diag_t d = {{0}};
    if (!cJSON_IsString(file))
      err = ibpt_diag_set(diag, IBPT_ESCENE, "%s: %s: must be a string", scene_path, where);
    else if ((err = ibpt_bundle_check_path(file->valuestring, where, &d)))
      ibpt_diag_set(diag, err, "%s: %s", scene_path, d.msg);
    else if (!(err = names_add(&names, file->valuestring, where, diag)))
      err = add_gltf_files(&names, dir, file->valuestring, scene_path, diag);
  }
  /* An environment map travels like a mesh. */
  const cJSON *env = cJSON_GetObjectItemCaseSensitive(root, "environment");
  const cJSON *env_type = cJSON_GetObjectItemCaseSensitive(env, "type");
  const cJSON *env_file = cJSON_GetObjectItemCaseSensitive(env, "file");
  if (!err && cJSON_IsString(env_type) && strcmp(env_type->valuestring, "map") == 0) {
    ibpt_diag_t d = {{0}};
    if (!cJSON_IsString(env_file)) {
      err = ibpt_diag_set(diag, IBPT_ESCENE, "%s: environment.file: must be a string", scene_path);
    } else if ((err = ibpt_bundle_check_path(env_file->valuestring, "environment.file", &d))) {
      ibpt_diag_set(diag, err, "%s: %s", scene_path, d.msg);
    } else {
      err = names_add(&names, env_file->valuestring, "environment.file", diag);
    }
  }
  /* The one check made here besides the file names: the format, so that a
   * file that is not a scene at all is not uploaded. */
  const cJSON *format = cJSON_GetObjectItemCaseSensitive(root, "format");
  if (!err && (!cJSON_IsString(format) || strcmp(format->valuestring, "ibpt-scene/1") != 0))
    err = ibpt_diag_set(diag, IBPT_ESCENE, "%s: format: must be \"ibpt-scene/1\"", scene_path);
  if (err) goto out;

build:;
  size_t nnames = names.n;
  if (!err && nnames == 0 && model_entry == NULL) {
    out->body.base = json;
    out->body.len = json_len;
    out->content_type = "application/json";
    json = NULL;
  } else if (!err) {
    tar_buf_t t = {NULL, 0, 0, cap, 0, 0};
    struct archive *a = archive_write_new();
    char *chunk = malloc(COPY_CHUNK);
    if (a == NULL || chunk == NULL) {
      err = ibpt_diag_set(diag, IBPT_ENOMEM, "out of memory");
    } else if (archive_write_set_format_pax_restricted(a) != ARCHIVE_OK ||
               archive_write_set_bytes_in_last_block(a, 1) != ARCHIVE_OK ||
               archive_write_open(a, &t, NULL, tar_write, NULL) != ARCHIVE_OK) {
      err = tar_error(a, &t, scene_path, cap, diag);
    } else {
      if (model_entry == NULL && (write_header(a, IBPT_BUNDLE_SCENE_NAME, json_len) != ARCHIVE_OK ||
                                  archive_write_data(a, json, json_len) != (la_ssize_t)json_len))
        err = tar_error(a, &t, scene_path, cap, diag);
      /* The model itself (first, under its scene name), then its files. */
      for (size_t k = 0; !err && k < nnames; k++)
        err = add_mesh(a, &t, scene_path, cap, dir, names.v[k], names.from[k], k == 0 ? model_entry : NULL, chunk,
                       diag);
      if (archive_write_close(a) != ARCHIVE_OK && !err)
        err = tar_error(a, &t, scene_path, cap, diag);
    }
    if (a) archive_write_free(a);
    free(chunk);
    if (err) {
      free(t.base);
    } else {
      out->body.base = t.base;
      out->body.len = t.len;
      out->content_type = "application/x-tar";
      out->num_meshes = nnames;
    }
  }
out:
  names_free(&names);
  free(dir);
  cJSON_Delete(root);
  free(json);
  return err;
}

void ibpt_bundle_free(ibpt_bundle_t *b) {
  if (b == NULL) return;
  free(b->body.base);
  memset(b, 0, sizeof(*b));
}
