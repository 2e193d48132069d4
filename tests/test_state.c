/*
 * The daemon's state files as outside bytes (daemon/state_file.c), issue 9
 * items 2 and 13: every forged, truncated or inconsistent checkpoint and
 * stored scene is refused with a reason by the same pure parsers that the
 * daemon uses on load; a good one round-trips exactly. Also the removal of
 * job folders (rejected uploads, forgotten jobs), which must not follow
 * links out of the folder.
 */
#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <openssl/sha.h>

#include "ibpt/scene.h"
#include "state_file.h"
#include "test_util.h"

#define W 8
#define H 4
#define PIX (W * H * 3)

static double g_sum[2][PIX];
static uint32_t g_r0[] = {10, 2, 20, 4}; /* PT: [10,12) and [20,24) unmerged */
static uint32_t g_r1[] = {0, 6};         /* LT: [0,6) unmerged */

static state_job_t job(void) { return (state_job_t){W, H, {1, 1}, {32, 32}}; }

/* A consistent checkpoint: PT 18 merged + 6 unmerged of 24 handed out, LT
 * 10 merged + 6 unmerged of 16. */
static state_ckpt_t good(void) {
  state_ckpt_t c;
  memset(&c, 0, sizeof(c));
  c.job = job();
  c.merged[0] = 18;
  c.merged[1] = 10;
  c.next_sample[0] = 24;
  c.next_sample[1] = 16;
  c.num_ranges[0] = 2;
  c.num_ranges[1] = 1;
  c.ranges[0] = g_r0;
  c.ranges[1] = g_r1;
  c.rays = 12345;
  c.device_seconds = 1.5;
  c.elapsed = 3.25;
  c.sum[0] = g_sum[0];
  c.sum[1] = g_sum[1];
  return c;
}

static ibpt_buf_t encode(const state_ckpt_t *c) {
  ibpt_buf_t b;
  ASSERT_EQ_INT(state_ckpt_encode(c, &b), 0);
  return b;
}

/* Recomputes the envelope's SHA-256 after a payload was edited, so that the
 * parser's checks behind the checksum are reached (a forger can do this). */
static void reseal(ibpt_buf_t *b) { state_file_reseal(b->base, b->len); }

/* Parsed as a continued job's checkpoint (state_ckpt_parse_ex) when set. */
static int g_continued_ok;

static void expect_refused(const char *what, const ibpt_buf_t *b, const state_job_t *e, const char *reason) {
  state_ckpt_t c;
  ibpt_diag_t diag = {{0}};
  int err = state_ckpt_parse_ex(b->base, b->len, e, g_continued_ok, &c, &diag);
  printf("  %-44s -> %s\n", what, diag.msg);
  ASSERT_EQ_INT(err, IBPT_EFORMAT);
  ASSERT_STR_CONTAINS(diag.msg, reason);
}

/* Offsets in the payload's fixed part (after the 56-byte envelope). */
#define OFF(field) (STATE_HEADER_BYTES + (field))
#define O_RATIO 8
#define O_TARGET 16
#define O_MERGED 24
#define O_NEXT 40
#define O_NRANGES 48
#define O_ENDED 56
#define O_DEVSEC 72
#define O_RANGES 88

static void put32(ibpt_buf_t *b, size_t off, uint32_t v) { memcpy(b->base + off, &v, 4); }
static void put64(ibpt_buf_t *b, size_t off, uint64_t v) { memcpy(b->base + off, &v, 8); }
static void putd(ibpt_buf_t *b, size_t off, double v) { memcpy(b->base + off, &v, 8); }

static void test_roundtrip(void) {
  for (int t = 0; t < 2; t++)
    for (int i = 0; i < PIX; i++) g_sum[t][i] = 0.25 * (i + 1) + t;
  state_ckpt_t in = good(), out;
  ibpt_buf_t b = encode(&in);
  state_job_t e = job();
  ibpt_diag_t diag = {{0}};
  ASSERT_EQ_INT(state_ckpt_parse(b.base, b.len, &e, &out, &diag), 0);
  ASSERT_EQ_INT(out.merged[0], 18);
  ASSERT_EQ_INT(out.merged[1], 10);
  ASSERT_EQ_INT(out.next_sample[0], 24);
  ASSERT_EQ_INT(out.num_ranges[0], 2);
  /* Sorted by begin. */
  ASSERT_EQ_INT(out.ranges[0][0], 10);
  ASSERT_EQ_INT(out.ranges[0][2], 20);
  ASSERT_EQ_INT(out.rays, 12345);
  double s[PIX];
  state_ckpt_sums(&out, 1, s);
  ASSERT(memcmp(s, g_sum[1], sizeof(s)) == 0);
  state_ckpt_free(&out);
  ASSERT(b.len <= state_ckpt_max_bytes(W, H));
  /* The streaming writer (the daemon's) writes the same bytes, zeros for
   * absent sums, through a temporary file it leaves nowhere. */
  char dir[] = "/tmp/ibpt-test-state-XXXXXX", path[600];
  ASSERT(mkdtemp(dir) != NULL);
  snprintf(path, sizeof(path), "%s/checkpoint.bin", dir);
  for (int k = 0; k < 2; k++) {
    state_ckpt_t w = good();
    if (k) w.sum[1] = NULL;
    ibpt_buf_t want = encode(&w), got;
    ibpt_diag_t rd = {{0}};
    ASSERT_EQ_INT(state_ckpt_write(&w, path), 0);
    ASSERT_EQ_INT(ibpt_file_read(path, 1 << 20, &got, &rd), 0);
    ASSERT_EQ_INT(got.len, want.len);
    ASSERT(memcmp(got.base, want.base, got.len) == 0);
    free(got.base);
    free(want.base);
  }
  snprintf(path, sizeof(path), "%s/checkpoint.bin.tmp", dir);
  ASSERT(access(path, F_OK) != 0);
  ASSERT_EQ_INT(state_tree_remove(dir), 0);
  free(b.base);
  printf("checkpoint round trip: exact; the streaming writer's bytes are the encoder's\n");
}

/* Class: a forged or damaged checkpoint (item 2). */
static void test_forged_checkpoints(void) {
  printf("forged and damaged checkpoints:\n");
  state_ckpt_t in = good();
  state_job_t e = job();
  ibpt_buf_t b = encode(&in);
  /* Envelope: truncated at many lengths, bad magic, kind, version, checksum. */
  for (size_t n = 0; n < b.len; n += n < 200 ? 1 : 97) {
    ibpt_buf_t t = {b.base, n};
    state_ckpt_t c;
    ibpt_diag_t diag = {{0}};
    ASSERT_EQ_INT(state_ckpt_parse(t.base, t.len, &e, &c, &diag), IBPT_EFORMAT);
  }
  printf("  truncated at every length up to 200, then every 97 bytes: refused\n");
  ibpt_buf_t x = encode(&in);
  x.base[0] ^= 1;
  expect_refused("magic", &x, &e, "magic");
  free(x.base);
  x = encode(&in);
  put32(&x, 8, STATE_KIND_SCENE);
  expect_refused("a scene file as a checkpoint", &x, &e, "kind");
  free(x.base);
  x = encode(&in);
  put32(&x, 12, 99);
  expect_refused("version", &x, &e, "version");
  free(x.base);
  x = encode(&in);
  x.base[x.len - 3] ^= 0x40;
  expect_refused("one bit of the sums flipped", &x, &e, "checksum");
  free(x.base);
  x = encode(&in);
  put64(&x, 16, 1ull << 40);
  expect_refused("announced payload length", &x, &e, "announced");
  free(x.base);
  /* Behind a valid checksum: every field against the job. */
  state_job_t other = e;
  other.width = W + 1;
  expect_refused("film of another size", &b, &other, "film");
  other = e;
  other.spp_target[1] = 64;
  expect_refused("another target than the job's", &b, &other, "target");
  x = encode(&in);
  put32(&x, OFF(O_NRANGES), STATE_MAX_RANGES + 1);
  reseal(&x);
  expect_refused("range count over the cap", &x, &e, "more than");
  free(x.base);
  x = encode(&in);
  put32(&x, OFF(O_NRANGES), 3);
  reseal(&x);
  expect_refused("range count beyond the file", &x, &e, "describes");
  free(x.base);
  x = encode(&in);
  put32(&x, OFF(O_ENDED), 7);
  reseal(&x);
  expect_refused("ended flag", &x, &e, "ended flag");
  free(x.base);
  x = encode(&in);
  putd(&x, OFF(O_DEVSEC), -1.0);
  reseal(&x);
  expect_refused("negative device seconds", &x, &e, "device seconds");
  free(x.base);
  /* An unused technique with samples. */
  state_job_t pt_only = {W, H, {1, 0}, {32, 0}};
  state_ckpt_t po = good();
  po.job = pt_only;
  po.merged[1] = 0;
  po.next_sample[1] = 0;
  po.num_ranges[1] = 0;
  x = encode(&po);
  put32(&x, OFF(O_NEXT + 4), 1);
  reseal(&x);
  expect_refused("samples of an unused technique", &x, &pt_only, "beyond the target");
  free(x.base);
  free(b.base);
}

/* Class: counts beyond the target or inconsistent with the ranges (13). */
static void test_counts(void) {
  printf("counts and ranges:\n");
  state_job_t e = job();
  state_ckpt_t c = good();
  ibpt_buf_t x;
  c.next_sample[0] = 40; /* handed out beyond the target 32 */
  c.merged[0] = 34;
  x = encode(&c);
  expect_refused("handed out beyond the target", &x, &e, "beyond the target");
  free(x.base);
  c = good();
  c.merged[0] = 30; /* merged more than handed out */
  x = encode(&c);
  expect_refused("merged more than handed out", &x, &e, "more than the");
  free(x.base);
  c = good();
  c.merged[0] = 17; /* one sample neither merged nor unmerged */
  x = encode(&c);
  expect_refused("a sample lost between merged and ranges", &x, &e, "merged plus unmerged");
  free(x.base);
  c = good();
  x = encode(&c);
  put64(&x, OFF(O_MERGED), 1ull << 40);
  reseal(&x);
  expect_refused("merged count of 2^40", &x, &e, "more than the");
  free(x.base);
  uint32_t overlap[] = {10, 4, 12, 2};
  c = good();
  c.ranges[0] = overlap;
  c.merged[0] = 18;
  x = encode(&c);
  expect_refused("overlapping ranges", &x, &e, "overlaps");
  free(x.base);
  uint32_t past[] = {10, 2, 22, 4};
  c = good();
  c.ranges[0] = past;
  x = encode(&c);
  expect_refused("a range past next_sample", &x, &e, "beyond the 24 handed out");
  free(x.base);
  uint32_t empty[] = {10, 6, 30, 0};
  c = good();
  c.ranges[0] = empty;
  x = encode(&c);
  expect_refused("an empty range", &x, &e, "empty range");
  free(x.base);
  uint32_t wrap[] = {10, 2, 0xfffffffeu, 4};
  c = good();
  c.ranges[0] = wrap;
  x = encode(&c);
  expect_refused("a range wrapping around 2^32", &x, &e, "beyond");
  free(x.base);
  /* An ended job keeps the ranges it ended without (a continue hands
   * them out); merged plus unmerged may fall short of what was handed out
   * (an older daemon dropped them) but never exceed it. */
  c = good();
  c.ended = 1;
  x = encode(&c);
  state_ckpt_t p;
  ibpt_diag_t diag = {{0}};
  ASSERT_EQ_INT(state_ckpt_parse(x.base, x.len, &e, &p, &diag), 0);
  ASSERT_EQ_INT(p.num_ranges[0], 2);
  state_ckpt_free(&p);
  free(x.base);
  c = good();
  c.ended = 1;
  c.merged[0] = 19;
  x = encode(&c);
  expect_refused("ended, merged plus unmerged beyond", &x, &e, "more than the 24 handed out");
  free(x.base);
  /* Continued (POST .../continue): the row has the new targets before the
   * checkpoint; only an ended checkpoint at most the row's passes. */
  state_job_t more = e;
  more.spp_target[0] = more.spp_target[1] = 64;
  c = good();
  c.ended = 1;
  x = encode(&c);
  expect_refused("ended, targets below the job's", &x, &more, "target");
  ASSERT_EQ_INT(state_ckpt_parse_ex(x.base, x.len, &more, 1, &p, &diag), 0);
  ASSERT_EQ_INT(p.job.spp_target[0], 32);
  state_ckpt_free(&p);
  free(x.base);
  g_continued_ok = 1;
  c = good();
  x = encode(&c);
  expect_refused("continued, but the checkpoint not ended", &x, &more, "target");
  free(x.base);
  state_job_t less = more;
  less.spp_target[1] = 16;
  c = good();
  c.ended = 1;
  x = encode(&c);
  expect_refused("continued to fewer samples than the file's", &x, &less, "target");
  free(x.base);
  g_continued_ok = 0;
}

/* Class: sums that are not finite and non-negative. */
static void test_floats(void) {
  printf("sums:\n");
  state_job_t e = job();
  double bad[] = {NAN, INFINITY, -INFINITY, -1e-3};
  const char *names[] = {"NaN", "+inf", "-inf", "negative"};
  for (int k = 0; k < 4; k++) {
    for (int t = 0; t < 2; t++)
      for (int i = 0; i < PIX; i++) g_sum[t][i] = 1.0;
    g_sum[k & 1][PIX - 1 - k] = bad[k];
    state_ckpt_t c = good();
    ibpt_buf_t x = encode(&c);
    expect_refused(names[k], &x, &e, "not finite and non-negative");
    free(x.base);
  }
  for (int t = 0; t < 2; t++)
    for (int i = 0; i < PIX; i++) g_sum[t][i] = 1.0;
}

/* Class: a stored scene that was forged or damaged. */
static void test_scene_state(void) {
  printf("stored scenes:\n");
  char path[1024];
  snprintf(path, sizeof(path), "%s/scenes/furnace.json", test_source_dir());
  ibpt_buf_t blob, file, out;
  char name[128];
  ibpt_diag_t diag = {{0}};
  ASSERT_EQ_INT(ibpt_scene_load_blob(path, 16, 16, &blob, name, sizeof(name), &diag), 0);
  ASSERT_EQ_INT(state_scene_encode(blob.base, blob.len, &file), 0);
  ASSERT_EQ_INT(state_scene_parse(file.base, file.len, &out, &diag), 0);
  ASSERT_EQ_INT(out.len, blob.len);
  ASSERT(memcmp(out.base, blob.base, blob.len) == 0);
  free(out.base);
  for (size_t n = 0; n < file.len; n += 1 + n / 8) {
    ASSERT_EQ_INT(state_scene_parse(file.base, n, &out, &diag), IBPT_EFORMAT);
    ASSERT(out.base == NULL);
  }
  file.base[STATE_HEADER_BYTES + 40] ^= 0x10;
  ASSERT_EQ_INT(state_scene_parse(file.base, file.len, &out, &diag), IBPT_EFORMAT);
  printf("  one bit flipped -> %s\n", diag.msg);
  ASSERT_STR_CONTAINS(diag.msg, "checksum");
  /* A forged blob behind a valid checksum: the blob validator refuses it. */
  ibpt_scene_header_t *h = (ibpt_scene_header_t *)blob.base;
  h->num_triangles = 0x7fffffff;
  free(file.base);
  ASSERT_EQ_INT(state_scene_encode(blob.base, blob.len, &file), 0);
  ASSERT_EQ_INT(state_scene_parse(file.base, file.len, &out, &diag), IBPT_EFORMAT);
  printf("  forged triangle count, valid checksum -> %s\n", diag.msg);
  ASSERT_STR_CONTAINS(diag.msg, "scene blob");
  free(file.base);
  free(blob.base);
}

/* Reads a committed file of the source tree into a 16-byte aligned buffer. */
static ibpt_buf_t read_aligned(const char *rel) {
  char path[1024];
  snprintf(path, sizeof(path), "%s/%s", test_source_dir(), rel);
  ibpt_buf_t f = {0}, out = {0};
  ibpt_diag_t diag = {{0}};
  ASSERT_EQ_INT(ibpt_file_read(path, 1u << 24, &f, &diag), 0);
  out.base = aligned_alloc(16, (f.len + 15) / 16 * 16);
  ASSERT(out.base != NULL);
  memcpy(out.base, f.base, f.len);
  out.len = f.len;
  free(f.base);
  return out;
}

/* Class: a stored scene of an older blob version across an upgrade.
 * tests/data/blob-v5 and blob-v6 hold the blobs the version-5 and
 * version-6 compilers wrote of emissive-texture.json; version 7 changed
 * the BVH's layout (leaf packets) and converts neither
 * (IBPT_SCENE_VERSION_OLDEST 7): ibpt_scene_upgrade and the loader
 * refuse both with the version named, untouched; state_scene_parse_old
 * takes them for the daemon's recompile from the job's input, and the
 * current compile of their scene.json is their scene (state_scene_same);
 * the current compiler's blob (the fuzz seed) passes as it is and is no
 * old blob. */
static void test_scene_upgrade(void) {
  printf("stored scenes of blob versions 5 and 6:\n");
  const char *old[2] = {"tests/data/blob-v5/emissive-texture.blob", "tests/data/blob-v6/emissive-texture.blob"};
  ibpt_diag_t diag = {{0}};
  char stored[IBPT_SHA256_HEX_LEN];
  ibpt_buf_t file, out;
  uint32_t from = 0;
  for (int k = 0; k < 2; k++) {
    ibpt_buf_t b = read_aligned(old[k]);
    ibpt_scene_header_t *h = (ibpt_scene_header_t *)b.base;
    ASSERT_EQ_INT(h->version, 5u + (uint32_t)k);
    char *copy = malloc(b.len);
    ASSERT(copy != NULL);
    memcpy(copy, b.base, b.len);
    ASSERT_EQ_INT(ibpt_scene_upgrade(b.base, b.len, &from, &diag), 0);
    ASSERT_EQ_INT(from, 5u + (uint32_t)k);
    ASSERT(memcmp(copy, b.base, b.len) == 0); /* left as it is */
    ASSERT_EQ_INT(ibpt_scene_validate(b.base, b.len, &diag), IBPT_EFORMAT);
    ASSERT_STR_CONTAINS(diag.msg, k == 0 ? "version 5" : "version 6");
    ASSERT_EQ_INT(state_scene_encode(b.base, b.len, &file), 0);
    ASSERT_EQ_INT(state_scene_parse_ex(file.base, file.len, &out, &from, stored, &diag), IBPT_EFORMAT);
    ASSERT(out.base == NULL);
    printf("  version %d -> refused: %s\n", 5 + k, diag.msg);
    /* What the daemon does instead (store.c): state_scene_parse_old takes
     * the file as it is, and the current compiler's blob of the same
     * scene.json at the same film (max_depth as stored, version 5's
     * lights one-sided) is that scene, every section but the BVH's. */
    uint32_t version = 0;
    char old_sha[IBPT_SHA256_HEX_LEN];
    ASSERT_EQ_INT(state_scene_parse_old(file.base, file.len, &out, &version, old_sha, &diag), 0);
    ASSERT_EQ_INT(version, 5u + (uint32_t)k);
    ASSERT(out.len == b.len && memcmp(out.base, b.base, b.len) == 0);
    ASSERT(!strcmp(old_sha, stored));
    char path[1024], name[128];
    snprintf(path, sizeof(path), "%s/scenes/emissive-texture.json", test_source_dir());
    ibpt_buf_t nb = {0};
    ASSERT_EQ_INT(ibpt_scene_compile_frame(path, NULL, h->camera.width, h->camera.height, &nb, name, sizeof(name), &diag), 0);
    ibpt_scene_header_t *nh = (ibpt_scene_header_t *)nb.base;
    nh->max_depth = h->max_depth;
    if (k == 0)
      for (uint32_t i = 0; i < nh->num_lights; i++) ((ibpt_light_t *)((char *)nb.base + nh->off_lights))[i].flags = 0;
    ASSERT_EQ_INT(ibpt_scene_validate(nb.base, nb.len, &diag), 0);
    if (state_scene_same(nb.base, out.base, out.len, &diag) != 0) fprintf(stderr, "  %s\n", diag.msg);
    ASSERT_EQ_INT(state_scene_same(nb.base, out.base, out.len, &diag), 0);
    /* Another scene is not: one triangle moved, the film's camera turned. */
    ((ibpt_triangle_t *)((char *)nb.base + nh->off_triangles))[0].v0[0] += 0.25f;
    ASSERT_EQ_INT(state_scene_same(nb.base, out.base, out.len, &diag), IBPT_EFORMAT);
    ASSERT_STR_CONTAINS(diag.msg, "triangles");
    ((ibpt_triangle_t *)((char *)nb.base + nh->off_triangles))[0].v0[0] -= 0.25f;
    nh->camera.forward[0] += 0.5f;
    ASSERT_EQ_INT(state_scene_same(nb.base, out.base, out.len, &diag), IBPT_EFORMAT);
    printf("  version %d -> the current compile of its scene.json is the same scene; moved or turned, not\n", 5 + k);
    free(nb.base);
    free(out.base);
    free(file.base);
    free(copy);
    free(b.base);
  }
  /* A current blob passes as it is. */
  ibpt_buf_t cur = read_aligned("tests/fuzz/corpus/blob/emissive-texture.blob");
  ASSERT_EQ_INT(state_scene_encode(cur.base, cur.len, &file), 0);
  ASSERT_EQ_INT(state_scene_parse_ex(file.base, file.len, &out, &from, stored, &diag), 0);
  ASSERT_EQ_INT(from, IBPT_SCENE_VERSION);
  ASSERT(out.len == cur.len && memcmp(out.base, cur.base, cur.len) == 0);
  free(out.base);
  uint32_t version = 1;
  ASSERT_EQ_INT(state_scene_parse_old(file.base, file.len, &out, &version, stored, &diag), IBPT_EFORMAT);
  ASSERT(out.base == NULL && version == 0); /* not an old blob */
  free(file.base);
  free(cur.base);
}

/* Removal of a job folder: everything under it, never through a link. */
static void test_tree_remove(void) {
  char dir[] = "/tmp/ibpt-test-state-XXXXXX";
  ASSERT(mkdtemp(dir) != NULL);
  char p[512], keep[512];
  snprintf(keep, sizeof(keep), "%s/outside", dir);
  ASSERT(mkdir(keep, 0755) == 0);
  snprintf(p, sizeof(p), "%s/outside/precious", dir);
  FILE *f = fopen(p, "w");
  ASSERT(f);
  fclose(f);
  snprintf(p, sizeof(p), "%s/job/input/meshes", dir);
  ASSERT_EQ_INT(ibpt_mkdir_p(p), 0);
  snprintf(p, sizeof(p), "%s/job/input/meshes/a.obj", dir);
  f = fopen(p, "w");
  ASSERT(f);
  fclose(f);
  snprintf(p, sizeof(p), "%s/job/input/link", dir);
  ASSERT(symlink(keep, p) == 0);
  snprintf(p, sizeof(p), "%s/job", dir);
  ASSERT_EQ_INT(state_tree_remove(p), 0);
  ASSERT(access(p, F_OK) != 0);
  snprintf(p, sizeof(p), "%s/outside/precious", dir);
  ASSERT(access(p, F_OK) == 0);
  ASSERT_EQ_INT(state_tree_remove(dir), 0);
  ASSERT(access(dir, F_OK) != 0);
  printf("folder removal: whole tree, links not followed\n");
}

static void write_seed(const char *dir, const char *sub, const char *name, const void *prefix, size_t plen,
                       const ibpt_buf_t *b) {
  char path[1024];
  snprintf(path, sizeof(path), "%s/%s", dir, sub);
  ASSERT_EQ_INT(ibpt_mkdir_p(path), 0);
  snprintf(path, sizeof(path), "%s/%s/%s", dir, sub, name);
  FILE *f = fopen(path, "wb");
  ASSERT(f != NULL);
  fwrite(prefix, 1, plen, f);
  fwrite(b->base, 1, b->len, f);
  fclose(f);
}

/* Seeds of fuzz_checkpoint and fuzz_state_scene, in their input format
 * (tests/fuzz/fuzz_checkpoint.c): IBPT_WRITE_STATE_CORPUS=tests/fuzz/corpus. */
static void write_corpus(const char *dir) {
  for (int t = 0; t < 2; t++)
    for (int i = 0; i < PIX; i++) g_sum[t][i] = 0.5 * i;
  /* W=8, H=4, both techniques, targets 32 (8 * 4). */
  unsigned char pre[8] = {0, W - 1, H - 1, 3, 8, 8, 0, 0};
  state_ckpt_t c = good();
  ibpt_buf_t b = encode(&c);
  write_seed(dir, "checkpoint", "running", pre, 8, &b);
  pre[0] = 1;
  write_seed(dir, "checkpoint", "running-resealed", pre, 8, &b);
  free(b.base);
  c.num_ranges[0] = c.num_ranges[1] = 0;
  c.merged[0] = 24;
  c.merged[1] = 16;
  c.ended = 1;
  b = encode(&c);
  write_seed(dir, "checkpoint", "ended", pre, 8, &b);
  /* The same ended file for a job continued to 64 (parse_ex, flag bit 1). */
  unsigned char pre_cont[8] = {2, W - 1, H - 1, 3, 16, 16, 0, 0};
  write_seed(dir, "checkpoint", "ended-continued", pre_cont, 8, &b);
  free(b.base);
  state_ckpt_t p = good();
  p.job = (state_job_t){1, 1, {1, 0}, {UINT32_MAX, 0}};
  p.merged[1] = p.next_sample[1] = 0;
  p.num_ranges[1] = 0;
  unsigned char pre1[8] = {1, 0, 0, 1, 255, 0, 0, 0};
  b = encode(&p);
  write_seed(dir, "checkpoint", "pt-only-time-limit", pre1, 8, &b);
  free(b.base);
  const char *scenes[] = {"furnace.json", "cornell-caustic.json"};
  for (int i = 0; i < 2; i++) {
    char path[1024], name[128];
    snprintf(path, sizeof(path), "%s/scenes/%s", test_source_dir(), scenes[i]);
    ibpt_buf_t blob, file;
    ibpt_diag_t diag = {{0}};
    ASSERT_EQ_INT(ibpt_scene_load_blob(path, 8, 8, &blob, name, sizeof(name), &diag), 0);
    ASSERT_EQ_INT(state_scene_encode(blob.base, blob.len, &file), 0);
    unsigned char flag = (unsigned char)i;
    write_seed(dir, "state_scene", scenes[i], &flag, 1, &file);
    free(file.base);
    free(blob.base);
  }
}

int main(void) {
  setvbuf(stdout, NULL, _IONBF, 0);
  const char *corpus = getenv("IBPT_WRITE_STATE_CORPUS");
  if (corpus) {
    write_corpus(corpus);
    return 0;
  }
  test_roundtrip();
  test_forged_checkpoints();
  test_counts();
  test_floats();
  test_scene_state();
  test_scene_upgrade();
  test_tree_remove();
  printf("test_state: all passed\n");
  return 0;
}
